//! The devkit's box filtering and greedy centre-distance matching, shared by the detection and
//! the motion evaluation (`nuscenes/eval/common/loaders.py::filter_eval_boxes`,
//! `nuscenes/eval/detection/algo.py::accumulate`).

use glam::{DMat3, DVec3};
use momad_dataloader::geometry::quat_from_wxyz;

/// xy distance of a box centre to the ego pose, as `EvalBox.ego_dist`.
pub fn ego_distance(translation: &[f64; 3], ego_translation: &[f64; 3]) -> f64 {
    let dx = translation[0] - ego_translation[0];
    let dy = translation[1] - ego_translation[1];
    (dx * dx + dy * dy).sqrt()
}

/// xy centre distance, as the devkit's `center_distance` (`‖pred[:2] − gt[:2]‖`).
pub fn center_distance(gt: &[f64; 3], pred: &[f64; 3]) -> f64 {
    let dx = pred[0] - gt[0];
    let dy = pred[1] - gt[1];
    (dx * dx + dy * dy).sqrt()
}

/// Rotation matrix of a `[w, x, y, z]` quaternion the way pyquaternion builds it: normalised
/// first unless it is already unit to 1e-14.
pub fn rotation_matrix(q_wxyz: &[f64; 4]) -> DMat3 {
    let ss: f64 = q_wxyz.iter().map(|v| v * v).sum();
    let q = if (1.0 - ss).abs() < 1e-14 {
        glam::DQuat::from_xyzw(q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0])
    } else {
        quat_from_wxyz(*q_wxyz)
    };
    DMat3::from_quat(q)
}

/// The devkit's `quaternion_yaw`: the angle of `R · [1, 0, 0]` in the xy plane.
pub fn quaternion_yaw(q_wxyz: &[f64; 4]) -> f64 {
    let v = rotation_matrix(q_wxyz) * DVec3::X;
    v.y.atan2(v.x)
}

/// The devkit's `angle_diff(x, y, period)`: the signed smallest difference from `y` to `x`.
pub fn angle_diff(x: f64, y: f64, period: f64) -> f64 {
    let mut diff = (x - y + period / 2.0).rem_euclid(period) - period / 2.0;
    if diff > std::f64::consts::PI {
        diff -= 2.0 * std::f64::consts::PI;
    }
    diff
}

/// The devkit's `points_in_box` for one point: the box (`[w, l, h]`, centre, rotation) is
/// spanned from its first corner and the projections are tested inclusively.
pub fn point_in_box(
    point: &[f64; 3],
    center: &[f64; 3],
    size_wlh: &[f64; 3],
    rotation_wxyz: &[f64; 4],
) -> bool {
    let r = rotation_matrix(rotation_wxyz);
    let c = DVec3::from_array(*center);
    let (w, l, h) = (size_wlh[0], size_wlh[1], size_wlh[2]);
    let corner =
        |sx: f64, sy: f64, sz: f64| r * DVec3::new(l / 2.0 * sx, w / 2.0 * sy, h / 2.0 * sz) + c;
    let p1 = corner(1.0, 1.0, 1.0);
    let p_x = corner(-1.0, 1.0, 1.0);
    let p_y = corner(1.0, -1.0, 1.0);
    let p_z = corner(1.0, 1.0, -1.0);
    let (i, j, k) = (p_x - p1, p_y - p1, p_z - p1);
    let v = DVec3::from_array(*point) - p1;
    let within = |axis: DVec3| {
        let d = axis.dot(v);
        0.0 <= d && d <= axis.dot(axis)
    };
    within(i) && within(j) && within(k)
}

/// Evaluation order of predictions: descending score, ties broken towards the larger index, as
/// `[i for (v, i) in sorted((v, i) for (i, v) in enumerate(confs))][::-1]`. Scores must not be
/// NaN (the devkit asserts it).
pub fn score_order(scores: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| {
        scores[b]
            .partial_cmp(&scores[a])
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(b.cmp(&a))
    });
    idx
}

/// One prediction as the greedy matcher sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchPred {
    /// Index of the sample the prediction belongs to.
    pub sample: usize,
    /// Centre (only xy is used).
    pub translation: [f64; 3],
}

/// Greedy matching of one class at one threshold: for every prediction in `order`, the closest
/// untaken GT of its sample (first one on equal distance) is a match when its centre distance is
/// `< threshold` (strict). Returns, per position in `order`, the matched GT index within that
/// sample's list in `gts`, or `None`.
pub fn greedy_match(
    order: &[usize],
    preds: &[MatchPred],
    gts: &[Vec<[f64; 3]>],
    threshold: f64,
) -> Vec<Option<usize>> {
    let mut taken: Vec<Vec<bool>> = gts.iter().map(|g| vec![false; g.len()]).collect();
    order
        .iter()
        .map(|&p| {
            let pred = &preds[p];
            let sample_gts = gts.get(pred.sample).map(|v| v.as_slice()).unwrap_or(&[]);
            let mut min_dist = f64::INFINITY;
            let mut best = None;
            for (g, gt) in sample_gts.iter().enumerate() {
                if taken[pred.sample][g] {
                    continue;
                }
                let d = center_distance(gt, &pred.translation);
                if d < min_dist {
                    min_dist = d;
                    best = Some(g);
                }
            }
            match best {
                Some(g) if min_dist < threshold => {
                    taken[pred.sample][g] = true;
                    Some(g)
                }
                _ => None,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_go_to_the_later_index() {
        assert_eq!(score_order(&[0.5, 0.9, 0.5, 0.9]), vec![3, 1, 2, 0]);
    }

    #[test]
    fn matching_is_strict_and_greedy() {
        let gts = vec![vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]];
        let preds = vec![
            MatchPred {
                sample: 0,
                translation: [0.6, 0.0, 0.0],
            },
            MatchPred {
                sample: 0,
                translation: [0.4, 0.0, 0.0],
            },
        ];
        // Pred 0 first: takes GT 1 (0.4 away); pred 1 then takes GT 0.
        assert_eq!(
            greedy_match(&[0, 1], &preds, &gts, 1.0),
            vec![Some(1), Some(0)]
        );
        // At threshold 0.4 the distance 0.4 is not a match (strict).
        assert_eq!(greedy_match(&[1], &preds, &gts, 0.4), vec![None]);
        // Equal distance: the first GT wins.
        let mid = vec![MatchPred {
            sample: 0,
            translation: [0.5, 0.0, 0.0],
        }];
        assert_eq!(greedy_match(&[0], &mid, &gts, 1.0), vec![Some(0)]);
    }

    #[test]
    fn point_in_box_is_inclusive() {
        // 2 m long (x), 1 m wide, 1 m high, rotated 90° about z: spans y ∈ [−1, 1], x ∈ [−0.5, 0.5].
        let q = [
            std::f64::consts::FRAC_1_SQRT_2,
            0.0,
            0.0,
            std::f64::consts::FRAC_1_SQRT_2,
        ];
        let size = [1.0, 2.0, 1.0];
        assert!(point_in_box(&[0.0, 0.9, 0.0], &[0.0; 3], &size, &q));
        assert!(!point_in_box(&[0.9, 0.0, 0.0], &[0.0; 3], &size, &q));
        assert!(point_in_box(
            &[0.0, 0.0, 0.5],
            &[0.0; 3],
            &[1.0, 1.0, 1.0],
            &[1.0, 0.0, 0.0, 0.0]
        ));
    }

    #[test]
    fn angle_diff_periods() {
        use std::f64::consts::PI;
        assert!((angle_diff(0.1, -0.1, 2.0 * PI) - 0.2).abs() < 1e-12);
        assert!((angle_diff(PI - 0.05, -PI + 0.05, 2.0 * PI) + 0.1).abs() < 1e-12);
        // Barrier: period π, a flipped box has no orientation error.
        assert!(angle_diff(PI / 2.0 + PI, PI / 2.0, PI).abs() < 1e-12);
        assert!((quaternion_yaw(&[(0.3f64).cos(), 0.0, 0.0, (0.3f64).sin()]) - 0.6).abs() < 1e-12);
    }
}
