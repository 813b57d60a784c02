//! Key points around detection boxes and map polylines (spec §2.2), and their projection into the
//! cameras (spec §2.3).
//!
//! Dimension legend: B batch, A anchors, P key points, K learnable offsets, N cameras,
//! D embedding, M polyline points, H heights.

use burn::nn::{Initializer, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use crate::host::from_f32;

/// The 7 fixed key-point offsets of a box, in units of its size: centre and the six face centres
/// at ±0.45.
pub const FIXED_BOX_OFFSETS: [[f32; 3]; 7] = [
    [0.0, 0.0, 0.0],
    [0.45, 0.0, 0.0],
    [-0.45, 0.0, 0.0],
    [0.0, 0.45, 0.0],
    [0.0, -0.45, 0.0],
    [0.0, 0.0, 0.45],
    [0.0, 0.0, -0.45],
];

/// Configuration of [`BoxKeyPoints`].
#[derive(Config, Debug)]
pub struct BoxKeyPointsConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Learnable key points K.
    pub num_learnable: usize,
}

/// Box key points: 7 fixed + K learnable offsets (`sigmoid(Linear(feature)) − 0.5`), scaled by
/// the box size, rotated by its yaw and moved to its centre (lidar frame).
#[derive(Module, Debug)]
pub struct BoxKeyPoints {
    /// Learnable offsets, `D → 3K` (absent when K = 0).
    pub learnable_fc: Option<Linear>,
    num_learnable: usize,
}

impl BoxKeyPointsConfig {
    /// Builds the generator.
    pub fn init(&self, device: &Device) -> BoxKeyPoints {
        BoxKeyPoints {
            learnable_fc: (self.num_learnable > 0).then(|| {
                LinearConfig::new(self.embed_dims, self.num_learnable * 3)
                    .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                    .init(device)
            }),
            num_learnable: self.num_learnable,
        }
    }
}

impl BoxKeyPoints {
    /// Key points per box, 7 + K.
    pub fn num_points(&self) -> usize {
        FIXED_BOX_OFFSETS.len() + self.num_learnable
    }

    /// # Shapes
    /// - anchor: `[B, A, 11]` box states
    /// - instance_feature: `[B, A, D]`
    /// - output: `[B, A, 7 + K, 3]` lidar-frame points
    pub fn forward(&self, anchor: Tensor<3>, instance_feature: Tensor<3>) -> Tensor<4> {
        let [b, a, _] = anchor.dims();
        let device = anchor.device();
        let fixed: Vec<f32> = FIXED_BOX_OFFSETS.iter().flatten().copied().collect();
        let fixed = from_f32(fixed, [1, 1, FIXED_BOX_OFFSETS.len(), 3], &device).expand([
            b,
            a,
            FIXED_BOX_OFFSETS.len(),
            3,
        ]);
        let offsets = match &self.learnable_fc {
            Some(fc) => {
                let learned =
                    sigmoid(
                        fc.forward(instance_feature)
                            .reshape([b, a, self.num_learnable, 3]),
                    ) - 0.5;
                Tensor::cat(vec![fixed, learned], 2)
            }
            None => fixed,
        };
        let p = self.num_points();
        let size = anchor
            .clone()
            .slice([0..b, 0..a, 3..6])
            .exp()
            .unsqueeze_dim::<4>(2); // [B, A, 1, 3]
        let local = offsets * size; // [B, A, P, 3]
        let sin = anchor
            .clone()
            .slice([0..b, 0..a, 6..7])
            .unsqueeze_dim::<4>(2); // [B, A, 1, 1]
        let cos = anchor
            .clone()
            .slice([0..b, 0..a, 7..8])
            .unsqueeze_dim::<4>(2);
        let lx = local.clone().slice([0..b, 0..a, 0..p, 0..1]);
        let ly = local.clone().slice([0..b, 0..a, 0..p, 1..2]);
        let lz = local.slice([0..b, 0..a, 0..p, 2..3]);
        let x = cos.clone() * lx.clone() - sin.clone() * ly.clone();
        let y = sin * lx + cos * ly;
        let centre = anchor.slice([0..b, 0..a, 0..3]).unsqueeze_dim::<4>(2);
        Tensor::cat(vec![x, y, lz], 3) + centre
    }
}

/// Configuration of [`PolylineKeyPoints`].
#[derive(Config, Debug)]
pub struct PolylineKeyPointsConfig {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Points per polyline M.
    pub num_points: usize,
    /// Learnable xy offsets per point K.
    pub num_learnable: usize,
    /// Heights above the ground (m).
    pub heights: Vec<f64>,
    /// Ground height in the lidar frame (m).
    pub ground_height: f64,
}

/// Polyline key points: every anchor point plus K learned xy offsets (metres, unbounded), each
/// replicated at H heights above the ground.
#[derive(Module, Debug)]
pub struct PolylineKeyPoints {
    /// Learnable offsets, `D → 2·M·K`.
    pub learnable_fc: Linear,
    num_points: usize,
    num_learnable: usize,
    #[module(skip)]
    heights: Vec<f64>,
}

impl PolylineKeyPointsConfig {
    /// Builds the generator.
    pub fn init(&self, device: &Device) -> PolylineKeyPoints {
        PolylineKeyPoints {
            learnable_fc: LinearConfig::new(
                self.embed_dims,
                self.num_points * self.num_learnable * 2,
            )
            .with_initializer(Initializer::XavierUniform { gain: 1.0 })
            .init(device),
            num_points: self.num_points,
            num_learnable: self.num_learnable,
            heights: self
                .heights
                .iter()
                .map(|h| h + self.ground_height)
                .collect(),
        }
    }
}

impl PolylineKeyPoints {
    /// Key points per polyline, M·K·H.
    pub fn num_key_points(&self) -> usize {
        self.num_points * self.num_learnable * self.heights.len()
    }

    /// # Shapes
    /// - anchor: `[B, A, 2M]` polyline `[x0, y0, x1, y1, …]` (m)
    /// - instance_feature: `[B, A, D]`
    /// - output: `[B, A, M·K·H, 3]`
    pub fn forward(&self, anchor: Tensor<3>, instance_feature: Tensor<3>) -> Tensor<4> {
        let [b, a, _] = anchor.dims();
        let (m, k, h) = (self.num_points, self.num_learnable, self.heights.len());
        let device = anchor.device();
        let offsets = self
            .learnable_fc
            .forward(instance_feature)
            .reshape([b, a, m, k, 2]);
        let xy = offsets + anchor.reshape([b, a, m, 1, 2]); // [B, A, M, K, 2]
        let xy = xy.unsqueeze_dim::<6>(4).expand([b, a, m, k, h, 2]);
        let heights: Vec<f32> = self.heights.iter().map(|v| *v as f32).collect();
        let z = from_f32(heights, [1, 1, 1, 1, h, 1], &device).expand([b, a, m, k, h, 1]);
        Tensor::cat(vec![xy, z], 5).reshape([b, a, m * k * h, 3])
    }
}

/// Projects lidar-frame points into every camera and normalises by the input size:
/// `[u', v', w'] = P[:3]·[x, y, z, 1]`, `u = u'/max(w', 1e-5)/W`, `v = v'/max(w', 1e-5)/H`.
/// Points behind a camera land far outside (0, 1).
///
/// # Shapes
/// - points: `[B, A, P, 3]`
/// - projection: `[B, N, 4, 4]` lidar → input-image pixels
/// - output: `[B, A, P, N, 2]`
pub fn project_points(points: Tensor<4>, projection: Tensor<4>, image_wh: [f32; 2]) -> Tensor<5> {
    let [b, a, p, _] = points.dims();
    let [_, n, _, _] = projection.dims();
    let device = points.device();
    let ones = Tensor::<4>::ones([b, a, p, 1], &device);
    let homo = Tensor::cat(vec![points, ones], 3)
        .reshape([b, 1, a * p, 4])
        .expand([b, n, a * p, 4]);
    let uvw = homo.matmul(projection.swap_dims(2, 3)); // [B, N, A·P, 4]
    let w = uvw
        .clone()
        .slice([0..b, 0..n, 0..a * p, 2..3])
        .clamp_min(1e-5);
    let u = uvw.clone().slice([0..b, 0..n, 0..a * p, 0..1]) / w.clone() / image_wh[0];
    let v = uvw.slice([0..b, 0..n, 0..a * p, 1..2]) / w / image_wh[1];
    Tensor::cat(vec![u, v], 3)
        .reshape([b, n, a, p, 2])
        .permute([0, 2, 3, 1, 4])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;

    #[test]
    fn box_points_rotate_scale_translate() {
        let device = Device::flex();
        let kp = BoxKeyPointsConfig::new(8, 0).init(&device);
        let yaw = 0.5f32;
        // l = e^1, w = e^0, h = e^0.5, centre (1, 2, 3)
        let anchor = from_f32(
            vec![
                1.0,
                2.0,
                3.0,
                1.0,
                0.0,
                0.5,
                yaw.sin(),
                yaw.cos(),
                0.0,
                0.0,
                0.0,
            ],
            [1, 1, 11],
            &device,
        );
        let pts = to_f32(kp.forward(anchor, Tensor::zeros([1, 1, 8], &device)));
        assert_eq!(pts.len(), 7 * 3);
        let (l, w, h) = (1f32.exp(), 1.0f32, 0.5f32.exp());
        for (i, off) in FIXED_BOX_OFFSETS.iter().enumerate() {
            let (lx, ly, lz) = (off[0] * l, off[1] * w, off[2] * h);
            let ex = [
                1.0 + yaw.cos() * lx - yaw.sin() * ly,
                2.0 + yaw.sin() * lx + yaw.cos() * ly,
                3.0 + lz,
            ];
            for c in 0..3 {
                assert!(
                    (pts[i * 3 + c] - ex[c]).abs() < 1e-5,
                    "point {i} coord {c}: {} vs {}",
                    pts[i * 3 + c],
                    ex[c]
                );
            }
        }
    }

    #[test]
    fn projection_matches_hand_computation() {
        let device = Device::flex();
        // camera looking along lidar +y: cam x = lidar x, cam y = −lidar z, cam z = lidar y
        let k = [[100.0f32, 0.0, 50.0], [0.0, 100.0, 20.0], [0.0, 0.0, 1.0]];
        let r = [[1.0f32, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];
        let mut p = [[0.0f32; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                p[i][j] = (0..3).map(|m| k[i][m] * r[m][j]).sum();
            }
        }
        p[3][3] = 1.0;
        let proj = from_f32(p.iter().flatten().copied().collect(), [1, 1, 4, 4], &device);
        let pts = from_f32(vec![1.0, 10.0, 0.5, 0.0, -5.0, 0.0], [1, 1, 2, 3], &device);
        let uv = to_f32(project_points(pts, proj, [100.0, 40.0]));
        // point 0: cam (1, -0.5, 10) → u = (100·0.1 + 50)/100, v = (−100·0.05 + 20)/40
        assert!((uv[0] - 0.6).abs() < 1e-6);
        assert!((uv[1] - 0.375).abs() < 1e-6);
        // point 1 is behind the camera: w' = −5 → clamped to 1e-5, u' = 50·(−5) = −250 → far outside
        assert!(uv[2] < -1.0e5);
    }

    #[test]
    fn polyline_points_cover_heights() {
        let device = Device::flex();
        let kp = PolylineKeyPointsConfig::new(4, 3, 2, vec![0.0, 1.0], -1.5).init(&device);
        let anchor = from_f32(vec![0.0, 0.0, 1.0, 1.0, 2.0, 2.0], [1, 1, 6], &device);
        let pts = kp.forward(anchor, Tensor::zeros([1, 1, 4], &device));
        assert_eq!(pts.dims(), [1, 1, 12, 3]);
        let v = to_f32(pts);
        // half the key points sit at each height
        let zs: Vec<f32> = (0..12).map(|i| v[i * 3 + 2]).collect();
        assert_eq!(zs.iter().filter(|z| (**z + 1.5).abs() < 1e-6).count(), 6);
        assert_eq!(zs.iter().filter(|z| (**z + 0.5).abs() < 1e-6).count(), 6);
    }
}
