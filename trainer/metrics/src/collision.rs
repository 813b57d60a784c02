//! Collision geometry of the planning evaluation (SparseDrive's / MomAD's
//! `planning_eval.py::{get_yaw, check_collision}`), in the lidar frame (x right, y forward).
//!
//! - The ego box is 4.084 m long along its yaw and 1.85 m wide, its centre shifted 0.5 m forward
//!   along the yaw from the trajectory point (the UniAD convention).
//! - The yaw of every step comes from the trajectory: the origin is prepended, central differences
//!   `atan2(p[k+1] − p[k−1])` (with `p[−1] = 0`) for all but the last step, the last step from the
//!   backward difference. When the trajectory moves less than 0.5 m between its first and last
//!   point (`‖p[T−1] − p[0]‖`, as the reference computes it), every yaw is π/2, i.e. straight ahead
//!   (+y).
//! - Boxes are rectangles in the xy plane; two boxes collide when their polygons intersect, and
//!   touching counts (shapely's `intersects`, here `geo`'s [`Intersects`]).

use geo::{Intersects, LineString, Polygon};
use serde::{Deserialize, Serialize};

/// Ego box length along the heading (m).
pub const EGO_LENGTH_M: f64 = 4.084;
/// Ego box width (m).
pub const EGO_WIDTH_M: f64 = 1.85;
/// Forward shift of the ego box centre from the trajectory point (m).
pub const EGO_CENTER_OFFSET_M: f64 = 0.5;
/// Below this first-to-last displacement (m) the trajectory's yaw is taken as straight ahead.
pub const STATIC_DISPLACEMENT_M: f64 = 0.5;

/// An oriented rectangle in the bird's-eye-view plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BevBox {
    /// Centre `[x, y]` (m).
    pub center: [f64; 2],
    /// Extent along the heading (m).
    pub length: f64,
    /// Extent across the heading (m).
    pub width: f64,
    /// Heading, measured from +x towards +y (rad).
    pub yaw: f64,
}

impl BevBox {
    /// The four corners, in the reference's order (`box3d_to_corners(..)[[0, 3, 7, 4], :2]`):
    /// rear-right, rear-left, front-left, front-right in the box frame.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let hl = self.length / 2.0;
        let hw = self.width / 2.0;
        let local = [[-hl, -hw], [-hl, hw], [hl, hw], [hl, -hw]];
        local.map(|[x, y]| {
            [
                c * x - s * y + self.center[0],
                s * x + c * y + self.center[1],
            ]
        })
    }

    /// The rectangle as a `geo` polygon.
    pub fn polygon(&self) -> Polygon<f64> {
        let ring: Vec<(f64, f64)> = self.corners().iter().map(|p| (p[0], p[1])).collect();
        Polygon::new(LineString::from(ring), vec![])
    }

    /// Radius of the circumscribed circle.
    fn radius(&self) -> f64 {
        0.5 * (self.length * self.length + self.width * self.width).sqrt()
    }

    /// Whether the two rectangles intersect (touching counts).
    pub fn intersects(&self, other: &BevBox) -> bool {
        let dx = self.center[0] - other.center[0];
        let dy = self.center[1] - other.center[1];
        // Quick reject with a small margin so that touching is left to the exact test.
        let reach = (self.radius() + other.radius()) * (1.0 + 1e-9) + 1e-9;
        if dx * dx + dy * dy > reach * reach {
            return false;
        }
        self.polygon().intersects(&other.polygon())
    }
}

/// Per-step yaw of a trajectory of cumulative positions (see the module docs).
pub fn trajectory_yaw(traj: &[[f64; 2]]) -> Vec<f64> {
    let n = traj.len();
    if n == 0 {
        return Vec::new();
    }
    let dx = traj[n - 1][0] - traj[0][0];
    let dy = traj[n - 1][1] - traj[0][1];
    if (dx * dx + dy * dy).sqrt() < STATIC_DISPLACEMENT_M {
        return vec![std::f64::consts::FRAC_PI_2; n];
    }
    // traj_cat = [origin, p0, …, p_{n−1}]; yaw of p_k uses traj_cat[k + 2] − traj_cat[k].
    let at = |i: usize| if i == 0 { [0.0, 0.0] } else { traj[i - 1] };
    (0..n)
        .map(|k| {
            let (a, b) = if k + 1 < n {
                (at(k), at(k + 2))
            } else {
                (at(k), at(k + 1))
            };
            (b[1] - a[1]).atan2(b[0] - a[0])
        })
        .collect()
}

/// The ego boxes along a trajectory: yaw from [`trajectory_yaw`], centre shifted forward.
pub fn ego_boxes(traj: &[[f64; 2]]) -> Vec<BevBox> {
    trajectory_yaw(traj)
        .into_iter()
        .zip(traj)
        .map(|(yaw, p)| BevBox {
            center: [
                p[0] + EGO_CENTER_OFFSET_M * yaw.cos(),
                p[1] + EGO_CENTER_OFFSET_M * yaw.sin(),
            ],
            length: EGO_LENGTH_M,
            width: EGO_WIDTH_M,
            yaw,
        })
        .collect()
}

/// Per-step collision flags of a trajectory against the future GT boxes of each step
/// (`boxes[k]` are the boxes at step `k`; missing steps never collide).
pub fn trajectory_collisions(traj: &[[f64; 2]], boxes: &[Vec<BevBox>]) -> Vec<bool> {
    ego_boxes(traj)
        .iter()
        .enumerate()
        .map(|(k, ego)| {
            boxes
                .get(k)
                .is_some_and(|step| step.iter().any(|b| ego.intersects(b)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_2;

    use super::*;

    #[test]
    fn yaw_of_straight_and_static_trajectories() {
        let straight: Vec<[f64; 2]> = (1..=6).map(|k| [0.0, 2.0 * k as f64]).collect();
        for y in trajectory_yaw(&straight) {
            assert!((y - FRAC_PI_2).abs() < 1e-12);
        }
        // Moving right along +x: yaw 0.
        let right: Vec<[f64; 2]> = (1..=6).map(|k| [k as f64, 0.0]).collect();
        for y in trajectory_yaw(&right) {
            assert!(y.abs() < 1e-12);
        }
        // Less than 0.5 m between first and last point: π/2 even though it points along +x.
        let slow: Vec<[f64; 2]> = (1..=6).map(|k| [1.0 + 0.05 * k as f64, 0.0]).collect();
        assert_eq!(trajectory_yaw(&slow), vec![FRAC_PI_2; 6]);
    }

    #[test]
    fn yaw_uses_central_differences_with_the_origin() {
        let traj = [[1.0, 1.0], [1.0, 3.0], [4.0, 3.0]];
        let yaw = trajectory_yaw(&traj);
        assert!((yaw[0] - (3.0f64).atan2(1.0)).abs() < 1e-12); // p1 − origin
        assert!((yaw[1] - (2.0f64).atan2(3.0)).abs() < 1e-12); // p2 − p0
        assert!(yaw[2].abs() < 1e-12); // p2 − p1 (backward)
    }

    #[test]
    fn ego_box_geometry() {
        let boxes = ego_boxes(&[[0.0, 5.0], [0.0, 10.0]]);
        let b = boxes[1];
        assert!((b.center[1] - 10.5).abs() < 1e-12);
        let c = b.corners();
        let xs: Vec<f64> = c.iter().map(|p| p[0]).collect();
        let ys: Vec<f64> = c.iter().map(|p| p[1]).collect();
        let (xmin, xmax) = (
            xs.iter().cloned().fold(f64::MAX, f64::min),
            xs.iter().cloned().fold(f64::MIN, f64::max),
        );
        let (ymin, ymax) = (
            ys.iter().cloned().fold(f64::MAX, f64::min),
            ys.iter().cloned().fold(f64::MIN, f64::max),
        );
        assert!((xmax - xmin - EGO_WIDTH_M).abs() < 1e-9);
        assert!((ymax - ymin - EGO_LENGTH_M).abs() < 1e-9);
    }

    #[test]
    fn touching_counts_as_collision() {
        let a = BevBox {
            center: [0.0, 0.0],
            length: 2.0,
            width: 2.0,
            yaw: 0.0,
        };
        let touching = BevBox {
            center: [2.0, 0.0],
            length: 2.0,
            width: 2.0,
            yaw: 0.0,
        };
        let apart = BevBox {
            center: [2.000001, 0.0],
            length: 2.0,
            width: 2.0,
            yaw: 0.0,
        };
        let corner = BevBox {
            center: [2.0, 2.0],
            length: 2.0,
            width: 2.0,
            yaw: 0.0,
        };
        assert!(a.intersects(&touching));
        assert!(!a.intersects(&apart));
        assert!(a.intersects(&corner));
        // A rotated box overlapping only through its corner.
        let diamond = BevBox {
            center: [1.0 + 0.5f64.sqrt() - 0.01, 0.0],
            length: 1.0,
            width: 1.0,
            yaw: 0.25 * std::f64::consts::PI,
        };
        assert!(a.intersects(&diamond));
        let diamond_out = BevBox {
            center: [1.0 + 0.5f64.sqrt() + 0.01, 0.0],
            ..diamond
        };
        assert!(!a.intersects(&diamond_out));
    }

    #[test]
    fn collisions_per_step() {
        let traj: Vec<[f64; 2]> = (1..=4).map(|k| [0.0, 2.5 * k as f64]).collect();
        let obstacle = BevBox {
            center: [0.0, 8.0],
            length: 1.0,
            width: 1.0,
            yaw: 0.0,
        };
        let boxes = vec![vec![], vec![], vec![obstacle], vec![]];
        assert_eq!(
            trajectory_collisions(&traj, &boxes),
            vec![false, false, true, false]
        );
        // Fewer box steps than trajectory steps: the missing steps never collide.
        assert_eq!(trajectory_collisions(&traj, &boxes[..2]), vec![false; 4]);
    }
}
