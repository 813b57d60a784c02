//! Computing the model's anchor file ([`AnchorSet`]) from training samples (`momad data kmeans`),
//! as the reference's `tools/kmeans/*.py`:
//!
//! - det: k-means on the centres of GT boxes of the 10 classes within `model.det.gt_radius_m`,
//!   padded to box states with log sizes 1, heading +y and zero velocity;
//! - map: k-means on the mean point of every map polyline, each centre turned into a vertical
//!   8 m segment of `model.map.num_points` points;
//! - motion: per class, k-means (6) on the 12 cumulative future positions of agents whose 12
//!   steps are all valid and that lie within the GT radius, rotated into the agent frame (x along
//!   the heading);
//! - plan: per command (right, left, straight), k-means (6) on the 6 cumulative ego positions of
//!   samples whose first 6 steps are valid.
//!
//! A group without data keeps the default anchors of [`AnchorSet::default_for`].

use momad_dataloader::classes::Command;
use momad_dataloader::sample::Sample;
use momad_model::anchor_set::{
    AnchorTensor, MOTION_MODES, MOTION_STEPS, PLAN_MODES, PLAN_STEPS, box_anchor_from_centre,
    polyline_anchor_from_centre,
};
use momad_model::config::{BOX_STATE_DIMS, NUM_DET_CLASSES};
use momad_model::kmeans::{KMeansConfig, kmeans};
use momad_model::{AnchorSet, ModelConfig};

/// Settings of the anchor computation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnchorSettings {
    /// Seed of every k-means run.
    pub seed: u64,
    /// Lloyd iterations per run.
    pub max_iterations: usize,
    /// Points per run above which an evenly strided subset is used.
    pub max_points: usize,
}

impl Default for AnchorSettings {
    fn default() -> Self {
        Self {
            seed: 0,
            max_iterations: 100,
            max_points: 200_000,
        }
    }
}

/// Every `⌈n / max⌉`-th row of `points` (`dims` wide).
fn subsample(points: Vec<f32>, dims: usize, max: usize) -> Vec<f32> {
    let n = points.len() / dims;
    if n <= max || max == 0 {
        return points;
    }
    let stride = n.div_ceil(max);
    (0..n)
        .step_by(stride)
        .flat_map(|i| points[i * dims..(i + 1) * dims].to_vec())
        .collect()
}

fn run(points: Vec<f32>, dims: usize, k: usize, salt: u64, s: &AnchorSettings) -> Option<Vec<f32>> {
    let points = subsample(points, dims, s.max_points);
    kmeans(
        &points,
        dims,
        KMeansConfig {
            k,
            max_iterations: s.max_iterations,
            seed: s.seed ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        },
    )
}

/// Computes the anchor set from `samples` (typically the training split).
pub fn compute_anchor_set(
    samples: &[Sample],
    config: &ModelConfig,
    settings: &AnchorSettings,
) -> AnchorSet {
    let mut set = AnchorSet::default_for(config);
    let r2 = config.det.gt_radius_m * config.det.gt_radius_m;
    let in_range = |c: &[f64; 3]| c[0] * c[0] + c[1] * c[1] <= r2;

    let centres: Vec<f32> = samples
        .iter()
        .flat_map(|s| s.detection_boxes())
        .filter(|b| in_range(&b.center))
        .flat_map(|b| b.center.map(|v| v as f32))
        .collect();
    if let Some(c) = run(centres, 3, config.det.num_anchors, 1, settings) {
        let data: Vec<f32> = c
            .chunks_exact(3)
            .flat_map(|p| box_anchor_from_centre(p[0], p[1], p[2]))
            .collect();
        set.det = AnchorTensor::new(vec![config.det.num_anchors, BOX_STATE_DIMS], data);
    }

    let means: Vec<f32> = samples
        .iter()
        .flat_map(|s| s.map.iter())
        .filter(|e| !e.points.is_empty())
        .flat_map(|e| {
            let n = e.points.len() as f32;
            let (sx, sy) = e
                .points
                .iter()
                .fold((0.0f32, 0.0f32), |(x, y), p| (x + p[0], y + p[1]));
            [sx / n, sy / n]
        })
        .collect();
    let m = config.map.num_points;
    if let Some(c) = run(means, 2, config.map.num_anchors, 2, settings) {
        let data: Vec<f32> = c
            .chunks_exact(2)
            .flat_map(|p| polyline_anchor_from_centre(p[0], p[1], m))
            .collect();
        set.map = AnchorTensor::new(vec![config.map.num_anchors, 2 * m], data);
    }

    let per_mode = MOTION_STEPS * 2;
    for class in 0..NUM_DET_CLASSES {
        let trajs: Vec<f32> = samples
            .iter()
            .flat_map(|s| s.detection_boxes())
            .filter(|b| b.label.map(|l| l.index()) == Some(class) && in_range(&b.center))
            .filter(|b| {
                b.future.mask.len() >= MOTION_STEPS
                    && b.future.mask[..MOTION_STEPS].iter().all(|v| *v)
            })
            .flat_map(|b| {
                let (c, s) = (b.yaw.cos(), b.yaw.sin());
                b.future.positions()[..MOTION_STEPS]
                    .iter()
                    .flat_map(|p| [c * p[0] + s * p[1], -s * p[0] + c * p[1]])
                    .collect::<Vec<_>>()
            })
            .collect();
        if let Some(c) = run(trajs, per_mode, MOTION_MODES, 10 + class as u64, settings) {
            let start = class * MOTION_MODES * per_mode;
            set.motion.data[start..start + MOTION_MODES * per_mode].copy_from_slice(&c);
        }
    }

    let per_plan = PLAN_STEPS * 2;
    for command in Command::ALL {
        let trajs: Vec<f32> = samples
            .iter()
            .filter(|s| s.command == command)
            .filter(|s| {
                s.ego_future.mask.len() >= PLAN_STEPS
                    && s.ego_future.mask[..PLAN_STEPS].iter().all(|v| *v)
            })
            .flat_map(|s| {
                s.ego_future.positions()[..PLAN_STEPS]
                    .iter()
                    .flatten()
                    .copied()
                    .collect::<Vec<_>>()
            })
            .collect();
        if let Some(c) = run(
            trajs,
            per_plan,
            PLAN_MODES,
            20 + command.index() as u64,
            settings,
        ) {
            let start = command.index() * PLAN_MODES * per_plan;
            set.plan.data[start..start + PLAN_MODES * per_plan].copy_from_slice(&c);
        }
    }
    set
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subsample_is_strided() {
        let pts: Vec<f32> = (0..20).map(|i| i as f32).collect();
        assert_eq!(
            subsample(pts.clone(), 2, 4),
            vec![0.0, 1.0, 6.0, 7.0, 12.0, 13.0, 18.0, 19.0]
        );
        assert_eq!(subsample(pts.clone(), 2, 100), pts);
    }
}
