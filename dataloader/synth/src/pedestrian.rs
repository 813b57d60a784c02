//! Pedestrians walking the town's pedestrian network: along sidewalks, around corners and over
//! zebra crossings, keeping to the right of their walking direction so that opposite flows never
//! touch, slowing for sharp turns and waiting at the kerb until it is safe to cross.

use glam::DVec2;
use momad_dataloader::portable_math::PortableMath;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::town::{PedEdgeKind, Town};
use super::track::{AgentSpec, AgentState};
use momad_dataloader::geometry::wrap_angle;

/// Largest heading change rate of a walker's body (rad/s).
const YAW_RATE: f64 = 4.0;

/// A walking pedestrian.
#[derive(Debug, Clone)]
pub struct Walker {
    /// The agent.
    pub spec: AgentSpec,
    /// Current edge.
    pub edge: usize,
    /// Walking from `nodes[0]` to `nodes[1]` of the edge.
    pub forward: bool,
    /// Distance walked along the edge (m).
    pub s: f64,
    /// Speed (m/s).
    pub v: f64,
    /// Preferred speed (m/s).
    pub v_des: f64,
    /// Offset to the right of the walking direction (m).
    pub lateral: f64,
    /// The edge after this one.
    pub next: Option<(usize, bool)>,
    /// Crossing this walker is on or has committed to.
    pub on_crossing: Option<usize>,
    /// Body heading (rad), smoothed.
    pub yaw: f64,
    /// Route choices.
    pub rng: ChaCha8Rng,
}

impl Walker {
    /// Length of the current edge.
    pub fn edge_len(&self, town: &Town) -> f64 {
        town.ped_edges[self.edge].path.length()
    }

    /// Position and path heading at the current distance.
    pub fn path_pose(&self, town: &Town) -> (DVec2, f64) {
        pose_on(town, self.edge, self.forward, self.s, self.lateral)
    }

    /// Picks the edge after the current one: never straight back unless it is the only way, and
    /// takes a crossing with a fair chance when one starts here.
    pub fn choose_next(&mut self, town: &Town) -> (usize, bool) {
        let e = &town.ped_edges[self.edge];
        let node = if self.forward { e.nodes[1] } else { e.nodes[0] };
        let options: Vec<usize> = town.ped_nodes[node]
            .edges
            .iter()
            .copied()
            .filter(|&x| x != self.edge)
            .collect();
        let pick = if options.is_empty() {
            self.edge
        } else {
            let crossing: Vec<usize> = options
                .iter()
                .copied()
                .filter(|&x| matches!(town.ped_edges[x].kind, PedEdgeKind::Crossing(_)))
                .collect();
            let other: Vec<usize> = options
                .iter()
                .copied()
                .filter(|x| !crossing.contains(x))
                .collect();
            if !crossing.is_empty() && (other.is_empty() || self.rng.random_bool(0.45)) {
                crossing[self.rng.random_range(0..crossing.len())]
            } else {
                other[self.rng.random_range(0..other.len())]
            }
        };
        let forward = town.ped_edges[pick].nodes[0] == node;
        (pick, forward)
    }

    /// The state to record.
    pub fn state(&self, town: &Town) -> AgentState {
        let (p, _) = self.path_pose(town);
        AgentState {
            x: p.x,
            y: p.y,
            yaw: self.yaw,
            v: self.v,
        }
    }

    /// Turns the body towards the path heading.
    pub fn turn_body(&mut self, town: &Town, dt: f64) {
        let (_, h) = self.path_pose(town);
        let d = wrap_angle(h - self.yaw).clamp(-YAW_RATE * dt, YAW_RATE * dt);
        self.yaw = wrap_angle(self.yaw + d);
    }
}

/// Distance over which a walker's lateral offset fades out towards the network nodes (m), so that
/// the path stays continuous where edges meet at an angle.
const TAPER: f64 = 1.5;

/// Position and walking heading at distance `s` along `edge` walked in direction `forward`, shifted
/// `lateral` metres to the right (fading to the centreline at both nodes).
pub fn pose_on(town: &Town, edge: usize, forward: bool, s: f64, lateral: f64) -> (DVec2, f64) {
    let path = &town.ped_edges[edge].path;
    let len = path.length();
    let (p, h) = path.at_smooth(if forward { s } else { len - s });
    let h = if forward {
        h
    } else {
        wrap_angle(h + std::f64::consts::PI)
    };
    let right = DVec2::new(h.psin(), -h.pcos());
    let fade = (s / TAPER).min((len - s) / TAPER).clamp(0.0, 1.0);
    let fade = fade * fade * (3.0 - 2.0 * fade);
    (p + right * lateral * fade, h)
}

/// Heading change between the end of one walked edge and the start of the next (rad, absolute).
pub fn turn_angle(town: &Town, a: (usize, bool), b: (usize, bool)) -> f64 {
    let la = town.ped_edges[a.0].path.length();
    let (_, ha) = pose_on(town, a.0, a.1, (la - 0.3).max(0.0), 0.0);
    let (_, hb) = pose_on(town, b.0, b.1, 0.3, 0.0);
    wrap_angle(hb - ha).abs()
}
