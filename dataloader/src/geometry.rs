//! Rigid transforms, quaternion conversions and polyline helpers shared by the reader, the
//! synthetic world and the MCAP shards. Conventions: `docs/frames.md`.

use crate::portable_math::PortableMath;
use glam::{DAffine3, DMat3, DMat4, DQuat, DVec2, DVec3};

/// Quaternion from nuScenes' on-disk order `[w, x, y, z]`.
pub fn quat_from_wxyz(q: [f64; 4]) -> DQuat {
    DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize()
}

/// Quaternion to nuScenes' on-disk order `[w, x, y, z]`, with `w ≥ 0`.
pub fn quat_to_wxyz(q: DQuat) -> [f64; 4] {
    let q = if q.w < 0.0 { -q } else { q };
    [q.w, q.x, q.y, q.z]
}

/// Yaw-only rotation about +z as `[w, x, y, z]`.
pub fn wxyz_from_yaw(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).pcos(), 0.0, 0.0, (yaw / 2.0).psin()]
}

/// Rigid transform from a nuScenes `translation` and `rotation` (`[w, x, y, z]`).
pub fn pose(translation: [f64; 3], rotation_wxyz: [f64; 4]) -> DAffine3 {
    DAffine3::from_rotation_translation(
        quat_from_wxyz(rotation_wxyz),
        DVec3::from_array(translation),
    )
}

/// Yaw of a rotation as the devkit's `quaternion_yaw`: the angle of `R · [1, 0, 0]` in the xy plane.
pub fn yaw_of(m: &DMat3) -> f64 {
    let v = *m * DVec3::X;
    v.y.patan2(v.x)
}

/// Yaw of a quaternion (see [`yaw_of`]).
pub fn quat_yaw(q: DQuat) -> f64 {
    yaw_of(&DMat3::from_quat(q))
}

/// Wraps an angle into `[-π, π)`.
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if r >= std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// Row-major 4×4 `f32` matrix from a `glam` affine transform.
pub fn affine_to_rows_f32(a: &DAffine3) -> [[f32; 4]; 4] {
    mat4_to_rows_f32(&DMat4::from(*a))
}

/// Row-major 4×4 `f32` matrix.
pub fn mat4_to_rows_f32(m: &DMat4) -> [[f32; 4]; 4] {
    let mut out = [[0.0f32; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m.col(c)[r] as f32;
        }
    }
    out
}

/// `[K 0; 0 1]` for a 3×3 row-major intrinsic matrix.
pub fn viewpad(k: &[[f64; 3]; 3]) -> DMat4 {
    DMat4::from_cols_array_2d(&[
        [k[0][0], k[1][0], k[2][0], 0.0],
        [k[0][1], k[1][1], k[2][1], 0.0],
        [k[0][2], k[1][2], k[2][2], 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ])
}

/// Length of a polyline.
pub fn polyline_length(pts: &[DVec2]) -> f64 {
    pts.windows(2).map(|w| w[0].distance(w[1])).sum()
}

/// Resamples a polyline to `n ≥ 2` points uniformly spaced by arc length (first and last points
/// kept). A degenerate polyline (one point or zero length) repeats its first point.
pub fn resample_polyline(pts: &[DVec2], n: usize) -> Vec<DVec2> {
    assert!(n >= 2, "resample_polyline needs n >= 2, got {n}");
    if pts.is_empty() {
        return Vec::new();
    }
    let total = polyline_length(pts);
    if pts.len() == 1 || total <= 0.0 {
        return vec![pts[0]; n];
    }
    let mut out = Vec::with_capacity(n);
    let mut seg = 0usize;
    let mut seg_start = 0.0f64;
    for i in 0..n {
        let target = total * i as f64 / (n - 1) as f64;
        while seg + 2 < pts.len() && seg_start + pts[seg].distance(pts[seg + 1]) < target {
            seg_start += pts[seg].distance(pts[seg + 1]);
            seg += 1;
        }
        let a = pts[seg];
        let b = pts[seg + 1];
        let len = a.distance(b);
        let t = if len > 0.0 {
            ((target - seg_start) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(a + (b - a) * t);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternion_round_trip_and_yaw() {
        for yaw in [-3.0, -1.0, 0.0, 0.4, 2.9] {
            let q = quat_from_wxyz(wxyz_from_yaw(yaw));
            assert!((quat_yaw(q) - yaw).abs() < 1e-12);
            let back = quat_to_wxyz(q);
            let expect = wxyz_from_yaw(yaw);
            for i in 0..4 {
                assert!((back[i] - expect[i]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -std::f64::consts::PI, 0.0, std::f64::consts::PI, 7.5] {
            let w = wrap_angle(a);
            assert!(
                (-std::f64::consts::PI..std::f64::consts::PI).contains(&w),
                "{a} -> {w}"
            );
            assert!(
                ((a - w) / std::f64::consts::TAU).fract().abs() < 1e-9
                    || ((a - w) / std::f64::consts::TAU).fract().abs() > 1.0 - 1e-9
            );
        }
    }

    #[test]
    fn pose_matches_hand_rotation() {
        let t = pose([1.0, 2.0, 0.0], wxyz_from_yaw(std::f64::consts::FRAC_PI_2));
        let p = t.transform_point3(DVec3::new(1.0, 0.0, 0.0));
        assert!((p - DVec3::new(1.0, 3.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn resample_is_uniform() {
        let pts = [
            DVec2::new(0.0, 0.0),
            DVec2::new(1.0, 0.0),
            DVec2::new(1.0, 3.0),
        ];
        let r = resample_polyline(&pts, 5);
        assert_eq!(r.len(), 5);
        assert!((r[0] - pts[0]).length() < 1e-12);
        assert!((r[4] - pts[2]).length() < 1e-12);
        assert!((r[1] - DVec2::new(1.0, 0.0)).length() < 1e-12);
        assert!((r[2] - DVec2::new(1.0, 1.0)).length() < 1e-12);
    }

    #[test]
    fn viewpad_projects_like_k() {
        let k = [[100.0, 0.0, 50.0], [0.0, 100.0, 25.0], [0.0, 0.0, 1.0]];
        let p = viewpad(&k) * glam::DVec4::new(1.0, 0.5, 2.0, 1.0);
        assert!((p.x / p.z - 100.0).abs() < 1e-12);
        assert!((p.y / p.z - 50.0).abs() < 1e-12);
    }
}
