//! Trajectory Prediction Consistency (TPC), the MomAD paper's planning-stability metric, in two
//! variants.
//!
//! # The paper's definition, and how momad reads it
//! The paper defines, "with coordinates transformed",
//! `TPC = (1/N_T) · sqrt( Σ_{i=1..N} (T_t^Pred − T_{t−1}^Pred)² · T_GT^Mask )`, with `N_T` the
//! number of GT trajectories and the mask cutting the steps outside the overlap of the two
//! trajectories. Read literally, with the sum over the `N` samples under one square root, the
//! value scales like `√N / N`: it shrinks as the split grows, so the full validation set
//! (N ≈ 5,000) and Turning-nuScenes (680 samples) could not be compared, and no value near the
//! paper's 0.3–1.5 m could come out. The expression is instead the shape of the reference's L2
//! code, `sqrt(((a − b)² · mask).sum(-1))`, whose sum under the root runs over the **x, y
//! coordinates of one point**; the average over samples sits outside. momad therefore computes,
//! for every step `k`,
//!
//! `TPC[k] = (1/N_k) Σ_i ‖ T_t^i[k] − A_i · T_{t−1}^i[k+1] ‖₂`
//!
//! where `A_i = inv(lidar2global(t)) · lidar2global(t−1)` moves the previous frame's plan into the
//! current lidar frame, the time shift pairs the current step `k` (t + 0.5(k+1) s) with the previous
//! plan's step `k + 1` (the same instant), and `N_k` counts the pairs that overlap at step `k`. The
//! last step has no overlap and no value. The previous frame is the keyframe just before in the
//! same scene; the first keyframe of a scene contributes nothing. The per-step means then go through
//! the same two horizon protocols as L2 ([`super::horizon_series`]).
//!
//! # The released code's variant
//! For comparability with published numbers, [`released_distances`] reproduces MomAD's
//! `planning_eval_roboAD.py`: `‖p_n[k] − p_{n'}[k]‖₂` index-aligned and untransformed, each plan in
//! its own lidar frame, `n'` the previously *evaluated* sample in list order (no reset at scene
//! boundaries), a zero plan for the very first sample, averaged over all evaluated samples.

use glam::{DAffine3, DVec3};
use serde::{Deserialize, Serialize};

/// Which TPC a report shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TpcVariant {
    /// As the paper defines it: transformed, time-shifted, overlap only, per scene.
    Paper,
    /// As the released code computes it: index-aligned, untransformed, list order.
    Released,
}

impl TpcVariant {
    /// Short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            TpcVariant::Paper => "TPC (paper)",
            TpcVariant::Released => "TPC (released code)",
        }
    }
}

/// Paper TPC distances of one pair: `d[k] = ‖current[k] − A · previous[k + 1]‖` for the overlapping
/// steps, `None` for the rest. `previous_to_current` maps the previous lidar frame into the
/// current one (`inv(lidar2global(t)) · lidar2global(t−1)`); plans lie in the z = 0 plane.
pub fn paper_distances(
    current: &[[f64; 2]],
    previous: &[[f64; 2]],
    previous_to_current: &DAffine3,
) -> Vec<Option<f64>> {
    current
        .iter()
        .enumerate()
        .map(|(k, c)| {
            previous.get(k + 1).map(|p| {
                let q = previous_to_current.transform_point3(DVec3::new(p[0], p[1], 0.0));
                let dx = c[0] - q.x;
                let dy = c[1] - q.y;
                (dx * dx + dy * dy).sqrt()
            })
        })
        .collect()
}

/// Released-code TPC distances: `‖current[k] − previous[k]‖`, with a zero plan when there is no
/// previous evaluated sample.
pub fn released_distances(current: &[[f64; 2]], previous: Option<&[[f64; 2]]>) -> Vec<f64> {
    current
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let p = previous
                .and_then(|prev| prev.get(k))
                .copied()
                .unwrap_or([0.0, 0.0]);
            let dx = c[0] - p[0];
            let dy = c[1] - p[1];
            (dx * dx + dy * dy).sqrt()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consistent_plans_under_ego_motion() {
        // The ego moved 2 m forward (+y) and turned 90° left between the frames; the previous plan,
        // seen from the new frame, continues exactly where the current plan goes.
        let previous_to_current = DAffine3::from_rotation_translation(
            glam::DQuat::from_rotation_z(-std::f64::consts::FRAC_PI_2),
            DVec3::new(2.0, 0.0, 0.0),
        );
        let previous: Vec<[f64; 2]> = vec![[0.0, 1.0], [0.0, 2.0], [1.0, 2.0], [2.0, 2.0]];
        let current: Vec<[f64; 2]> = previous[1..]
            .iter()
            .map(|p| {
                let q = previous_to_current.transform_point3(DVec3::new(p[0], p[1], 0.0));
                [q.x, q.y]
            })
            .chain(std::iter::once([9.0, 9.0]))
            .collect();
        let d = paper_distances(&current, &previous, &previous_to_current);
        assert_eq!(d.len(), 4);
        for v in &d[..3] {
            assert!(v.unwrap_or(f64::NAN).abs() < 1e-12);
        }
        assert_eq!(d[3], None);
        // Index-aligned and untransformed, the same plans differ.
        assert!(
            released_distances(&current, Some(&previous))
                .iter()
                .all(|&v| v > 0.5)
        );
    }

    #[test]
    fn released_first_sample_against_zero() {
        assert_eq!(released_distances(&[[3.0, 4.0]], None), vec![5.0]);
    }
}
