//! The user-facing `[model]` section of a job config ([`ModelConfig`]) and its two presets.
//!
//! Every field has a serde default (the `tiny` preset), unknown keys are rejected, and
//! [`ModelConfig::validate`] checks ranges once after merging, naming the full key and the bad
//! value. Internal layers are built from this section; they never read TOML themselves.

use serde::{Deserialize, Serialize};

use crate::error::ConfigValueError;

/// Number of detection classes (nuScenes detection taxonomy).
pub const NUM_DET_CLASSES: usize = 10;
/// Number of map classes (ped_crossing, divider, boundary).
pub const NUM_MAP_CLASSES: usize = 3;
/// Width of the detection box state `[x, y, z, log l, log w, log h, sin, cos, vx, vy, vz]`.
pub const BOX_STATE_DIMS: usize = 11;
/// Width of the detection regression target (the box state without `vz`).
pub const BOX_TARGET_DIMS: usize = 10;

/// A named size of the model; only numbers differ between presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// Small images, a narrow ResNet-18 and few anchors; trains on two CPU cores.
    Tiny,
    /// The reference SparseDrive/MomAD small model: ResNet-50, 256×704, 900/100 anchors.
    Paper,
}

/// Normalisation layer of the backbone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormKind {
    /// GroupNorm: independent of the batch, so data-parallel runs equal one large batch.
    GroupNorm,
    /// BatchNorm as the reference (statistics per replica; not equivalent under data parallelism).
    BatchNorm,
}

/// Which instance features the robust denoiser is applied to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DenoiseTarget {
    /// Detection (agent) instance features.
    Det,
    /// Map element instance features.
    Map,
}

/// `model.resnet`: the image backbone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResNetSection {
    /// ResNet depth: 18 or 34 (basic blocks) or 50 (bottlenecks).
    pub depth: u32,
    /// Multiplier on the standard stage widths 64/128/256/512 (1.0 = the standard ResNet).
    pub width_multiplier: f64,
}

/// `model.fpn`: the feature pyramid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FpnSection {
    /// First ResNet stage fed to the FPN (0 = C2 at stride 4, …, 3 = C5 at stride 32); the FPN
    /// has `4 − first_stage` levels, all `embed_dims` wide.
    pub first_stage: usize,
}

/// `model.det`: the detection head and its instance bank.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetSection {
    /// Total anchors (queries) per sample.
    pub num_anchors: usize,
    /// Instances carried to the next frame by the instance bank.
    pub num_temporal: usize,
    /// Decoder layers in total (single-frame + temporal).
    pub num_layers: usize,
    /// Leading single-frame decoder layers (the bank merges after the last of them).
    pub num_single_frame_layers: usize,
    /// Learnable key points per box (added to the 7 fixed ones).
    pub num_learnable_points: usize,
    /// Hidden width of the asymmetric FFN.
    pub ffn_dims: usize,
    /// Decay of cached confidences per frame.
    pub confidence_decay: f64,
    /// Largest |Δt| (s) for which cached instances are merged.
    pub max_time_interval_s: f64,
    /// Ground-truth boxes farther than this BEV radius (m) are not targets.
    pub gt_radius_m: f64,
}

impl DetSection {
    /// Key points per box (7 fixed + learnable).
    pub fn key_points(&self) -> usize {
        7 + self.num_learnable_points
    }
}

/// `model.map`: the online mapping head and its instance bank.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapSection {
    /// Polyline anchors (queries) per sample.
    pub num_anchors: usize,
    /// Instances carried to the next frame.
    pub num_temporal: usize,
    /// Points per polyline.
    pub num_points: usize,
    /// Decoder layers in total (single-frame + temporal).
    pub num_layers: usize,
    /// Leading single-frame decoder layers.
    pub num_single_frame_layers: usize,
    /// Learnable xy offsets per polyline point (each a key point at every height).
    pub num_learnable_points: usize,
    /// Heights (m) above `ground_height` at which key points are sampled.
    pub heights: Vec<f64>,
    /// Ground height in the lidar frame (m).
    pub ground_height: f64,
    /// Region of interest `[lateral x, longitudinal y]` extent (m), centred on the lidar.
    pub roi: [f64; 2],
    /// Hidden width of the asymmetric FFN.
    pub ffn_dims: usize,
    /// Decay of cached confidences per frame.
    pub confidence_decay: f64,
    /// Largest |Δt| (s) for which cached instances are merged.
    pub max_time_interval_s: f64,
}

impl MapSection {
    /// Key points per polyline (points × learnable offsets × heights).
    pub fn key_points(&self) -> usize {
        self.num_points * self.num_learnable_points * self.heights.len()
    }
}

/// `model.denoise`: robust instance denoising (paper §3.3), training-time Gaussian noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DenoiseSection {
    /// Whether the denoiser exists (and is applied).
    pub enabled: bool,
    /// Noise scale NS: standard deviation of the Gaussian added in training.
    pub noise_scale: f64,
    /// Which instance features are denoised.
    pub targets: Vec<DenoiseTarget>,
}

/// `model.depth`: SparseDrive's auxiliary dense depth branch (training only, both stages): a
/// 1×1 conv per FPN level predicting metric depth from lidar points projected into the cameras.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthSection {
    /// Whether the branch exists and its loss is trained.
    pub enabled: bool,
    /// Finest FPN levels supervised (the reference's 3).
    pub levels: usize,
    /// Loss weight (the reference's 0.2).
    pub weight: f64,
    /// Depths are clipped to `[0.1, max_depth_m]` (m).
    pub max_depth_m: f64,
}

impl Default for DepthSection {
    fn default() -> Self {
        Self {
            enabled: true,
            levels: 3,
            weight: 0.2,
            max_depth_m: 60.0,
        }
    }
}

/// `model.center`: an auxiliary dense 2D centre heatmap (training only, both stages; not part of
/// SparseDrive or MomAD): per supervised FPN level a small conv head predicts, for every class,
/// a Gaussian heatmap around the projected centres of the GT boxes (CenterNet's target and
/// penalty-reduced focal loss). Dense per-pixel object supervision of the backbone and FPN, which
/// the sparse heads otherwise train only through the few matched queries. Off by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CenterSection {
    /// Whether the head exists and its loss is trained.
    pub enabled: bool,
    /// Finest FPN levels supervised.
    pub levels: usize,
    /// Loss weight.
    pub weight: f64,
}

impl Default for CenterSection {
    fn default() -> Self {
        Self {
            enabled: false,
            levels: 1,
            weight: 1.0,
        }
    }
}

/// `model.loss`: stage-1 loss weights (reference values by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossSection {
    /// Weight of the detection focal classification loss.
    pub det_cls_weight: f64,
    /// Weight of the detection L1 box loss.
    pub det_box_weight: f64,
    /// Weight of the centerness BCE.
    pub det_cns_weight: f64,
    /// Weight of the yawness Gaussian focal loss.
    pub det_yns_weight: f64,
    /// Weight of the map focal classification loss.
    pub map_cls_weight: f64,
    /// Weight of the map smooth-L1 line loss.
    pub map_line_weight: f64,
    /// Matched predictions whose max class probability is at or below this get no box/line loss.
    pub cls_threshold_to_reg: f64,
}

/// The `[model]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// Cameras per sample.
    pub num_cameras: usize,
    /// Network input height (px).
    pub image_height: usize,
    /// Network input width (px).
    pub image_width: usize,
    /// Instance / FPN embedding width D.
    pub embed_dims: usize,
    /// Attention heads; also the number of channel groups of the deformable aggregation.
    pub num_heads: usize,
    /// Dropout of the attention layers. Non-zero values draw from Burn's global RNG, which makes
    /// runs depend on thread scheduling of that RNG; keep 0 for reproducible runs.
    pub attention_dropout: f64,
    /// Dropout of the deformable aggregation's attention weights in training (SparseDrive's
    /// `attn_drop` 0.15). Its masks are seeded per slot, so runs stay reproducible.
    pub dfa_dropout: f64,
    /// Backbone normalisation.
    pub norm: NormKind,
    /// GroupNorm groups (the largest divisor of each layer's channels not above this is used).
    pub norm_groups: usize,
    /// Backbone.
    pub resnet: ResNetSection,
    /// Feature pyramid.
    pub fpn: FpnSection,
    /// Detection head.
    pub det: DetSection,
    /// Map head.
    pub map: MapSection,
    /// Robust instance denoising.
    pub denoise: DenoiseSection,
    /// Dense depth supervision.
    pub depth: DepthSection,
    /// Auxiliary 2D centre heatmap supervision.
    pub center: CenterSection,
    /// Loss weights.
    pub loss: LossSection,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self::preset(Preset::Tiny)
    }
}

impl Default for ResNetSection {
    fn default() -> Self {
        ModelConfig::default().resnet
    }
}
impl Default for FpnSection {
    fn default() -> Self {
        ModelConfig::default().fpn
    }
}
impl Default for DetSection {
    fn default() -> Self {
        ModelConfig::default().det
    }
}
impl Default for MapSection {
    fn default() -> Self {
        ModelConfig::default().map
    }
}
impl Default for DenoiseSection {
    fn default() -> Self {
        ModelConfig::default().denoise
    }
}
impl Default for LossSection {
    fn default() -> Self {
        Self {
            det_cls_weight: 2.0,
            det_box_weight: 0.25,
            det_cns_weight: 1.0,
            det_yns_weight: 1.0,
            map_cls_weight: 1.0,
            map_line_weight: 10.0,
            cls_threshold_to_reg: 0.05,
        }
    }
}

impl ModelConfig {
    /// The configuration of a named preset.
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Tiny => Self {
                num_cameras: 6,
                image_height: 64,
                image_width: 176,
                embed_dims: 64,
                num_heads: 4,
                attention_dropout: 0.0,
                // The tiny model underfits its data (train ≈ val mAP, README): no regularising dropout.
                dfa_dropout: 0.0,
                norm: NormKind::GroupNorm,
                norm_groups: 8,
                resnet: ResNetSection {
                    depth: 18,
                    width_multiplier: 0.25,
                },
                fpn: FpnSection { first_stage: 1 },
                det: DetSection {
                    num_anchors: 96,
                    num_temporal: 32,
                    num_layers: 3,
                    num_single_frame_layers: 1,
                    num_learnable_points: 4,
                    ffn_dims: 128,
                    confidence_decay: 0.6,
                    max_time_interval_s: 2.0,
                    gt_radius_m: 55.0,
                },
                map: MapSection {
                    num_anchors: 24,
                    num_temporal: 8,
                    num_points: 10,
                    num_layers: 2,
                    num_single_frame_layers: 1,
                    num_learnable_points: 1,
                    heights: vec![0.0, 1.0],
                    ground_height: -1.84023,
                    roi: [30.0, 60.0],
                    ffn_dims: 128,
                    confidence_decay: 0.6,
                    max_time_interval_s: 2.0,
                },
                denoise: DenoiseSection {
                    enabled: true,
                    noise_scale: 0.1,
                    targets: vec![DenoiseTarget::Det, DenoiseTarget::Map],
                },
                depth: DepthSection::default(),
                center: CenterSection::default(),
                loss: LossSection::default(),
            },
            Preset::Paper => Self {
                num_cameras: 6,
                image_height: 256,
                image_width: 704,
                embed_dims: 256,
                num_heads: 8,
                attention_dropout: 0.0,
                dfa_dropout: 0.15,
                norm: NormKind::BatchNorm,
                norm_groups: 32,
                resnet: ResNetSection {
                    depth: 50,
                    width_multiplier: 1.0,
                },
                fpn: FpnSection { first_stage: 0 },
                det: DetSection {
                    num_anchors: 900,
                    num_temporal: 600,
                    num_layers: 6,
                    num_single_frame_layers: 1,
                    num_learnable_points: 6,
                    ffn_dims: 1024,
                    confidence_decay: 0.6,
                    max_time_interval_s: 2.0,
                    gt_radius_m: 55.0,
                },
                map: MapSection {
                    num_anchors: 100,
                    num_temporal: 33,
                    num_points: 20,
                    num_layers: 6,
                    num_single_frame_layers: 1,
                    num_learnable_points: 3,
                    heights: vec![0.0, 0.5, -0.5, 1.0, -1.0],
                    ground_height: -1.84023,
                    roi: [30.0, 60.0],
                    ffn_dims: 1024,
                    confidence_decay: 0.6,
                    max_time_interval_s: 2.0,
                },
                denoise: DenoiseSection {
                    enabled: true,
                    noise_scale: 0.1,
                    targets: vec![DenoiseTarget::Det, DenoiseTarget::Map],
                },
                depth: DepthSection::default(),
                center: CenterSection::default(),
                loss: LossSection::default(),
            },
        }
    }

    /// Number of FPN levels.
    pub fn num_levels(&self) -> usize {
        4usize.saturating_sub(self.fpn.first_stage)
    }

    /// Key points per detection box (7 fixed + learnable).
    pub fn det_key_points(&self) -> usize {
        self.det.key_points()
    }

    /// Key points per map polyline (points × learnable offsets × heights).
    pub fn map_key_points(&self) -> usize {
        self.map.key_points()
    }

    /// Checks ranges and cross-field invariants.
    ///
    /// # Errors
    ///
    /// [`ConfigValueError`] naming the full key (`model.det.num_anchors`) and the bad value.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        self.check_sizes()?;
        self.check_backbone()?;
        self.check_heads()?;
        self.check_dense_branches()?;
        self.check_loss()
    }

    /// Widths and counts are positive and the embedding splits into heads and groups of 8; dropouts are in [0, 1).
    fn check_sizes(&self) -> Result<(), ConfigValueError> {
        let positive = [
            ("num_cameras", self.num_cameras),
            ("image_height", self.image_height),
            ("image_width", self.image_width),
            ("embed_dims", self.embed_dims),
            ("num_heads", self.num_heads),
            ("norm_groups", self.norm_groups),
            ("det.num_anchors", self.det.num_anchors),
            ("det.num_layers", self.det.num_layers),
            ("det.ffn_dims", self.det.ffn_dims),
            ("map.num_anchors", self.map.num_anchors),
            ("map.num_layers", self.map.num_layers),
            ("map.num_learnable_points", self.map.num_learnable_points),
            ("map.ffn_dims", self.map.ffn_dims),
        ];
        for (key, v) in positive {
            if v == 0 {
                return invalid(key, "must be ≥ 1", "0");
            }
        }
        if !self.embed_dims.is_multiple_of(self.num_heads) {
            return invalid(
                "embed_dims",
                "must be divisible by num_heads",
                format!("{} % {} ≠ 0", self.embed_dims, self.num_heads),
            );
        }
        if !self.embed_dims.is_multiple_of(8) {
            return invalid("embed_dims", "must be a multiple of 8", self.embed_dims);
        }
        if !(0.0..1.0).contains(&self.attention_dropout) {
            return invalid(
                "attention_dropout",
                "must be in [0, 1)",
                self.attention_dropout,
            );
        }
        if !(0.0..1.0).contains(&self.dfa_dropout) {
            return invalid("dfa_dropout", "must be in [0, 1)", self.dfa_dropout);
        }
        Ok(())
    }

    /// ResNet depth and width, FPN levels.
    fn check_backbone(&self) -> Result<(), ConfigValueError> {
        if ![18, 34, 50].contains(&self.resnet.depth) {
            return invalid("resnet.depth", "must be 18, 34 or 50", self.resnet.depth);
        }
        let w = self.resnet.width_multiplier;
        if !(w.is_finite() && w > 0.0 && w <= 4.0) || (64.0 * w).round() < 4.0 {
            return invalid("resnet.width_multiplier", "must be in [1/16, 4]", w);
        }
        if self.fpn.first_stage > 3 {
            return invalid("fpn.first_stage", "must be in 0..=3", self.fpn.first_stage);
        }
        Ok(())
    }

    /// Detection and map heads: anchors, layers, decay, time limits, map geometry, denoising.
    fn check_heads(&self) -> Result<(), ConfigValueError> {
        for (prefix, anchors, temporal, layers, single) in [
            (
                "det",
                self.det.num_anchors,
                self.det.num_temporal,
                self.det.num_layers,
                self.det.num_single_frame_layers,
            ),
            (
                "map",
                self.map.num_anchors,
                self.map.num_temporal,
                self.map.num_layers,
                self.map.num_single_frame_layers,
            ),
        ] {
            if anchors < temporal {
                return invalid(
                    &format!("{prefix}.num_anchors"),
                    "must be ≥ num_temporal",
                    format!("{anchors} < {temporal}"),
                );
            }
            if single == 0 || single > layers {
                return invalid(
                    &format!("{prefix}.num_single_frame_layers"),
                    format!("must be in 1..=num_layers ({layers})"),
                    single,
                );
            }
        }
        for (key, v) in [
            ("det.confidence_decay", self.det.confidence_decay),
            ("map.confidence_decay", self.map.confidence_decay),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return invalid(key, "must be in [0, 1]", v);
            }
        }
        for (key, v) in [
            ("det.max_time_interval_s", self.det.max_time_interval_s),
            ("map.max_time_interval_s", self.map.max_time_interval_s),
            ("det.gt_radius_m", self.det.gt_radius_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return invalid(key, "must be a positive number", v);
            }
        }
        if self.map.num_points < 2 {
            return invalid("map.num_points", "must be ≥ 2", self.map.num_points);
        }
        if self.map.heights.is_empty() {
            return invalid("map.heights", "must list at least one height", "[]");
        }
        if self.map.roi.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return invalid(
                "map.roi",
                "must be two positive extents",
                format!("{:?}", self.map.roi),
            );
        }
        if !(self.denoise.noise_scale.is_finite() && self.denoise.noise_scale >= 0.0) {
            return invalid(
                "denoise.noise_scale",
                "must be ≥ 0",
                self.denoise.noise_scale,
            );
        }
        Ok(())
    }

    /// The auxiliary dense branches (depth, centre heatmap).
    fn check_dense_branches(&self) -> Result<(), ConfigValueError> {
        let dp = &self.depth;
        self.check_dense_branch("depth", dp.enabled, dp.levels, dp.weight)?;
        if !(dp.max_depth_m.is_finite() && dp.max_depth_m > 0.1) {
            return invalid("depth.max_depth_m", "must be > 0.1", dp.max_depth_m);
        }
        let ct = &self.center;
        self.check_dense_branch("center", ct.enabled, ct.levels, ct.weight)
    }

    /// A dense branch's supervised levels (when enabled) and loss weight.
    fn check_dense_branch(
        &self,
        section: &str,
        enabled: bool,
        levels: usize,
        weight: f64,
    ) -> Result<(), ConfigValueError> {
        if enabled && !(1..=self.num_levels()).contains(&levels) {
            return invalid(
                &format!("{section}.levels"),
                format!("must be in 1..={} (the FPN levels)", self.num_levels()),
                levels,
            );
        }
        if !(weight.is_finite() && weight >= 0.0) {
            return invalid(&format!("{section}.weight"), "must be ≥ 0", weight);
        }
        Ok(())
    }

    /// Loss weights and the regression gate.
    fn check_loss(&self) -> Result<(), ConfigValueError> {
        let l = &self.loss;
        for (key, v) in [
            ("loss.det_cls_weight", l.det_cls_weight),
            ("loss.det_box_weight", l.det_box_weight),
            ("loss.det_cns_weight", l.det_cns_weight),
            ("loss.det_yns_weight", l.det_yns_weight),
            ("loss.map_cls_weight", l.map_cls_weight),
            ("loss.map_line_weight", l.map_line_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return invalid(key, "must be ≥ 0", v);
            }
        }
        if !(0.0..1.0).contains(&l.cls_threshold_to_reg) {
            return invalid(
                "loss.cls_threshold_to_reg",
                "must be in [0, 1)",
                l.cls_threshold_to_reg,
            );
        }
        Ok(())
    }
}

/// The error of an invalid `model.<key>`.
fn invalid(
    key: &str,
    rule: impl Into<String>,
    value: impl ToString,
) -> Result<(), ConfigValueError> {
    invalid_in("model", key, rule, value)
}

/// The error of one bad value of a model-crate config section, naming `{section}.{key}`.
pub(crate) fn invalid_in(
    section: &str,
    key: &str,
    rule: impl Into<String>,
    value: impl ToString,
) -> Result<(), ConfigValueError> {
    Err(ConfigValueError::new(
        format!("{section}.{key}"),
        rule,
        value,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate() {
        ModelConfig::preset(Preset::Tiny).validate().unwrap();
        ModelConfig::preset(Preset::Paper).validate().unwrap();
        assert_eq!(ModelConfig::default(), ModelConfig::preset(Preset::Tiny));
    }

    #[test]
    fn toml_partial_section_uses_defaults() {
        let cfg: ModelConfig = toml::from_str(
            "norm = \"batch_norm\"\n[resnet]\ndepth = 50\n[denoise]\ntargets = [\"det\"]\nnoise_scale = 0.2\n",
        )
        .unwrap();
        assert_eq!(cfg.norm, NormKind::BatchNorm);
        assert_eq!(cfg.resnet.depth, 50);
        assert_eq!(cfg.resnet.width_multiplier, 0.25);
        assert_eq!(cfg.denoise.targets, vec![DenoiseTarget::Det]);
        assert!(cfg.denoise.enabled);
        assert_eq!(cfg.det, DetSection::default());
    }

    #[test]
    fn unknown_key_is_rejected() {
        let e = toml::from_str::<ModelConfig>("[det]\nnum_anchor = 3\n").unwrap_err();
        assert!(e.to_string().contains("num_anchor"), "{e}");
        let e = toml::from_str::<ModelConfig>("norm = \"layer_norm\"\n").unwrap_err();
        assert!(e.to_string().contains("layer_norm"), "{e}");
    }

    #[test]
    fn validate_names_key_and_value() {
        let mut cfg = ModelConfig::default();
        cfg.det.num_anchors = 10;
        cfg.det.num_temporal = 20;
        let e = cfg.validate().unwrap_err().to_string();
        assert_eq!(
            e,
            "model.det.num_anchors must be ≥ num_temporal, got 10 < 20"
        );
        let mut cfg = ModelConfig::default();
        cfg.resnet.depth = 101;
        assert_eq!(
            cfg.validate().unwrap_err().to_string(),
            "model.resnet.depth must be 18, 34 or 50, got 101"
        );
        let cfg = ModelConfig {
            embed_dims: 66,
            ..ModelConfig::default()
        };
        assert!(
            cfg.validate()
                .unwrap_err()
                .to_string()
                .starts_with("model.embed_dims")
        );
    }
}
