//! The detection head (spec §1.3): the [`SparseHead`] decoder over box anchors with decoupled
//! attention, box key points, an asymmetric FFN and box refinement.
//!
//! Op order (the reference's stage layout): layer 0 `deformable, ffn, norm, refine`; further
//! single-frame layers `gnn, norm, deformable, ffn, norm, refine`; temporal layers
//! `temp_gnn, gnn, norm, deformable, ffn, norm, refine`. After the last single-frame refine the
//! bank merges the cached instances and, if enabled, the denoiser runs.
//!
//! Dimension legend: B batch, A anchors, T temporal instances, D embedding, P key points,
//! C = 10 classes.

use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;

use super::box_encoder::{BoxAnchorEncoder, BoxAnchorEncoderConfig};
use super::box_refinement::{BoxPrediction, BoxRefinement, BoxRefinementConfig};
use super::decoupled_attention::{DecoupledAttention, DecoupledAttentionConfig};
use super::sparse_head::{
    AnchorEncoder, SparseHead, SparseHeadCommon, SparseHeadInput, SparseHeadOutput, SparseLayer,
    SparsePrediction,
};
use crate::config::{BOX_STATE_DIMS, DetSection};
use crate::dfa::{
    BoxKeyPoints, BoxKeyPointsConfig, DeformableAggregation, DeformableAggregationConfig,
};
use crate::nn::{AsymmetricFfn, AsymmetricFfnConfig};
use crate::temporal::{AnchorKind, InstanceBankConfig};

/// Noise stream id of the detection denoiser.
pub const DET_NOISE_STREAM: u64 = 1;

/// Configuration of a [`DetHead`].
#[derive(Debug, Clone)]
pub struct DetHeadConfig {
    /// Sizes shared with the map head.
    pub common: SparseHeadCommon,
    /// The `model.det` section.
    pub det: DetSection,
    /// Initial anchors `[A, 11]` row-major.
    pub anchors: Vec<f32>,
}

/// One decoder layer.
#[derive(Module, Debug)]
pub struct DetLayer {
    /// `temp_gnn` (temporal layers only).
    pub temp_attention: Option<DecoupledAttention>,
    /// `gnn` (all layers but the first).
    pub self_attention: Option<DecoupledAttention>,
    /// The `norm` after the attention ops.
    pub attention_norm: Option<LayerNorm>,
    /// Key points around the boxes.
    pub key_points: BoxKeyPoints,
    /// `deformable`.
    pub aggregation: DeformableAggregation,
    /// `ffn` (2D → D).
    pub ffn: AsymmetricFfn,
    /// The `norm` after the FFN.
    pub ffn_norm: LayerNorm,
    /// `refine`.
    pub refine: BoxRefinement,
}

/// The detection head: the sparse decoder over box anchors.
pub type DetHead = SparseHead<DetLayer, BoxAnchorEncoder>;
/// Inputs of the detection head.
pub type DetHeadInput<'a> = SparseHeadInput<'a>;
/// Outputs of the detection head: per layer `cls [B, A, 10]`, `boxes [B, A, 11]`,
/// `quality [B, A, 2]`.
pub type DetHeadOutput = SparseHeadOutput<BoxPrediction>;

impl DetHeadConfig {
    /// Builds the head.
    ///
    /// # Panics
    /// If `anchors` is not `num_anchors · 11` long.
    pub fn init(&self, device: &Device) -> DetHead {
        let (c, det) = (&self.common, &self.det);
        let d = c.embed_dims;
        let attention = || {
            DecoupledAttentionConfig::new(d, c.num_heads)
                .with_dropout(c.attention_dropout)
                .init(device)
        };
        let layers = (0..det.num_layers)
            .map(|i| DetLayer {
                temp_attention: (i >= det.num_single_frame_layers && det.num_temporal > 0)
                    .then(attention),
                self_attention: (i > 0).then(attention),
                attention_norm: (i > 0).then(|| LayerNormConfig::new(d).init(device)),
                key_points: BoxKeyPointsConfig::new(d, det.num_learnable_points).init(device),
                aggregation: DeformableAggregationConfig::new(
                    d,
                    c.num_heads,
                    c.num_levels,
                    det.key_points(),
                )
                .with_dropout(c.dfa_dropout)
                .init(device),
                ffn: AsymmetricFfnConfig::new(2 * d, det.ffn_dims, d).init(device),
                ffn_norm: LayerNormConfig::new(d).init(device),
                refine: BoxRefinementConfig::new(d).init(device),
            })
            .collect();
        SparseHead {
            bank: InstanceBankConfig::new(
                det.num_anchors,
                det.num_temporal,
                BOX_STATE_DIMS,
                d,
                AnchorKind::Box,
                self.anchors.clone(),
            )
            .with_confidence_decay(det.confidence_decay)
            .with_max_time_interval_s(det.max_time_interval_s)
            .with_name("det".into())
            .init(device),
            anchor_encoder: BoxAnchorEncoderConfig::new(d).init(device),
            layers,
            denoiser: c.denoiser(device),
            num_single_frame: det.num_single_frame_layers,
        }
    }
}

impl SparseLayer for DetLayer {
    type Prediction = BoxPrediction;
    const NOISE_STREAM: u64 = DET_NOISE_STREAM;
    const DROPOUT_SALT: u64 = 0x5DFA_0001;

    fn attend(
        &self,
        mut feature: Tensor<3>,
        anchor_embed: Tensor<3>,
        cached: Option<(Tensor<3>, Tensor<3>)>,
        has_cache: &[bool],
    ) -> Tensor<3> {
        if let Some(attn) = &self.temp_attention {
            feature = attn.temporal_attention(feature, anchor_embed.clone(), cached, has_cache);
        }
        if let Some(attn) = &self.self_attention {
            feature = attn.self_attention(feature, anchor_embed);
        }
        match &self.attention_norm {
            Some(norm) => norm.forward(feature),
            None => feature,
        }
    }

    fn key_points(&self, anchor: Tensor<3>, feature: Tensor<3>) -> Tensor<4> {
        self.key_points.forward(anchor, feature)
    }

    fn aggregation(&self) -> &DeformableAggregation {
        &self.aggregation
    }

    fn ffn(&self, aggregated: Tensor<3>) -> Tensor<3> {
        self.ffn_norm.forward(self.ffn.forward(aggregated))
    }

    fn refine(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        anchor_embed: Tensor<3>,
        time_interval: Tensor<3>,
    ) -> BoxPrediction {
        self.refine
            .forward(feature, anchor, anchor_embed, time_interval)
    }
}

impl SparsePrediction for BoxPrediction {
    fn anchor(&self) -> Tensor<3> {
        self.boxes.clone()
    }

    fn cls(&self) -> Tensor<3> {
        self.cls.clone()
    }
}

impl AnchorEncoder for BoxAnchorEncoder {
    fn encode(&self, anchor: Tensor<3>) -> Tensor<3> {
        self.forward(anchor)
    }
}
