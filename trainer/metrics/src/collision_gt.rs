//! The collision ground truth of the planning evaluation (the reference's `fut_boxes`): for every
//! sample `n` and future step `k`, the GT boxes of sample `n + k + 1` of the same scene, moved
//! from that sample's lidar frame into sample `n`'s (centre by the rigid transform, yaw plus the
//! transform's 2×2 rotation angle). All annotated categories with at least one lidar point are
//! used, without class or range filter.

use std::collections::BTreeMap;

use glam::{DAffine3, DVec3};
use momad_dataloader::sample::Sample;
use serde::{Deserialize, Serialize};

use super::collision::BevBox;

/// The future GT boxes of one sample, one list per future step, in the sample's lidar frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CollisionGt {
    /// `steps[k]`: the boxes of the sample `k + 1` keyframes later (empty past the scene end).
    pub steps: Vec<Vec<BevBox>>,
}

/// The BEV boxes of `sample` with at least one lidar point, moved by `transform` (a map from
/// `sample`'s lidar frame into the target lidar frame).
pub fn transformed_boxes(sample: &Sample, transform: &DAffine3) -> Vec<BevBox> {
    let m = transform.matrix3;
    let dyaw = m.x_axis.y.atan2(m.x_axis.x);
    sample
        .boxes
        .iter()
        .filter(|b| b.num_lidar_pts >= 1)
        .map(|b| {
            let c = transform.transform_point3(DVec3::from_array(b.center));
            BevBox {
                center: [c.x, c.y],
                length: f64::from(b.size_lwh[0]),
                width: f64::from(b.size_lwh[1]),
                yaw: f64::from(b.yaw) + dyaw,
            }
        })
        .collect()
}

/// Builds the collision GT of every sample (same order as `samples`) over `steps` future steps.
/// The future samples are found by scene token and keyframe index, so `samples` may be any
/// selection; a future keyframe that is not in `samples` leaves its step empty.
pub fn collision_gt_from_samples(samples: &[Sample], steps: usize) -> Vec<CollisionGt> {
    let index: BTreeMap<(&str, usize), usize> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| ((s.scene_token.as_str(), s.frame_index), i))
        .collect();
    samples
        .iter()
        .map(|s| {
            let global2lidar = s.lidar2global().inverse();
            let steps = (0..steps)
                .map(
                    |k| match index.get(&(s.scene_token.as_str(), s.frame_index + k + 1)) {
                        Some(&j) => transformed_boxes(
                            &samples[j],
                            &(global2lidar * samples[j].lidar2global()),
                        ),
                        None => Vec::new(),
                    },
                )
                .collect();
            CollisionGt { steps }
        })
        .collect()
}
