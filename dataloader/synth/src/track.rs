//! What the traffic simulation records: the ego's kinematic state and every agent's pose and speed
//! at each simulation step, with interpolation to arbitrary sensor timestamps.

use glam::DVec2;
use momad_dataloader::portable_math::PortableMath;

use super::agent::{AgentKind, Look};
use super::obb::Obb;
use momad_dataloader::geometry::wrap_angle;

/// Simulation step (s): 20 Hz.
pub const SIM_DT: f64 = 0.05;

/// Height of every box's bottom above the ground plane (m), so ground lidar returns are never on a
/// box face.
pub const BOX_CLEARANCE: f64 = 0.03;

/// The ego's state at one instant. The pose is the rear axle on the ground (`base_link`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoState {
    /// x (global, m).
    pub x: f64,
    /// y (global, m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Forward speed (m/s).
    pub v: f64,
    /// Longitudinal acceleration (m/s²).
    pub a: f64,
    /// Path curvature from the steering angle (1/m).
    pub kappa: f64,
    /// Road-wheel steering angle (rad, left positive).
    pub steer: f64,
    /// Distance driven since the start of the simulation (m).
    pub odometer: f64,
    /// Turn indicator: −1 right, 0 off, 1 left.
    pub indicator: i8,
    /// Arc length of the rear axle along the ego's route (m).
    pub route_s: f64,
}

impl EgoState {
    /// Yaw rate (rad/s).
    pub fn yaw_rate(&self) -> f64 {
        self.v * self.kappa
    }

    /// Lateral acceleration (m/s², left positive).
    pub fn lateral_accel(&self) -> f64 {
        self.v * self.v * self.kappa
    }
}

/// An agent's pose and speed at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentState {
    /// Box centre x (global, m).
    pub x: f64,
    /// Box centre y (global, m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Speed along the heading (m/s).
    pub v: f64,
}

/// Static description of an agent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentSpec {
    /// Stable id within the scene.
    pub id: usize,
    /// Kind (category).
    pub kind: AgentKind,
    /// Size `[l, w, h]` (m).
    pub size: [f64; 3],
    /// Appearance.
    pub look: Look,
    /// Parked vehicle (attribute `vehicle.parked`).
    pub parked: bool,
}

/// An agent and its states at every simulation step (one state for static agents).
#[derive(Debug, Clone, PartialEq)]
pub struct AgentTrack {
    /// The agent.
    pub spec: AgentSpec,
    /// States per step, or a single state when the agent never moves.
    pub states: Vec<AgentState>,
}

/// Everything one simulation run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOutput {
    /// Scene time (s, 0 = first keyframe) of step 0.
    pub t_begin: f64,
    /// Ego states per step.
    pub ego: Vec<EgoState>,
    /// Agents.
    pub agents: Vec<AgentTrack>,
    /// Junction entries forced after a vehicle overran a stop (should be 0).
    pub forced_entries: usize,
    /// The ego's planned route (lane centrelines), one point per metre of [`EgoState::route_s`].
    pub ego_route: Vec<[f64; 2]>,
}

fn lerp_angle(a: f64, b: f64, t: f64) -> f64 {
    wrap_angle(a + wrap_angle(b - a) * t)
}

/// Step index and fraction for scene time `t`.
fn locate(t_begin: f64, n: usize, t: f64) -> (usize, f64) {
    if n < 2 {
        return (0, 0.0);
    }
    let x = ((t - t_begin) / SIM_DT).clamp(0.0, (n - 1) as f64);
    let i = (x.floor() as usize).min(n - 2);
    (i, x - i as f64)
}

impl AgentTrack {
    /// State at scene time `t` (linear interpolation between steps, clamped to the run).
    pub fn at(&self, t_begin: f64, t: f64) -> AgentState {
        if self.states.len() == 1 {
            return self.states[0];
        }
        let (i, f) = locate(t_begin, self.states.len(), t);
        let (a, b) = (self.states[i], self.states[i + 1]);
        AgentState {
            x: a.x + (b.x - a.x) * f,
            y: a.y + (b.y - a.y) * f,
            yaw: lerp_angle(a.yaw, b.yaw, f),
            v: a.v + (b.v - a.v) * f,
        }
    }

    /// The agent's box at scene time `t`.
    pub fn obb_at(&self, t_begin: f64, t: f64) -> Obb {
        let s = self.at(t_begin, t);
        Obb::standing(DVec2::new(s.x, s.y), BOX_CLEARANCE, self.spec.size, s.yaw)
    }

    /// Velocity (global, m/s) at scene time `t`: the finite difference of the recorded positions
    /// around `t`, which is the derivative of the interpolated path.
    pub fn velocity_at(&self, t_begin: f64, t: f64) -> DVec2 {
        if self.states.len() < 2 {
            return DVec2::ZERO;
        }
        let (i, _) = locate(t_begin, self.states.len(), t);
        let (a, b) = (self.states[i], self.states[i + 1]);
        DVec2::new(b.x - a.x, b.y - a.y) / SIM_DT
    }

    /// Whether the agent ever moves.
    pub fn is_static(&self) -> bool {
        self.states.len() == 1
    }
}

impl SimOutput {
    /// Ego state at scene time `t`.
    pub fn ego_at(&self, t: f64) -> EgoState {
        let (i, f) = locate(self.t_begin, self.ego.len(), t);
        if self.ego.len() < 2 {
            return self.ego[0];
        }
        let (a, b) = (self.ego[i], self.ego[i + 1]);
        let l = |p: f64, q: f64| p + (q - p) * f;
        EgoState {
            x: l(a.x, b.x),
            y: l(a.y, b.y),
            yaw: lerp_angle(a.yaw, b.yaw, f),
            v: l(a.v, b.v),
            a: a.a,
            kappa: l(a.kappa, b.kappa),
            steer: l(a.steer, b.steer),
            odometer: l(a.odometer, b.odometer),
            indicator: a.indicator,
            route_s: l(a.route_s, b.route_s),
        }
    }

    /// Scene time of the last step.
    pub fn t_end(&self) -> f64 {
        self.t_begin + (self.ego.len().saturating_sub(1)) as f64 * SIM_DT
    }
}

/// The ego vehicle's body (a Renault Zoe): length, width, height (m).
pub const EGO_SIZE: [f64; 3] = [4.084, 1.73, 1.562];
/// Distance from the rear axle forward to the body centre (m).
pub const EGO_CENTER_AHEAD: f64 = 1.292;
/// Wheelbase (m).
pub const EGO_WHEELBASE: f64 = 2.588;

/// The ego's body box for a state.
pub fn ego_obb(e: &EgoState) -> Obb {
    let c = DVec2::new(e.x, e.y) + DVec2::new(e.yaw.pcos(), e.yaw.psin()) * EGO_CENTER_AHEAD;
    Obb::standing(c, 0.0, EGO_SIZE, e.yaw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::LookStyle;

    #[test]
    fn interpolation_between_steps() {
        let look = Look {
            style: LookStyle::Car,
            primary: [0.5; 3],
            secondary: [0.5; 3],
        };
        let spec = AgentSpec {
            id: 0,
            kind: AgentKind::Car,
            size: [4.0, 2.0, 1.5],
            look,
            parked: false,
        };
        let states = (0..10)
            .map(|i| AgentState {
                x: i as f64 * 0.5,
                y: 0.0,
                yaw: 0.0,
                v: 10.0,
            })
            .collect();
        let t = AgentTrack { spec, states };
        let s = t.at(-1.0, -1.0 + 0.075);
        assert!((s.x - 0.75).abs() < 1e-12);
        assert!((t.velocity_at(-1.0, -0.9).x - 10.0).abs() < 1e-9);
        let last = t.at(-1.0, 100.0);
        assert!((last.x - 4.5).abs() < 1e-12);
        assert!((lerp_angle(3.0, -3.0, 0.5).abs() - std::f64::consts::PI).abs() < 0.15);
    }
}
