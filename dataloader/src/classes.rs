//! Class vocabularies: the 10 nuScenes detection classes, the 3 map classes, driving commands, and
//! the category/attribute names of nuScenes v1.0.

use serde::{Deserialize, Serialize};

/// The 10 nuScenes detection classes, in SparseDrive's label order (the index is the label id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DetClass {
    /// `car`
    Car,
    /// `truck`
    Truck,
    /// `construction_vehicle`
    ConstructionVehicle,
    /// `bus`
    Bus,
    /// `trailer`
    Trailer,
    /// `barrier`
    Barrier,
    /// `motorcycle`
    Motorcycle,
    /// `bicycle`
    Bicycle,
    /// `pedestrian`
    Pedestrian,
    /// `traffic_cone`
    TrafficCone,
}

impl DetClass {
    /// All classes in label order.
    pub const ALL: [DetClass; 10] = [
        DetClass::Car,
        DetClass::Truck,
        DetClass::ConstructionVehicle,
        DetClass::Bus,
        DetClass::Trailer,
        DetClass::Barrier,
        DetClass::Motorcycle,
        DetClass::Bicycle,
        DetClass::Pedestrian,
        DetClass::TrafficCone,
    ];
    /// Number of detection classes.
    pub const COUNT: usize = 10;

    /// Label id (index in [`DetClass::ALL`]).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Class from a label id.
    pub fn from_index(i: usize) -> Option<Self> {
        Self::ALL.get(i).copied()
    }

    /// The devkit's detection name (`car`, `traffic_cone`, …).
    pub fn name(self) -> &'static str {
        match self {
            DetClass::Car => "car",
            DetClass::Truck => "truck",
            DetClass::ConstructionVehicle => "construction_vehicle",
            DetClass::Bus => "bus",
            DetClass::Trailer => "trailer",
            DetClass::Barrier => "barrier",
            DetClass::Motorcycle => "motorcycle",
            DetClass::Bicycle => "bicycle",
            DetClass::Pedestrian => "pedestrian",
            DetClass::TrafficCone => "traffic_cone",
        }
    }

    /// Class from a devkit detection name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }

    /// Maps a nuScenes v1.0 category name to a detection class, as the devkit's
    /// `category_to_detection_name` (and mmdet3d's `NameMapping`) do. `None` for categories outside
    /// the detection taxonomy (animal, debris, strollers, emergency vehicles, …).
    pub fn from_category(category: &str) -> Option<Self> {
        Some(match category {
            "vehicle.car" => DetClass::Car,
            "vehicle.truck" => DetClass::Truck,
            "vehicle.construction" => DetClass::ConstructionVehicle,
            "vehicle.bus.bendy" | "vehicle.bus.rigid" => DetClass::Bus,
            "vehicle.trailer" => DetClass::Trailer,
            "movable_object.barrier" => DetClass::Barrier,
            "vehicle.motorcycle" => DetClass::Motorcycle,
            "vehicle.bicycle" => DetClass::Bicycle,
            "human.pedestrian.adult"
            | "human.pedestrian.child"
            | "human.pedestrian.construction_worker"
            | "human.pedestrian.police_officer" => DetClass::Pedestrian,
            "movable_object.trafficcone" => DetClass::TrafficCone,
            _ => return None,
        })
    }

    /// Ego-distance limit of the `detection_cvpr_2019` config (m).
    pub fn eval_range(self) -> f64 {
        match self {
            DetClass::Car
            | DetClass::Truck
            | DetClass::Bus
            | DetClass::Trailer
            | DetClass::ConstructionVehicle => 50.0,
            DetClass::Pedestrian | DetClass::Motorcycle | DetClass::Bicycle => 40.0,
            DetClass::TrafficCone | DetClass::Barrier => 30.0,
        }
    }

    /// mmdet3d's default attribute for a predicted box of this class (`""` when the class has none).
    pub fn default_attribute(self) -> &'static str {
        match self {
            DetClass::Car | DetClass::Trailer | DetClass::Truck | DetClass::ConstructionVehicle => {
                "vehicle.parked"
            }
            DetClass::Bus => "vehicle.moving",
            DetClass::Pedestrian => "pedestrian.moving",
            DetClass::Motorcycle | DetClass::Bicycle => "cycle.without_rider",
            DetClass::Barrier | DetClass::TrafficCone => "",
        }
    }
}

/// Vectorised map classes in SparseDrive's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapClass {
    /// Pedestrian crossing contour (closed polyline).
    PedCrossing,
    /// Lane or road divider.
    Divider,
    /// Road boundary.
    Boundary,
}

impl MapClass {
    /// All classes in label order.
    pub const ALL: [MapClass; 3] = [MapClass::PedCrossing, MapClass::Divider, MapClass::Boundary];
    /// Number of map classes.
    pub const COUNT: usize = 3;

    /// Label id.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Short name used in reports.
    pub fn name(self) -> &'static str {
        match self {
            MapClass::PedCrossing => "ped_crossing",
            MapClass::Divider => "divider",
            MapClass::Boundary => "boundary",
        }
    }
}

/// High-level driving command (the VAD rule; see `docs/frames.md`). Index order is SparseDrive's
/// one-hot order: right, left, straight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// Turn right (`x_T ≥ 2 m`).
    Right,
    /// Turn left (`x_T ≤ −2 m`).
    Left,
    /// Go straight.
    Straight,
}

impl Command {
    /// All commands in index order.
    pub const ALL: [Command; 3] = [Command::Right, Command::Left, Command::Straight];
    /// Number of commands.
    pub const COUNT: usize = 3;
    /// Lateral threshold of the VAD rule (m).
    pub const LATERAL_THRESHOLD_M: f64 = 2.0;

    /// Index in the one-hot encoding.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The VAD rule on the cumulative lateral position (lidar x, right positive).
    pub fn from_lateral(x: f64) -> Self {
        if x >= Self::LATERAL_THRESHOLD_M {
            Command::Right
        } else if x <= -Self::LATERAL_THRESHOLD_M {
            Command::Left
        } else {
            Command::Straight
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Command::Right => "right",
            Command::Left => "left",
            Command::Straight => "straight",
        }
    }
}

/// The 8 nuScenes attribute names.
pub const ATTRIBUTES: [&str; 8] = [
    "vehicle.moving",
    "vehicle.stopped",
    "vehicle.parked",
    "cycle.with_rider",
    "cycle.without_rider",
    "pedestrian.sitting_lying_down",
    "pedestrian.standing",
    "pedestrian.moving",
];

/// The 23 v1.0 "thing" category names (the detection taxonomy's parents, devkit colormap names).
pub const CATEGORIES: [&str; 23] = [
    "animal",
    "human.pedestrian.adult",
    "human.pedestrian.child",
    "human.pedestrian.construction_worker",
    "human.pedestrian.personal_mobility",
    "human.pedestrian.police_officer",
    "human.pedestrian.stroller",
    "human.pedestrian.wheelchair",
    "movable_object.barrier",
    "movable_object.debris",
    "movable_object.pushable_pullable",
    "movable_object.trafficcone",
    "static_object.bicycle_rack",
    "vehicle.bicycle",
    "vehicle.bus.bendy",
    "vehicle.bus.rigid",
    "vehicle.car",
    "vehicle.construction",
    "vehicle.emergency.ambulance",
    "vehicle.emergency.police",
    "vehicle.motorcycle",
    "vehicle.trailer",
    "vehicle.truck",
];

/// Camera channels in the model's (SparseDrive converter's) order.
pub const CAMERAS: [&str; 6] = [
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_FRONT_LEFT",
    "CAM_BACK",
    "CAM_BACK_LEFT",
    "CAM_BACK_RIGHT",
];

/// The lidar channel every sample is expressed in.
pub const LIDAR: &str = "LIDAR_TOP";

/// The four nuScenes map locations (the devkit and VAD/SparseDrive load all four).
pub const LOCATIONS: [&str; 4] = [
    "singapore-onenorth",
    "singapore-hollandvillage",
    "singapore-queenstown",
    "boston-seaport",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn det_class_names_round_trip() {
        for c in DetClass::ALL {
            assert_eq!(DetClass::from_name(c.name()), Some(c));
            assert_eq!(DetClass::from_index(c.index()), Some(c));
        }
        assert_eq!(
            DetClass::from_category("vehicle.bus.rigid"),
            Some(DetClass::Bus)
        );
        assert_eq!(DetClass::from_category("vehicle.emergency.police"), None);
        assert_eq!(DetClass::from_category("human.pedestrian.stroller"), None);
    }

    #[test]
    fn vad_command_rule() {
        assert_eq!(Command::from_lateral(2.0), Command::Right);
        assert_eq!(Command::from_lateral(-2.0), Command::Left);
        assert_eq!(Command::from_lateral(1.99), Command::Straight);
        assert_eq!(Command::Straight.index(), 2);
    }
}
