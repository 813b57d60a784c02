//! The agents of the synthetic world: nuScenes categories with plausible sizes, their appearance in
//! the cameras, and per-agent driving or walking parameters.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// What kind of thing an agent is. Each maps to one nuScenes v1.0 category.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum AgentKind {
    /// `vehicle.car`.
    Car,
    /// `vehicle.truck`.
    Truck,
    /// `vehicle.bus.rigid`.
    Bus,
    /// `vehicle.trailer` (parked).
    Trailer,
    /// `vehicle.construction` (at roadworks).
    ConstructionVehicle,
    /// `vehicle.motorcycle` (with rider).
    Motorcycle,
    /// `vehicle.bicycle` (with rider).
    Bicycle,
    /// `human.pedestrian.adult`.
    Adult,
    /// `human.pedestrian.child`.
    Child,
    /// `human.pedestrian.construction_worker`.
    Worker,
    /// `movable_object.barrier`.
    Barrier,
    /// `movable_object.trafficcone`.
    Cone,
}

impl AgentKind {
    /// The nuScenes category name.
    pub fn category(self) -> &'static str {
        match self {
            AgentKind::Car => "vehicle.car",
            AgentKind::Truck => "vehicle.truck",
            AgentKind::Bus => "vehicle.bus.rigid",
            AgentKind::Trailer => "vehicle.trailer",
            AgentKind::ConstructionVehicle => "vehicle.construction",
            AgentKind::Motorcycle => "vehicle.motorcycle",
            AgentKind::Bicycle => "vehicle.bicycle",
            AgentKind::Adult => "human.pedestrian.adult",
            AgentKind::Child => "human.pedestrian.child",
            AgentKind::Worker => "human.pedestrian.construction_worker",
            AgentKind::Barrier => "movable_object.barrier",
            AgentKind::Cone => "movable_object.trafficcone",
        }
    }

    /// Whether the kind is a pedestrian.
    pub fn is_pedestrian(self) -> bool {
        matches!(
            self,
            AgentKind::Adult | AgentKind::Child | AgentKind::Worker
        )
    }

    /// Whether the kind is a two-wheeler.
    pub fn is_cycle(self) -> bool {
        matches!(self, AgentKind::Motorcycle | AgentKind::Bicycle)
    }

    /// Whether the kind is a static object without attributes.
    pub fn is_object(self) -> bool {
        matches!(self, AgentKind::Barrier | AgentKind::Cone)
    }

    /// A random size `[l, w, h]` (m): `l` along the heading.
    pub fn sample_size(self, rng: &mut ChaCha8Rng) -> [f64; 3] {
        let mut u = |a: f64, b: f64| rng.random_range(a..b);
        match self {
            AgentKind::Car => [u(4.0, 4.9), u(1.72, 2.02), u(1.42, 1.85)],
            AgentKind::Truck => [u(5.6, 8.8), u(2.2, 2.55), u(2.5, 3.4)],
            AgentKind::Bus => [u(10.0, 12.4), u(2.5, 2.75), u(3.0, 3.5)],
            AgentKind::Trailer => [u(7.0, 11.0), u(2.3, 2.45), u(3.0, 3.8)],
            AgentKind::ConstructionVehicle => [u(5.5, 7.2), u(2.2, 2.4), u(2.6, 3.3)],
            AgentKind::Motorcycle => [u(1.9, 2.3), u(0.7, 0.95), u(1.4, 1.65)],
            AgentKind::Bicycle => [u(1.6, 1.85), u(0.55, 0.75), u(1.5, 1.8)],
            AgentKind::Adult => [u(0.5, 0.85), u(0.55, 0.75), u(1.55, 1.9)],
            AgentKind::Child => [u(0.4, 0.55), u(0.42, 0.55), u(1.0, 1.35)],
            AgentKind::Worker => [u(0.55, 0.85), u(0.6, 0.75), u(1.6, 1.9)],
            AgentKind::Barrier => [u(0.35, 0.6), u(1.8, 2.5), u(0.9, 1.1)],
            AgentKind::Cone => {
                let d = u(0.3, 0.45);
                [d, d, u(0.6, 1.0)]
            }
        }
    }
}

/// Appearance of a solid in the cameras: a style and two colours (linear-ish RGB in 0..1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// What the renderer paints.
    pub style: LookStyle,
    /// Main colour (body, shirt, facade).
    pub primary: [f32; 3],
    /// Second colour (cargo box, trousers, trim).
    pub secondary: [f32; 3],
}

/// Painting style of a solid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LookStyle {
    /// Passenger car: windows band, wheels, head and tail lights.
    Car,
    /// Truck: cab and cargo box.
    Truck,
    /// Bus: long windows band.
    Bus,
    /// Trailer: plain box with wheels at the back.
    Trailer,
    /// Construction vehicle: yellow with hazard stripes.
    Construction,
    /// Two-wheeler with rider.
    Rider,
    /// Pedestrian: trousers, shirt, head.
    Person,
    /// Construction worker: hi-vis vest.
    Worker,
    /// Barrier: red and white stripes.
    Barrier,
    /// Traffic cone: orange with white bands.
    Cone,
    /// Building facade with windows.
    Building,
    /// Tree trunk.
    Trunk,
    /// Tree canopy (rounded, leafy).
    Canopy,
}

const CAR_COLOURS: [[f32; 3]; 10] = [
    [0.92, 0.92, 0.92],
    [0.72, 0.73, 0.75],
    [0.08, 0.08, 0.09],
    [0.45, 0.46, 0.48],
    [0.62, 0.05, 0.06],
    [0.08, 0.18, 0.45],
    [0.12, 0.30, 0.62],
    [0.80, 0.74, 0.60],
    [0.20, 0.32, 0.20],
    [0.85, 0.50, 0.10],
];

const CLOTHES: [[f32; 3]; 9] = [
    [0.10, 0.10, 0.12],
    [0.85, 0.85, 0.85],
    [0.60, 0.10, 0.12],
    [0.15, 0.25, 0.55],
    [0.25, 0.45, 0.30],
    [0.70, 0.60, 0.20],
    [0.45, 0.35, 0.30],
    [0.55, 0.25, 0.55],
    [0.30, 0.55, 0.70],
];

const TROUSERS: [[f32; 3]; 5] = [
    [0.08, 0.09, 0.15],
    [0.12, 0.12, 0.12],
    [0.30, 0.28, 0.22],
    [0.45, 0.40, 0.30],
    [0.20, 0.25, 0.40],
];

impl Look {
    /// A random look for an agent of `kind`.
    pub fn for_agent(kind: AgentKind, rng: &mut ChaCha8Rng) -> Self {
        let pick = |rng: &mut ChaCha8Rng, set: &[[f32; 3]]| set[rng.random_range(0..set.len())];
        match kind {
            AgentKind::Car => Look {
                style: LookStyle::Car,
                primary: pick(rng, &CAR_COLOURS),
                secondary: [0.1, 0.1, 0.1],
            },
            AgentKind::Truck => Look {
                style: LookStyle::Truck,
                primary: pick(rng, &CAR_COLOURS),
                secondary: pick(
                    rng,
                    &[
                        [0.9, 0.9, 0.88],
                        [0.75, 0.75, 0.78],
                        [0.2, 0.35, 0.6],
                        [0.55, 0.1, 0.1],
                    ],
                ),
            },
            AgentKind::Bus => Look {
                style: LookStyle::Bus,
                primary: pick(
                    rng,
                    &[
                        [0.75, 0.10, 0.10],
                        [0.92, 0.92, 0.90],
                        [0.15, 0.45, 0.25],
                        [0.10, 0.30, 0.65],
                        [0.95, 0.70, 0.10],
                    ],
                ),
                secondary: [0.9, 0.9, 0.9],
            },
            AgentKind::Trailer => Look {
                style: LookStyle::Trailer,
                primary: pick(
                    rng,
                    &[[0.85, 0.85, 0.83], [0.6, 0.62, 0.65], [0.3, 0.4, 0.55]],
                ),
                secondary: [0.1, 0.1, 0.1],
            },
            AgentKind::ConstructionVehicle => Look {
                style: LookStyle::Construction,
                primary: [0.95, 0.68, 0.05],
                secondary: [0.08, 0.08, 0.08],
            },
            AgentKind::Motorcycle | AgentKind::Bicycle => Look {
                style: LookStyle::Rider,
                primary: pick(rng, &CLOTHES),
                secondary: pick(rng, &TROUSERS),
            },
            AgentKind::Adult | AgentKind::Child => Look {
                style: LookStyle::Person,
                primary: pick(rng, &CLOTHES),
                secondary: pick(rng, &TROUSERS),
            },
            AgentKind::Worker => Look {
                style: LookStyle::Worker,
                primary: pick(rng, &[[1.0, 0.45, 0.0], [0.85, 0.95, 0.1]]),
                secondary: [0.12, 0.14, 0.25],
            },
            AgentKind::Barrier => Look {
                style: LookStyle::Barrier,
                primary: pick(rng, &[[0.85, 0.08, 0.08], [0.95, 0.55, 0.05]]),
                secondary: [0.95, 0.95, 0.95],
            },
            AgentKind::Cone => Look {
                style: LookStyle::Cone,
                primary: [1.0, 0.38, 0.02],
                secondary: [0.97, 0.97, 0.97],
            },
        }
    }

    /// The facade look of building style `style`.
    pub fn building(style: u8) -> Self {
        let facades = [
            [0.72, 0.70, 0.66],
            [0.80, 0.76, 0.68],
            [0.55, 0.35, 0.28],
            [0.62, 0.66, 0.70],
            [0.88, 0.86, 0.82],
            [0.45, 0.47, 0.50],
        ];
        let f = facades[style as usize % facades.len()];
        Look {
            style: LookStyle::Building,
            primary: f,
            secondary: [0.18, 0.22, 0.28],
        }
    }
}

impl Look {
    /// A tree trunk.
    pub fn trunk() -> Self {
        Look {
            style: LookStyle::Trunk,
            primary: [0.33, 0.24, 0.16],
            secondary: [0.25, 0.18, 0.12],
        }
    }

    /// A tree canopy of shade `shade`.
    pub fn canopy(shade: u8) -> Self {
        let greens = [
            [0.22, 0.38, 0.16],
            [0.28, 0.42, 0.2],
            [0.18, 0.32, 0.18],
            [0.32, 0.4, 0.16],
        ];
        let g = greens[shade as usize % greens.len()];
        Look {
            style: LookStyle::Canopy,
            primary: g,
            secondary: [g[0] * 0.7, g[1] * 0.75, g[2] * 0.7],
        }
    }
}

/// Longitudinal behaviour of a driver (IDM) plus its comfort limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Driver {
    /// Factor on the speed limit.
    pub speed_factor: f64,
    /// Absolute cap on the desired speed (m/s; cyclists).
    pub max_speed: f64,
    /// Maximum acceleration (m/s²).
    pub accel: f64,
    /// Comfortable deceleration (m/s²).
    pub decel: f64,
    /// Time headway (s).
    pub headway: f64,
    /// Standstill gap (m).
    pub min_gap: f64,
    /// Comfortable lateral acceleration in curves (m/s²).
    pub lateral_accel: f64,
    /// Lateral offset from the lane centre (m, left positive).
    pub lateral: f64,
}

impl Driver {
    /// A random driver for `kind`.
    pub fn for_kind(kind: AgentKind, rng: &mut ChaCha8Rng) -> Self {
        let mut u = |a: f64, b: f64| rng.random_range(a..b);
        match kind {
            AgentKind::Truck | AgentKind::Bus => Driver {
                speed_factor: u(0.8, 0.95),
                max_speed: 30.0,
                accel: u(0.8, 1.2),
                decel: 2.0,
                headway: u(1.5, 1.9),
                min_gap: 2.5,
                lateral_accel: u(1.6, 2.0),
                lateral: u(-0.1, 0.1),
            },
            AgentKind::Motorcycle => Driver {
                speed_factor: u(0.95, 1.1),
                max_speed: 30.0,
                accel: u(1.8, 2.6),
                decel: 2.5,
                headway: u(1.0, 1.4),
                min_gap: 1.8,
                lateral_accel: u(2.2, 3.0),
                lateral: u(-0.5, 0.3),
            },
            AgentKind::Bicycle => Driver {
                speed_factor: 1.0,
                max_speed: u(4.2, 6.8),
                accel: u(0.6, 1.0),
                decel: 1.5,
                headway: 1.2,
                min_gap: 1.5,
                lateral_accel: 2.0,
                lateral: -0.95,
            },
            _ => Driver {
                speed_factor: u(0.85, 1.08),
                max_speed: 30.0,
                accel: u(1.2, 2.0),
                decel: 2.0,
                headway: u(1.1, 1.6),
                min_gap: u(1.8, 2.5),
                lateral_accel: u(2.0, 2.8),
                lateral: u(-0.15, 0.15),
            },
        }
    }

    /// The ego driver: calm, comfort-limited.
    pub fn ego() -> Self {
        Driver {
            speed_factor: 1.0,
            max_speed: 30.0,
            accel: 1.8,
            decel: 2.0,
            headway: 1.4,
            min_gap: 2.5,
            lateral_accel: 2.0,
            lateral: 0.0,
        }
    }
}
