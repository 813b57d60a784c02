//! Per-sample metadata that the model needs besides images: time and pose.

use serde::{Deserialize, Serialize};

/// Time and pose of one sample (one batch slot) of a forward pass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameMeta {
    /// Keyframe time (µs).
    pub timestamp_us: i64,
    /// Row-major lidar → global transform of the keyframe.
    pub lidar2global: [[f64; 4]; 4],
}

impl FrameMeta {
    /// A frame at the global origin (identity pose).
    pub fn identity(timestamp_us: i64) -> Self {
        let mut m = [[0.0; 4]; 4];
        for (i, row) in m.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        Self {
            timestamp_us,
            lidar2global: m,
        }
    }
}

/// `a · b` for row-major 4×4 matrices.
pub fn mat4_mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// Inverse of a rigid transform `[R t; 0 1]` (row-major): `[Rᵀ −Rᵀt; 0 1]`.
pub fn rigid_inverse(m: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = m[j][i];
        }
        out[i][3] = -(0..3).map(|k| m[k][i] * m[k][3]).sum::<f64>();
    }
    out[3][3] = 1.0;
    out
}

/// `T_prev→cur = inverse(lidar2global_cur) · lidar2global_prev`.
pub fn prev_to_current(prev: &FrameMeta, cur: &FrameMeta) -> [[f64; 4]; 4] {
    mat4_mul(&rigid_inverse(&cur.lidar2global), &prev.lidar2global)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigid_inverse_is_inverse() {
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let m = [
            [c, -s, 0.0, 4.0],
            [s, c, 0.0, -2.0],
            [0.0, 0.0, 1.0, 0.5],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let id = mat4_mul(&rigid_inverse(&m), &m);
        for (i, row) in id.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                assert!((v - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
    }
}
