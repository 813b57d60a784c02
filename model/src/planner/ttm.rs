//! Topological Trajectory Matching (paper §3.1, Eq. 1–3): the previous frame's selected plan is
//! moved into the current lidar frame with the two lidar → global poses (Eq. 1), its distance to
//! each of the K candidates is measured (the symmetric Hausdorff distance of Eq. 2, or the mean
//! pointwise distance of the Euclidean ablation), and `k* = argmin_k d` (Eq. 3).
//!
//! Everything here is host code on detached `f32` trajectories (cumulative positions, m), with
//! `f64` arithmetic.

use crate::frame_meta::{FrameMeta, prev_to_current};
use crate::planner::planner_config::TtmDistance;

/// Applies the 2-D part of a rigid transform (rows 0–1, columns 0, 1 and 3 of the row-major
/// 4×4) to every point: `p' = R₂·p + t₂`. Trajectories lie in the lidar plane, so `z` is
/// ignored, as for map polylines.
pub fn transform_points(points: &[[f32; 2]], transform: &[[f64; 4]; 4]) -> Vec<[f32; 2]> {
    points
        .iter()
        .map(|p| {
            let (x, y) = (p[0] as f64, p[1] as f64);
            [
                (transform[0][0] * x + transform[0][1] * y + transform[0][3]) as f32,
                (transform[1][0] * x + transform[1][1] * y + transform[1][3]) as f32,
            ]
        })
        .collect()
}

/// A trajectory of frame `prev` (its lidar frame) expressed in the lidar frame of `cur`: the
/// paper's Eq. 1 with `R, Γ` from `inverse(lidar2global_cur) · lidar2global_prev`.
pub fn to_current_frame(points: &[[f32; 2]], prev: &FrameMeta, cur: &FrameMeta) -> Vec<[f32; 2]> {
    transform_points(points, &prev_to_current(prev, cur))
}

fn dist(a: &[f32; 2], b: &[f32; 2]) -> f64 {
    (a[0] as f64 - b[0] as f64).hypot(a[1] as f64 - b[1] as f64)
}

/// Directed Hausdorff distance `sup_{p∈a} inf_{h∈b} ‖p − h‖`, with the early break of Taha &
/// Hanbury (a point stops scanning `b` once it is closer than the running maximum).
fn directed_hausdorff(a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
    let mut cmax = 0.0f64;
    for p in a {
        let mut cmin = f64::INFINITY;
        for h in b {
            let d = dist(p, h);
            if d < cmin {
                cmin = d;
                if cmin < cmax {
                    break;
                }
            }
        }
        if cmin > cmax {
            cmax = cmin;
        }
    }
    cmax
}

/// The symmetric Hausdorff distance `max(d₁, d₂)` of paper Eq. 2 between two point sets of any
/// lengths; infinite when either is empty.
pub fn hausdorff_distance(a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::INFINITY;
    }
    directed_hausdorff(a, b).max(directed_hausdorff(b, a))
}

/// Mean pointwise distance over the overlapping steps (`min(len a, len b)` leading points);
/// infinite when there is no overlap.
pub fn euclidean_distance(a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
    let n = a.len().min(b.len());
    if n == 0 {
        return f64::INFINITY;
    }
    a.iter().zip(b).map(|(p, h)| dist(p, h)).sum::<f64>() / n as f64
}

/// The distance of the configured kind.
pub fn trajectory_distance(kind: TtmDistance, a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
    match kind {
        TtmDistance::Hausdorff => hausdorff_distance(a, b),
        TtmDistance::Euclidean => euclidean_distance(a, b),
    }
}

/// `k* = argmin_k d(candidate_k, reference)` (paper Eq. 3); ties keep the lowest index, NaN
/// distances never win.
pub fn match_trajectory(
    candidates: &[Vec<[f32; 2]>],
    reference: &[[f32; 2]],
    kind: TtmDistance,
) -> usize {
    let mut best = (0usize, f64::INFINITY);
    for (k, c) in candidates.iter().enumerate() {
        let d = trajectory_distance(kind, c, reference);
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame_meta::mat4_mul;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Brute force: the full distance matrix, then sup-inf in both directions.
    fn oracle_hausdorff(a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
        let m: Vec<Vec<f64>> = a
            .iter()
            .map(|p| {
                b.iter()
                    .map(|h| {
                        let dx = p[0] as f64 - h[0] as f64;
                        let dy = p[1] as f64 - h[1] as f64;
                        (dx * dx + dy * dy).sqrt()
                    })
                    .collect()
            })
            .collect();
        let d1 = m
            .iter()
            .map(|row| row.iter().copied().fold(f64::INFINITY, f64::min))
            .fold(f64::NEG_INFINITY, f64::max);
        let d2 = (0..b.len())
            .map(|j| m.iter().map(|row| row[j]).fold(f64::INFINITY, f64::min))
            .fold(f64::NEG_INFINITY, f64::max);
        d1.max(d2)
    }

    fn oracle_euclidean(a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
        let n = a.len().min(b.len());
        let mut s = 0.0;
        for i in 0..n {
            let dx = a[i][0] as f64 - b[i][0] as f64;
            let dy = a[i][1] as f64 - b[i][1] as f64;
            s += (dx * dx + dy * dy).sqrt();
        }
        s / n as f64
    }

    fn random_traj(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f32; 2]> {
        let mut p = [0.0f32; 2];
        (0..n)
            .map(|_| {
                p[0] += rng.random_range(-2.0..2.0);
                p[1] += rng.random_range(-1.0..4.0);
                p
            })
            .collect()
    }

    #[test]
    fn distances_and_argmin_match_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for case in 0..500 {
            let la = rng.random_range(1..=12);
            let lb = if case % 2 == 0 {
                la
            } else {
                rng.random_range(1..=12)
            };
            let a = random_traj(&mut rng, la);
            let b = random_traj(&mut rng, lb);
            let h = hausdorff_distance(&a, &b);
            assert!((h - oracle_hausdorff(&a, &b)).abs() < 1e-9, "case {case}");
            assert!((h - hausdorff_distance(&b, &a)).abs() < 1e-12, "symmetric");
            let e = euclidean_distance(&a, &b);
            assert!((e - oracle_euclidean(&a, &b)).abs() < 1e-9, "case {case}");
            // argmin over 18 candidates against the brute-force distances
            let lr = rng.random_range(1..=12);
            let reference = random_traj(&mut rng, lr);
            let cands: Vec<Vec<[f32; 2]>> = (0..18)
                .map(|_| {
                    let n = rng.random_range(1..=12);
                    random_traj(&mut rng, n)
                })
                .collect();
            for (kind, oracle) in [
                (
                    TtmDistance::Hausdorff,
                    oracle_hausdorff as fn(&[[f32; 2]], &[[f32; 2]]) -> f64,
                ),
                (TtmDistance::Euclidean, oracle_euclidean),
            ] {
                let d: Vec<f64> = cands.iter().map(|c| oracle(c, &reference)).collect();
                let best = (0..18).fold(0, |b, k| if d[k] < d[b] { k } else { b });
                assert_eq!(
                    match_trajectory(&cands, &reference, kind),
                    best,
                    "case {case} {kind:?}"
                );
            }
        }
        // an identical trajectory is at distance 0 and wins
        let r = random_traj(&mut rng, 6);
        let mut cands: Vec<Vec<[f32; 2]>> = (0..5).map(|_| random_traj(&mut rng, 6)).collect();
        cands.insert(3, r.clone());
        assert_eq!(hausdorff_distance(&r, &r), 0.0);
        assert_eq!(match_trajectory(&cands, &r, TtmDistance::Hausdorff), 3);
        assert_eq!(hausdorff_distance(&r, &[]), f64::INFINITY);
    }

    #[test]
    fn hausdorff_differs_from_pointwise_on_reordered_points() {
        // the same points in reverse order: Hausdorff 0, pointwise large
        let a = vec![[0.0, 1.0], [0.0, 2.0], [0.0, 3.0]];
        let b: Vec<[f32; 2]> = a.iter().rev().copied().collect();
        assert_eq!(hausdorff_distance(&a, &b), 0.0);
        assert!((euclidean_distance(&a, &b) - 4.0 / 3.0).abs() < 1e-9);
        // a short candidate lying on the start of a long reference: Hausdorff sees the far end
        let short = vec![[0.0, 1.0]];
        assert!((hausdorff_distance(&short, &a) - 2.0).abs() < 1e-9);
        assert_eq!(euclidean_distance(&short, &a), 0.0);
    }

    fn pose(x: f64, y: f64, yaw: f64) -> FrameMeta {
        let (c, s) = (yaw.cos(), yaw.sin());
        FrameMeta {
            timestamp_us: 0,
            lidar2global: [
                [c, -s, 0.0, x],
                [s, c, 0.0, y],
                [0.0, 0.0, 1.0, 0.3],
                [0.0, 0.0, 0.0, 1.0],
            ],
        }
    }

    #[test]
    fn frame_transform_round_trip_and_known_motion() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..100 {
            let a = pose(
                rng.random_range(-500.0..500.0),
                rng.random_range(-500.0..500.0),
                rng.random_range(-3.1..3.1),
            );
            let b = pose(
                rng.random_range(-500.0..500.0),
                rng.random_range(-500.0..500.0),
                rng.random_range(-3.1..3.1),
            );
            let plan = random_traj(&mut rng, 12);
            let there = to_current_frame(&plan, &a, &b);
            let back = to_current_frame(&there, &b, &a);
            for (p, q) in plan.iter().zip(&back) {
                assert!(
                    (p[0] - q[0]).abs() < 1e-3 && (p[1] - q[1]).abs() < 1e-3,
                    "{p:?} vs {q:?}"
                );
            }
            // the composed transform A→B→A is the identity matrix
            let id = mat4_mul(&prev_to_current(&b, &a), &prev_to_current(&a, &b));
            for (i, row) in id.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    assert!((v - f64::from(u8::from(i == j))).abs() < 1e-9);
                }
            }
            // Hausdorff distances are invariant when both trajectories move together
            let other = random_traj(&mut rng, 7);
            let moved = to_current_frame(&other, &a, &b);
            assert!(
                (hausdorff_distance(&plan, &other) - hausdorff_distance(&there, &moved)).abs()
                    < 1e-3
            );
        }
        // known ego motion: drive 2 m along global +y without turning; a plan point 5 m ahead
        // is 3 m ahead afterwards.
        let prev = pose(10.0, 20.0, 0.0);
        let cur = pose(10.0, 22.0, 0.0);
        let p = to_current_frame(&[[0.0, 5.0], [1.0, 2.0]], &prev, &cur);
        assert!(
            (p[0][0]).abs() < 1e-5 && (p[0][1] - 3.0).abs() < 1e-5,
            "{p:?}"
        );
        assert!(
            (p[1][0] - 1.0).abs() < 1e-5 && p[1][1].abs() < 1e-5,
            "{p:?}"
        );
        // move to (3, 0) and turn by +90°: global (4, 1) from the origin frame becomes
        // Rᵀ((4, 1) − (3, 0)) = (1, −1).
        let p = to_current_frame(
            &[[4.0, 1.0]],
            &pose(0.0, 0.0, 0.0),
            &pose(3.0, 0.0, std::f64::consts::FRAC_PI_2),
        );
        assert!(
            (p[0][0] - 1.0).abs() < 1e-5 && (p[0][1] + 1.0).abs() < 1e-5,
            "{p:?}"
        );
    }
}
