//! Sparse multi-camera, multi-level bilinear sampling with attention weights — the computation of
//! the reference's CUDA `deformable_aggregation` kernel, composed from differentiable Burn ops
//! without materialising the dense `B·A·P·N·L·D` tensor.
//!
//! Dimension legend: B batch, A anchors (instances), P key points per instance, N cameras,
//! L levels, G groups, D channels (D/G per group), E valid (anchor, point, camera) entries.
//!
//! The computation per output channel k of instance (b, a), with g = k div (D/G):
//!
//! ```text
//! out[b,a,k] = Σ_{p,n,l} w[b,a,n,l,p,g] · bilinear(F[b,n,l], u·W_l − 0.5, v·H_l − 0.5)[k]
//! ```
//!
//! where `(u, v)` is the normalised projection of key point p in camera n. Entries with
//! `u ∉ (0,1)` or `v ∉ (0,1)` are skipped; pixels outside a map count as zero.
//!
//! Design: the decision which entries are valid is made on the host from the projected
//! coordinates (it is piecewise constant, so it carries no gradient). Only the E valid entries are
//! kept (`select`), the four bilinear corners of every level are gathered from the packed feature
//! rows with `Int` indices, blended with `bilinear weight × attention weight`, summed per entry
//! and scattered (segment sum, `select_assign` with `Add`) into `[B·A, D]`. Gradients reach the
//! features (through the gather), the sampling locations (through the bilinear weights) and the
//! attention weights. Saved activations scale with `E·L·4·D` rather than `B·A·P·N·L·D`: a point is
//! usually visible in one or two of six cameras.

use burn::prelude::*;
use burn::tensor::IndexingUpdateOp;
use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};

use super::feature_maps::FeatureMaps;
use crate::host::{from_f32, from_i64, to_f32};

/// Bilinear corners per sample.
const CORNERS: usize = 4;

/// The host-side part of one sparse sampling call: which entries are valid and where their
/// bilinear corners live in the packed features. Per-level arrays are level-major so that each
/// level can be gathered on its own.
#[derive(Debug, Clone, PartialEq)]
pub struct SamplingPlan {
    /// Flat index into `[B·A·P·N]` of every valid entry (ascending).
    pub entries: Vec<i64>,
    /// Output row `b·A + a` of every valid entry.
    pub segment: Vec<i64>,
    /// `floor(u·W_l − 0.5)` per (level, entry), row-major `[L, E]`.
    pub x0: Vec<f32>,
    /// `floor(v·H_l − 0.5)` per (level, entry), `[L, E]`.
    pub y0: Vec<f32>,
    /// Packed feature row of each corner, `[L, E, 4]` (corners (x0,y0), (x0+1,y0), (x0,y0+1),
    /// (x0+1,y0+1)); 0 for corners outside the map.
    pub corner_row: Vec<i64>,
    /// 1 where the corner lies inside its map, else 0, `[L, E, 4]`.
    pub corner_inside: Vec<f32>,
}

impl SamplingPlan {
    /// Builds the plan from normalised coordinates laid out as `[B, A, P, N, 2]` (row-major).
    pub fn new(
        uv: &[f32],
        batch: usize,
        anchors: usize,
        points: usize,
        maps: &FeatureMaps,
    ) -> Self {
        let cams = maps.num_cameras;
        let total = batch * anchors * points * cams;
        debug_assert_eq!(uv.len(), total * 2);
        let valid: Vec<usize> = (0..total)
            .filter(|&e| {
                let (u, v) = (uv[2 * e], uv[2 * e + 1]);
                u > 0.0 && u < 1.0 && v > 0.0 && v < 1.0
            })
            .collect();
        let n = valid.len();
        let levels = maps.num_levels();
        let mut plan = SamplingPlan {
            entries: valid.iter().map(|&e| e as i64).collect(),
            segment: valid
                .iter()
                .map(|&e| (e / (cams * points)) as i64)
                .collect(),
            x0: Vec::with_capacity(levels * n),
            y0: Vec::with_capacity(levels * n),
            corner_row: Vec::with_capacity(levels * n * CORNERS),
            corner_inside: Vec::with_capacity(levels * n * CORNERS),
        };
        for l in 0..levels {
            let (h, w) = maps.shapes[l];
            for &e in &valid {
                let (u, v) = (uv[2 * e], uv[2 * e + 1]);
                let cam = e % cams;
                let b = e / (cams * points * anchors);
                let x0 = (u * w as f32 - 0.5).floor();
                let y0 = (v * h as f32 - 0.5).floor();
                plan.x0.push(x0);
                plan.y0.push(y0);
                for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                    let (cx, cy) = (x0 + dx, y0 + dy);
                    if cx >= 0.0 && cy >= 0.0 && cx < w as f32 && cy < h as f32 {
                        plan.corner_row
                            .push(maps.row(b, cam, l, cx as usize, cy as usize) as i64);
                        plan.corner_inside.push(1.0);
                    } else {
                        plan.corner_row.push(0);
                        plan.corner_inside.push(0.0);
                    }
                }
            }
        }
        plan
    }

    /// Number of valid entries E.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no entry is valid.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// Sparse weighted bilinear aggregation (see the module docs). Levels are gathered one at a
/// time, so the backward pass's transient buffers are `E·4·D`, not `E·L·4·D`.
///
/// # Shapes
/// - maps: packed `[B·N·S, D]` features
/// - uv: `[B, A, P, N, 2]` normalised image coordinates (u right, v down, in (0,1) inside)
/// - weights: `[B, A, P, N, L, G]` attention weights
/// - output: `[B, A, D]`
pub fn aggregate_sparse(maps: &FeatureMaps, uv: Tensor<5>, weights: Tensor<6>) -> Tensor<3> {
    let [b, a, p, n, _] = uv.dims();
    let [_, _, _, _, levels, g] = weights.dims();
    let d = maps.channels;
    let device = uv.device();
    let host = to_f32(uv.clone().detach());
    let plan = SamplingPlan::new(&host, b, a, p, maps);
    let zeros = Tensor::<2>::zeros([b * a, d], &device);
    if plan.is_empty() {
        return zeros.reshape([b, a, d]);
    }
    let e = plan.len();
    let entries = from_i64(plan.entries.clone(), [e], &device);
    let uv_sel = uv.reshape([b * a * p * n, 2]).select(0, entries.clone()); // [E, 2]
    let w_sel = weights
        .reshape([b * a * p * n, levels, g])
        .select(0, entries); // [E, L, G]
    let u = uv_sel.clone().slice([0..e, 0..1]).reshape([e]);
    let v = uv_sel.slice([0..e, 1..2]).reshape([e]);
    let mut blended: Option<Tensor<2>> = None;
    for l in 0..levels {
        let (h, w) = maps.shapes[l];
        let x0 = from_f32(plan.x0[l * e..(l + 1) * e].to_vec(), [e], &device);
        let y0 = from_f32(plan.y0[l * e..(l + 1) * e].to_vec(), [e], &device);
        let wx = u.clone() * w as f64 - 0.5 - x0; // [E], fractional part
        let wy = v.clone() * h as f64 - 0.5 - y0;
        let one_x = wx.clone().neg() + 1.0;
        let one_y = wy.clone().neg() + 1.0;
        let bw = Tensor::stack::<2>(
            vec![
                one_x.clone() * one_y.clone(),
                wx.clone() * one_y,
                one_x * wy.clone(),
                wx * wy,
            ],
            1,
        ); // [E, 4]
        let span = l * e * CORNERS..(l + 1) * e * CORNERS;
        let inside = from_f32(
            plan.corner_inside[span.clone()].to_vec(),
            [e, CORNERS],
            &device,
        );
        let w_l = w_sel.clone().slice([0..e, l..l + 1, 0..g]); // [E, 1, G]
        let coef = ((bw * inside).unsqueeze_dim::<3>(2) * w_l).reshape([e * CORNERS, g, 1]); // [E·4, G, 1]
        let rows = from_i64(plan.corner_row[span].to_vec(), [e * CORNERS], &device);
        let gathered = maps
            .flat
            .clone()
            .select(0, rows)
            .reshape([e * CORNERS, g, d / g]);
        let level = (gathered * coef)
            .reshape([e, CORNERS, d])
            .sum_dim(1)
            .reshape([e, d]); // [E, D]
        blended = Some(match blended {
            Some(acc) => acc + level,
            None => level,
        });
    }
    let segment = from_i64(plan.segment.clone(), [e], &device);
    match blended {
        Some(values) => zeros
            .select_assign(0, segment, values, IndexingUpdateOp::Add)
            .reshape([b, a, d]),
        None => zeros.reshape([b, a, d]),
    }
}

/// Dense reference of [`aggregate_sparse`]: `grid_sample_2d` of every level at every point in
/// every camera (zero padding, `align_corners = false`), the `(0,1)` validity mask, attention
/// weights, and a sum over points, cameras and levels. Materialises `B·A·P·N·L·D` values, so it is
/// for tests and small shapes only.
///
/// # Shapes
/// Same as [`aggregate_sparse`].
pub fn aggregate_dense(maps: &FeatureMaps, uv: Tensor<5>, weights: Tensor<6>) -> Tensor<3> {
    let [b, a, p, n, _] = uv.dims();
    let [_, _, _, _, _, g] = weights.dims();
    let d = maps.channels;
    // [B, A, P, N, 2] → [B, N, A·P, 2]
    let uv_cam = uv.permute([0, 3, 1, 2, 4]).reshape([b, n, a * p, 2]);
    let u = uv_cam.clone().slice([0..b, 0..n, 0..a * p, 0..1]);
    let v = uv_cam.clone().slice([0..b, 0..n, 0..a * p, 1..2]);
    let valid = u
        .clone()
        .greater_elem(0.0)
        .bool_and(u.lower_elem(1.0))
        .bool_and(v.clone().greater_elem(0.0))
        .bool_and(v.lower_elem(1.0))
        .float()
        .reshape([b, n, 1, 1, a, p]);
    let grid = (uv_cam * 2.0 - 1.0).reshape([b * n, 1, a * p, 2]);
    let mut out = Tensor::<3>::zeros([b, a, d], &maps.flat.device());
    for (l, level) in maps.levels.iter().enumerate() {
        let opts = GridSampleOptions::new(InterpolateMode::Bilinear)
            .with_padding_mode(GridSamplePaddingMode::Zeros)
            .with_align_corners(false);
        let s = level.clone().grid_sample_2d(grid.clone(), opts); // [B·N, D, 1, A·P]
        let s = s.reshape([b, n, g, d / g, a, p]) * valid.clone();
        // weights [B, A, P, N, L, G] at level l → [B, N, G, 1, A, P]
        let w = weights
            .clone()
            .slice([0..b, 0..a, 0..p, 0..n, l..l + 1, 0..g])
            .reshape([b, a, p, n, g])
            .permute([0, 3, 4, 1, 2])
            .reshape([b, n, g, 1, a, p]);
        let contrib = (s * w).sum_dim(5).sum_dim(1).reshape([b, g * (d / g), a]); // [B, D, A]
        out = out + contrib.swap_dims(1, 2);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn maps(
        device: &Device,
        b: usize,
        n: usize,
        d: usize,
        shapes: &[(usize, usize)],
    ) -> FeatureMaps {
        let levels = shapes
            .iter()
            .map(|&(h, w)| {
                Tensor::<4>::random([b * n, d, h, w], Distribution::Normal(0.0, 1.0), device)
            })
            .collect();
        FeatureMaps::new(levels, b, n)
    }

    /// Coordinates in (−0.3, 1.3) so that some entries are invalid and some corners fall outside.
    fn inputs(
        device: &Device,
        b: usize,
        a: usize,
        p: usize,
        n: usize,
        l: usize,
        g: usize,
    ) -> (Tensor<5>, Tensor<6>) {
        let uv = Tensor::<5>::random([b, a, p, n, 2], Distribution::Uniform(-0.3, 1.3), device);
        let w = Tensor::<6>::random([b, a, p, n, l, g], Distribution::Uniform(0.0, 1.0), device);
        (uv, w)
    }

    fn max_abs_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        (a - b).abs().max().into_scalar()
    }

    #[test]
    fn sparse_matches_dense_reference() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        device.seed(3);
        let (b, a, p, n, d, g) = (2, 5, 3, 3, 8, 2);
        let shapes = [(6, 10), (3, 5), (2, 3)];
        let m = maps(&device, b, n, d, &shapes);
        let (uv, w) = inputs(&device, b, a, p, n, shapes.len(), g);
        let dense = aggregate_dense(&m, uv.clone(), w.clone());
        let sparse = aggregate_sparse(&m, uv, w);
        assert_eq!(sparse.dims(), [b, a, d]);
        let scale: f32 = dense.clone().abs().max().into_scalar();
        assert!(scale > 0.1, "reference is trivially zero");
        assert!(max_abs_diff(dense, sparse) < 1e-5);
    }

    #[test]
    fn invalid_points_contribute_nothing() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        device.seed(4);
        let m = maps(&device, 1, 2, 4, &[(4, 4)]);
        let uv = Tensor::<5>::from_data(
            TensorData::new(
                vec![1.5f32, 0.5, 0.5, -0.1, 0.0, 0.5, 0.5, 1.0],
                [1, 1, 2, 2, 2],
            ),
            &device,
        );
        let w = Tensor::<6>::ones([1, 1, 2, 2, 1, 1], &device);
        let out = aggregate_sparse(&m, uv, w);
        let v: f32 = out.abs().sum().into_scalar();
        assert_eq!(v, 0.0);
    }

    /// Sampling locations of the finite-difference test: well inside (0.1, 0.9) and away from
    /// pixel centres, so ±eps never crosses a bilinear cell boundary.
    const FD_LOCATIONS: [f32; 16] = [
        0.23, 0.61, 0.37, 0.82, 0.44, 0.18, 0.71, 0.56, 0.29, 0.67, 0.52, 0.33, 0.78, 0.41, 0.15,
        0.86,
    ];

    /// `(f(x + eps·e_idx) − f(x − eps·e_idx)) / 2 eps` for the flat values `base`.
    fn central_difference(base: &[f32], idx: usize, eps: f32, f: impl Fn(Vec<f32>) -> f64) -> f64 {
        let mut fd = [0.0f64; 2];
        for (k, sign) in [1.0f32, -1.0].iter().enumerate() {
            let mut v = base.to_vec();
            v[idx] += sign * eps;
            fd[k] = f(v);
        }
        (fd[0] - fd[1]) / (2.0 * eps as f64)
    }

    /// Asserts that the autodiff gradient `grad` of the flat values `base` matches central
    /// differences of `f` at `indices` within `tol(difference)`; returns how many differences
    /// exceed 1e-3 in magnitude.
    fn check_against_fd(
        what: &str,
        grad: &[f32],
        base: &[f32],
        indices: impl Iterator<Item = usize>,
        eps: f32,
        tol: impl Fn(f64) -> f64,
        f: impl Fn(Vec<f32>) -> f64,
    ) -> usize {
        let mut nonzero = 0;
        for idx in indices {
            let num = central_difference(base, idx, eps, &f);
            assert!(
                (num - grad[idx] as f64).abs() < tol(num),
                "{what} {idx}: fd {num} vs {}",
                grad[idx]
            );
            nonzero += usize::from(num.abs() > 1e-3);
        }
        nonzero
    }

    /// Central finite differences of `Σ out ⊙ R` for a fixed random `R`, compared with autodiff,
    /// with respect to features, sampling locations and weights.
    #[test]
    fn gradients_match_finite_differences() {
        let _rng = crate::rng_lock();
        let device = Device::flex().autodiff();
        device.seed(5);
        let (b, a, p, n, d, g) = (1, 2, 2, 2, 4, 2);
        let shapes = [(4, 6), (2, 3)];
        let levels: Vec<Tensor<4>> = shapes
            .iter()
            .map(|&(h, w)| {
                Tensor::<4>::random([b * n, d, h, w], Distribution::Normal(0.0, 1.0), &device)
                    .require_grad()
            })
            .collect();
        let uv_host = FD_LOCATIONS[..b * a * p * n * 2].to_vec();
        let uv = Tensor::<5>::from_data(TensorData::new(uv_host.clone(), [b, a, p, n, 2]), &device)
            .require_grad();
        let w = Tensor::<6>::random(
            [b, a, p, n, shapes.len(), g],
            Distribution::Uniform(0.1, 1.0),
            &device,
        )
        .require_grad();
        let r = Tensor::<3>::random(
            [b, a, d],
            Distribution::Normal(0.0, 1.0),
            &device.clone().inner(),
        );

        let objective = |levels: Vec<Tensor<4>>, uv: Tensor<5>, w: Tensor<6>| -> f64 {
            let m = FeatureMaps::new(levels, b, n);
            let out = aggregate_sparse(&m, uv, w).inner();
            let v: f32 = (out * r.clone()).sum().into_scalar();
            v as f64
        };

        let m = FeatureMaps::new(levels.clone(), b, n);
        let out = aggregate_sparse(&m, uv.clone(), w.clone());
        let loss = (out * Tensor::from_data(r.to_data(), &device)).sum();
        let grads = loss.backward();

        let plain = |t: &Tensor<4>| t.clone().inner();
        let host = |t: Tensor<4>| t.into_data().try_into_vec::<f32>().unwrap();
        let inner = device.clone().inner();
        let eps = 1e-2f32;
        // d/d features: every 7th element of level 0.
        check_against_fd(
            "feature",
            &host(levels[0].grad(&grads).unwrap()),
            &host(plain(&levels[0])),
            (0..levels[0].dims().iter().product::<usize>()).step_by(7),
            eps,
            |_| 2e-3,
            |v| {
                let l0 = Tensor::<4>::from_data(TensorData::new(v, levels[0].dims()), &inner);
                objective(
                    vec![l0, plain(&levels[1])],
                    uv.clone().inner(),
                    w.clone().inner(),
                )
            },
        );
        // d/d uv.
        let guv: Vec<f32> = uv
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        let nonzero = check_against_fd(
            "uv",
            &guv,
            &uv_host,
            0..uv_host.len(),
            1e-3,
            |num| 2e-2 * num.abs().max(1.0),
            |v| {
                let t = Tensor::<5>::from_data(TensorData::new(v, [b, a, p, n, 2]), &inner);
                objective(levels.iter().map(plain).collect(), t, w.clone().inner())
            },
        );
        assert!(
            nonzero > uv_host.len() / 2,
            "location gradients are mostly zero"
        );
        // d/d weights.
        let gw: Vec<f32> = w
            .grad(&grads)
            .unwrap()
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        let base_w: Vec<f32> = w.clone().inner().into_data().try_into_vec::<f32>().unwrap();
        check_against_fd(
            "weight",
            &gw,
            &base_w,
            0..base_w.len(),
            eps,
            |_| 2e-3,
            |v| {
                let t = Tensor::<6>::from_data(TensorData::new(v, w.dims()), &inner);
                objective(levels.iter().map(plain).collect(), uv.clone().inner(), t)
            },
        );
    }
}
