//! The optimiser step every rank applies identically: learning-rate schedule (linear warm-up +
//! cosine, mmcv's `CosineAnnealing` with `warmup='linear'`), gradient clipping by the global norm
//! on the all-reduced flat buffer, and AdamW with a separate learning rate for the image backbone
//! (two optimiser groups, each with its own state).

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;

use crate::config::TrainConfig;
use crate::params::ParamLayout;
use crate::worker_error::WorkerError;

/// Learning rate at `step` (0-based) of a run of `total` steps.
///
/// Regular: `min + (base − min)·(1 + cos(π·step/total))/2` with `min = base·min_lr_ratio`; during
/// warm-up (`step < warmup`) it is multiplied by `1 − (1 − step/warmup)·(1 − warmup_start_ratio)`.
pub fn learning_rate(cfg: &TrainConfig, step: u64) -> f64 {
    let total = cfg.steps.max(1) as f64;
    let base = cfg.lr;
    let min = base * cfg.min_lr_ratio;
    let t = (step as f64).min(total);
    let regular = min + (base - min) * (1.0 + (std::f64::consts::PI * t / total).cos()) / 2.0;
    if step < cfg.warmup_steps {
        let k = (1.0 - step as f64 / cfg.warmup_steps as f64) * (1.0 - cfg.warmup_start_ratio);
        regular * (1.0 - k)
    } else {
        regular
    }
}

/// L2 norm of `g` accumulated in `f64` in index order (identical on every rank for identical input).
pub fn global_norm(g: &[f32]) -> f64 {
    g.iter()
        .map(|&x| (x as f64) * (x as f64))
        .sum::<f64>()
        .sqrt()
}

/// Clips `g` in place to global norm `max_norm` (PyTorch's `clip_grad_norm_`: coefficient
/// `max_norm / (norm + 1e-6)` when below 1). Returns the norm before clipping.
pub fn clip_global_norm(g: &mut [f32], max_norm: f64) -> f64 {
    let norm = global_norm(g);
    if max_norm > 0.0 && norm.is_finite() {
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            let c = coef as f32;
            for x in g.iter_mut() {
                *x *= c;
            }
        }
    }
    norm
}

/// Two AdamW groups: parameters under the backbone prefixes, and the rest.
pub struct GroupedAdamW {
    backbone_prefixes: Vec<String>,
    backbone: ModuleOptimizer,
    rest: ModuleOptimizer,
}

fn adamw(cfg: &TrainConfig) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_beta_1(0.9)
        .with_beta_2(0.999)
        .with_epsilon(1e-8)
        .with_weight_decay(cfg.weight_decay as f32)
        .init()
}

impl GroupedAdamW {
    /// Fresh optimiser state; parameters whose path starts with one of `backbone_prefixes` get
    /// `lr × backbone_lr_mult`.
    pub fn new(cfg: &TrainConfig, backbone_prefixes: &[&str]) -> Self {
        Self {
            backbone_prefixes: backbone_prefixes.iter().map(|s| s.to_string()).collect(),
            backbone: adamw(cfg),
            rest: adamw(cfg),
        }
    }

    /// Whether `path` belongs to the backbone group.
    pub fn is_backbone(&self, path: &str) -> bool {
        self.backbone_prefixes
            .iter()
            .any(|p| path.starts_with(p.as_str()))
    }

    /// Applies one step with the (already reduced, scaled and clipped) flat gradients.
    pub fn step<M: Module>(
        &mut self,
        cfg: &TrainConfig,
        step: u64,
        model: M,
        layout: &ParamLayout,
        flat: &[f32],
        device: &Device,
    ) -> M {
        let grads = self.upload(layout, flat, device);
        self.apply(cfg, step, model, grads)
    }

    /// Copies the reduced flat gradient host → device, split into the two groups
    /// (`(backbone, rest)`): the one host-to-device copy of a step.
    pub fn upload(
        &self,
        layout: &ParamLayout,
        flat: &[f32],
        device: &Device,
    ) -> (GradientsParams, GradientsParams) {
        let inner = device.clone().inner();
        layout.unflatten_split(flat, &inner, |p| self.is_backbone(p))
    }

    /// Applies [`Self::upload`]ed gradients with step `step`'s learning rates.
    pub fn apply<M: Module>(
        &mut self,
        cfg: &TrainConfig,
        step: u64,
        model: M,
        (bb, rest): (GradientsParams, GradientsParams),
    ) -> M {
        let lr = learning_rate(cfg, step);
        let model = if bb.is_empty() {
            model
        } else {
            self.backbone.step(lr * cfg.backbone_lr_mult, model, bb)
        };
        self.rest.step(lr, model, rest)
    }

    /// Serialised state of both groups.
    ///
    /// # Errors
    /// When Burn cannot serialise the records.
    pub fn to_bytes(&self) -> Result<(Vec<u8>, Vec<u8>), WorkerError> {
        let state = |e| WorkerError::OptimizerState(format!("{e:?}"));
        let a = self.backbone.into_bytes().map_err(state)?;
        let b = self.rest.into_bytes().map_err(state)?;
        Ok((a.to_vec(), b.to_vec()))
    }

    /// Restores state written by [`GroupedAdamW::to_bytes`].
    ///
    /// # Errors
    /// When the bytes are not an optimiser record.
    pub fn load_bytes(self, backbone: Vec<u8>, rest: Vec<u8>) -> Result<Self, WorkerError> {
        let backbone = self
            .backbone
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(backbone))
            .map_err(|e| WorkerError::OptimizerState(format!("backbone group: {e:?}")))?;
        let rest = self
            .rest
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(rest))
            .map_err(|e| WorkerError::OptimizerState(format!("other parameters: {e:?}")))?;
        Ok(Self {
            backbone_prefixes: self.backbone_prefixes,
            backbone,
            rest,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> TrainConfig {
        TrainConfig {
            steps: 100,
            lr: 1.0,
            warmup_steps: 10,
            warmup_start_ratio: 1.0 / 3.0,
            min_lr_ratio: 1e-3,
            ..TrainConfig::default()
        }
    }

    #[test]
    fn schedule_matches_mmcv_formula() {
        let c = cfg();
        assert!(
            (learning_rate(&c, 0) - (1.0 / 3.0) * 1.0).abs() < 1e-12,
            "warm-up starts at 1/3"
        );
        let regular5 =
            1e-3 + (1.0 - 1e-3) * (1.0 + (std::f64::consts::PI * 5.0 / 100.0).cos()) / 2.0;
        let k = (1.0 - 0.5) * (2.0 / 3.0);
        assert!((learning_rate(&c, 5) - regular5 * (1.0 - k)).abs() < 1e-12);
        let regular50 = 1e-3 + (1.0 - 1e-3) * 0.5;
        assert!((learning_rate(&c, 50) - regular50).abs() < 1e-12);
        assert!((learning_rate(&c, 100) - 1e-3).abs() < 1e-12, "ends at min");
        let mut prev = f64::INFINITY;
        for s in 10..=100 {
            let lr = learning_rate(&c, s);
            assert!(lr <= prev + 1e-15);
            prev = lr;
        }
    }

    #[test]
    fn clipping_scales_to_max_norm() {
        let mut g = vec![3.0f32, 4.0];
        let n = clip_global_norm(&mut g, 1.0);
        assert!((n - 5.0).abs() < 1e-12);
        assert!((global_norm(&g) - 1.0).abs() < 1e-5);
        let mut small = vec![0.3f32, 0.4];
        clip_global_norm(&mut small, 1.0);
        assert_eq!(small, vec![0.3, 0.4], "below the limit nothing changes");
        let mut bad = vec![f32::NAN, 1.0];
        assert!(clip_global_norm(&mut bad, 1.0).is_nan());
    }
}
