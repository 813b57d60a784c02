//! Multi-camera, multi-level FPN features packed for sparse sampling.
//!
//! Dimension legend: B batch, N cameras, L levels, D channels, H_l×W_l level sizes,
//! S = Σ_l H_l·W_l positions per camera.

use burn::prelude::*;

/// FPN features of a batch, flattened once per forward so that deformable aggregation can gather
/// rows with integer indices. Row `((b·N + n)·S + start_l + y·W_l + x)` of [`FeatureMaps::flat`]
/// is the feature of sample `b`, camera `n`, level `l`, pixel `(x, y)` (camera-major, then level,
/// then row-major pixels, as the reference's `feature_maps_format`).
#[derive(Debug, Clone)]
pub struct FeatureMaps {
    /// The packed features, `[B·N·S, D]`.
    pub flat: Tensor<2>,
    /// The per-level maps as the FPN produced them, `[B·N, D, H_l, W_l]` (kept for consumers
    /// that need dense maps, e.g. the stage-2 ego feature from the front camera).
    pub levels: Vec<Tensor<4>>,
    /// `(H_l, W_l)` per level.
    pub shapes: Vec<(usize, usize)>,
    /// Flat offset of each level inside one camera's `S` positions.
    pub level_start: Vec<usize>,
    /// Batch size B.
    pub batch: usize,
    /// Cameras N.
    pub num_cameras: usize,
    /// Channels D.
    pub channels: usize,
}

impl FeatureMaps {
    /// Packs FPN outputs.
    ///
    /// # Shapes
    /// - levels `l`: `[B·N, D, H_l, W_l]`
    /// - [`FeatureMaps::flat`]: `[B·N·S, D]`
    pub fn new(levels: Vec<Tensor<4>>, batch: usize, num_cameras: usize) -> Self {
        let mut shapes = Vec::with_capacity(levels.len());
        let mut level_start = Vec::with_capacity(levels.len());
        let mut start = 0;
        let mut parts = Vec::with_capacity(levels.len());
        let mut channels = 0;
        for level in &levels {
            let [bn, d, h, w] = level.dims();
            channels = d;
            shapes.push((h, w));
            level_start.push(start);
            start += h * w;
            // [B·N, D, H·W] → [B·N, H·W, D]
            parts.push(level.clone().reshape([bn, d, h * w]).swap_dims(1, 2));
        }
        let flat = Tensor::cat(parts, 1).reshape([batch * num_cameras * start, channels]);
        Self {
            flat,
            levels,
            shapes,
            level_start,
            batch,
            num_cameras,
            channels,
        }
    }

    /// Positions per camera, S.
    pub fn positions_per_camera(&self) -> usize {
        self.shapes.iter().map(|(h, w)| h * w).sum()
    }

    /// Number of levels L.
    pub fn num_levels(&self) -> usize {
        self.shapes.len()
    }

    /// Flat row of `(b, camera, level, x, y)`.
    pub fn row(&self, b: usize, camera: usize, level: usize, x: usize, y: usize) -> usize {
        let (_, w) = self.shapes[level];
        (b * self.num_cameras + camera) * self.positions_per_camera()
            + self.level_start[level]
            + y * w
            + x
    }
}
