//! SparseDrive's collision-aware plan selection (spec §7.1, `HierarchicalPlanningDecoder`):
//! ego boxes along every candidate and agent boxes along their top-1 forecast are tested for
//! overlap step by step; a colliding candidate loses [`COLLISION_PENALTY`] on its logit unless
//! every candidate of the command collides; the plan is the best candidate of the command.
//!
//! Host code. Headings along a trajectory: the start point is prepended, central differences in
//! between, the last step from the last two points; a trajectory that moves less than
//! [`STATIC_DISTANCE_M`] keeps its start heading. The ego box is the reference's
//! `4.08 × 1.73 m × 1.1`, shifted [`EGO_FORWARD_OFFSET_M`] forward along its heading (the
//! reference intends this shift but indexes the wrong axis, so it never applies it).

use crate::config::BOX_STATE_DIMS;

/// Ego box length (m).
pub const EGO_LENGTH_M: f32 = 4.08;
/// Ego box width (m).
pub const EGO_WIDTH_M: f32 = 1.73;
/// Scale on the ego box.
pub const EGO_DIM_SCALE: f32 = 1.1;
/// Forward shift of the ego box centre along its heading (m).
pub const EGO_FORWARD_OFFSET_M: f32 = 0.5;
/// Agents with a detection confidence below this are ignored.
pub const AGENT_SCORE_THRESHOLD: f32 = 0.5;
/// Trajectories shorter than this keep their start heading (m).
pub const STATIC_DISTANCE_M: f32 = 0.5;
/// Logit penalty of a colliding candidate.
pub const COLLISION_PENALTY: f32 = -999.0;
/// Ego heading at the start of a plan (lidar +y is forward).
pub const EGO_START_YAW: f32 = std::f32::consts::FRAC_PI_2;

/// An agent's forecast box track.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentTrack {
    /// Current BEV centre.
    pub center: [f32; 2],
    /// `[l, w]` (m).
    pub size_lw: [f32; 2],
    /// Current heading.
    pub yaw: f32,
    /// Absolute future centres (the top-1 mode, cut to the plan's steps).
    pub trajectory: Vec<[f32; 2]>,
}

/// Headings of the points of `traj` that starts at `origin` with heading `start_yaw`.
pub fn headings(origin: [f32; 2], start_yaw: f32, traj: &[[f32; 2]]) -> Vec<f32> {
    let n = traj.len();
    let Some(last) = traj.last() else {
        return Vec::new();
    };
    if (last[0] - origin[0]).hypot(last[1] - origin[1]) < STATIC_DISTANCE_M {
        return vec![start_yaw; n];
    }
    let pt = |i: usize| if i == 0 { origin } else { traj[i - 1] };
    (1..=n)
        .map(|i| {
            let (a, b) = if i < n {
                (pt(i - 1), pt(i + 1))
            } else {
                (pt(n - 1), pt(n))
            };
            (b[1] - a[1]).atan2(b[0] - a[0])
        })
        .collect()
}

/// The 4 corners of a box.
pub fn corners(center: [f32; 2], size_lw: [f32; 2], yaw: f32) -> [[f32; 2]; 4] {
    let (c, s) = (yaw.cos(), yaw.sin());
    let (hl, hw) = (size_lw[0] / 2.0, size_lw[1] / 2.0);
    let mut out = [[0.0; 2]; 4];
    for (k, (a, b)) in [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
        .iter()
        .enumerate()
    {
        out[k] = [
            center[0] + a * hl * c - b * hw * s,
            center[1] + a * hl * s + b * hw * c,
        ];
    }
    out
}

fn inside(p: [f32; 2], center: [f32; 2], size_lw: [f32; 2], yaw: f32) -> bool {
    let (dx, dy) = (p[0] - center[0], p[1] - center[1]);
    let (c, s) = (yaw.cos(), yaw.sin());
    let along = dx * c + dy * s;
    let across = -dx * s + dy * c;
    along.abs() <= size_lw[0] / 2.0 && across.abs() <= size_lw[1] / 2.0
}

/// Whether two boxes overlap by the reference's test: a corner of either lies inside the other.
pub fn boxes_collide(a: ([f32; 2], [f32; 2], f32), b: ([f32; 2], [f32; 2], f32)) -> bool {
    corners(a.0, a.1, a.2)
        .iter()
        .any(|p| inside(*p, b.0, b.1, b.2))
        || corners(b.0, b.1, b.2)
            .iter()
            .any(|p| inside(*p, a.0, a.1, a.2))
}

/// Agent tracks of one slot from the last det layer and the motion head (host data):
/// `boxes [A, 11]`, `confidence [A]` (max-class probability), `motion_cls [A, M]`,
/// `motion_reg [A, M, Tm, 2]` offsets; tracks are cut to `steps`.
pub fn agent_tracks(
    boxes: &[f32],
    confidence: &[f32],
    motion_cls: &[f32],
    motion_reg: &[f32],
    modes: usize,
    motion_steps: usize,
    steps: usize,
) -> Vec<AgentTrack> {
    let mut out = Vec::new();
    for (i, &conf) in confidence.iter().enumerate() {
        if conf < AGENT_SCORE_THRESHOLD {
            continue;
        }
        let bx = &boxes[i * BOX_STATE_DIMS..(i + 1) * BOX_STATE_DIMS];
        let cls = &motion_cls[i * modes..(i + 1) * modes];
        let best = (0..modes).fold(0, |b, m| if cls[m] > cls[b] { m } else { b });
        let base = (i * modes + best) * motion_steps * 2;
        let mut p = [bx[0], bx[1]];
        let trajectory = (0..steps.min(motion_steps))
            .map(|t| {
                p[0] += motion_reg[base + 2 * t];
                p[1] += motion_reg[base + 2 * t + 1];
                p
            })
            .collect();
        out.push(AgentTrack {
            center: [bx[0], bx[1]],
            size_lw: [bx[3].exp(), bx[4].exp()],
            yaw: bx[6].atan2(bx[7]),
            trajectory,
        });
    }
    out
}

/// Whether each ego candidate (cumulative positions from the lidar origin) collides with any
/// agent at any common step.
pub fn candidate_collisions(candidates: &[Vec<[f32; 2]>], agents: &[AgentTrack]) -> Vec<bool> {
    let ego_size = [EGO_LENGTH_M * EGO_DIM_SCALE, EGO_WIDTH_M * EGO_DIM_SCALE];
    let agent_yaws: Vec<Vec<f32>> = agents
        .iter()
        .map(|a| headings(a.center, a.yaw, &a.trajectory))
        .collect();
    candidates
        .iter()
        .map(|cand| {
            let yaws = headings([0.0, 0.0], EGO_START_YAW, cand);
            cand.iter().enumerate().any(|(t, p)| {
                let yaw = yaws[t];
                let centre = [
                    p[0] + EGO_FORWARD_OFFSET_M * yaw.cos(),
                    p[1] + EGO_FORWARD_OFFSET_M * yaw.sin(),
                ];
                agents.iter().zip(&agent_yaws).any(|(a, ay)| {
                    t < a.trajectory.len()
                        && boxes_collide(
                            (centre, ego_size, yaw),
                            (a.trajectory[t], a.size_lw, ay[t]),
                        )
                })
            })
        })
        .collect()
}

/// The selected candidate: the best logit among the `modes` candidates of `command`
/// (command-major layout), colliding ones penalised unless all of them collide. Ties keep the
/// lower index.
pub fn select_candidate(
    logits: &[f32],
    command: usize,
    modes: usize,
    collisions: Option<&[bool]>,
) -> usize {
    let range = command * modes..(command + 1) * modes;
    let all_collide = collisions.is_some_and(|c| c[range.clone()].iter().all(|v| *v));
    let score = |k: usize| {
        let penalty = match collisions {
            Some(c) if c[k] && !all_collide => COLLISION_PENALTY,
            _ => 0.0,
        };
        logits[k] + penalty
    };
    range
        .clone()
        .fold(range.start, |b, k| if score(k) > score(b) { k } else { b })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headings_follow_the_path_and_static_paths_keep_the_start() {
        let y = headings(
            [0.0, 0.0],
            EGO_START_YAW,
            &[[0.0, 1.0], [1.0, 2.0], [2.0, 2.0]],
        );
        // step 1: (1, 2) − (0, 0); step 2: (2, 2) − (0, 1); step 3: (2, 2) − (1, 2)
        assert!((y[0] - 2.0f32.atan2(1.0)).abs() < 1e-6);
        assert!((y[1] - 1.0f32.atan2(2.0)).abs() < 1e-6);
        assert!(y[2].abs() < 1e-6);
        assert_eq!(
            headings([0.0, 0.0], 0.3, &[[0.1, 0.1], [0.2, 0.1]]),
            vec![0.3, 0.3]
        );
    }

    #[test]
    fn collisions_penalise_only_colliding_candidates() {
        // candidate 0 drives straight into an agent parked 6 m ahead; candidate 1 swerves right
        let straight: Vec<[f32; 2]> = (1..=6).map(|t| [0.0, 1.5 * t as f32]).collect();
        let swerve: Vec<[f32; 2]> = (1..=6).map(|t| [1.5 * t as f32, 0.3 * t as f32]).collect();
        let agent = AgentTrack {
            center: [0.0, 6.0],
            size_lw: [4.0, 2.0],
            yaw: 0.0,
            trajectory: vec![[0.0, 6.0]; 6],
        };
        let c = candidate_collisions(&[straight.clone(), swerve], &[agent.clone()]);
        assert_eq!(c, vec![true, false]);
        // the straight candidate has the higher logit but collides
        let logits = [2.0, 1.0, 5.0, 0.0];
        assert_eq!(select_candidate(&logits, 0, 2, None), 0);
        assert_eq!(
            select_candidate(&logits, 0, 2, Some(&[true, false, false, false])),
            1
        );
        // everything collides: plain argmax
        assert_eq!(
            select_candidate(&logits, 0, 2, Some(&[true, true, false, false])),
            0
        );
        assert_eq!(
            select_candidate(&logits, 1, 2, Some(&[false, false, true, false])),
            3
        );
        // an agent far away never collides
        let far = AgentTrack {
            center: [40.0, 0.0],
            trajectory: vec![[40.0, 0.0]; 6],
            ..agent
        };
        assert_eq!(candidate_collisions(&[straight], &[far]), vec![false]);
        // box test: rotated overlap and clear separation
        assert!(boxes_collide(
            ([0.0, 0.0], [4.0, 2.0], 0.0),
            ([2.5, 0.0], [2.0, 2.0], 0.7)
        ));
        assert!(!boxes_collide(
            ([0.0, 0.0], [4.0, 2.0], 0.0),
            ([0.0, 3.0], [4.0, 2.0], 0.0)
        ));
    }

    #[test]
    fn agent_tracks_use_the_best_mode_and_the_threshold() {
        // two agents, one below the threshold; 2 modes × 3 steps
        let mut boxes = vec![0.0f32; 22];
        boxes[..11].copy_from_slice(&[5.0, 5.0, 0.0, 1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let conf = [0.9, 0.2];
        let cls = [0.1, 2.0, 0.0, 0.0];
        let mut reg = vec![0.0f32; 2 * 2 * 3 * 2];
        for t in 0..3 {
            reg[(1 * 3 + t) * 2 + 1] = 1.0; // agent 0, mode 1: +1 m in y per step
        }
        let tracks = agent_tracks(&boxes, &conf, &cls, &reg, 2, 3, 2);
        assert_eq!(tracks.len(), 1);
        assert_eq!(tracks[0].trajectory, vec![[5.0, 6.0], [5.0, 7.0]]);
        assert!((tracks[0].size_lw[0] - 1f32.exp()).abs() < 1e-6);
    }
}
