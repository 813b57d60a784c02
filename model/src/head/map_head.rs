//! The online-mapping head (spec §1.4): the [`SparseHead`] decoder over polyline anchors with
//! learnable instance features, plain (non-decoupled) attention, polyline key points at several heights,
//! and fully residual polyline refinement.
//!
//! Op order: single-frame layers `gnn, norm, deformable, ffn, norm, refine`; temporal layers
//! `temp_gnn, gnn, norm, deformable, ffn, norm, refine`. The bank merges after the last
//! single-frame refine, followed by the denoiser when enabled for map.
//!
//! Dimension legend: B batch, A anchors, T temporal instances, D embedding, M points per
//! polyline, C = 3 classes.

use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;

use super::polyline_encoder::{PolylineAnchorEncoder, PolylineAnchorEncoderConfig};
use super::polyline_refinement::{
    PolylinePrediction, PolylineRefinement, PolylineRefinementConfig,
};
use super::positional_attention::{PositionalAttention, PositionalAttentionConfig};
use super::sparse_head::{
    AnchorEncoder, SparseHead, SparseHeadCommon, SparseHeadInput, SparseHeadOutput, SparseLayer,
    SparsePrediction,
};
use crate::config::MapSection;
use crate::dfa::{
    DeformableAggregation, DeformableAggregationConfig, PolylineKeyPoints, PolylineKeyPointsConfig,
};
use crate::nn::{AsymmetricFfn, AsymmetricFfnConfig};
use crate::temporal::{AnchorKind, InstanceBankConfig};

/// Noise stream id of the map denoiser.
pub const MAP_NOISE_STREAM: u64 = 2;

/// Configuration of a [`MapHead`].
#[derive(Debug, Clone)]
pub struct MapHeadConfig {
    /// Sizes shared with the detection head.
    pub common: SparseHeadCommon,
    /// The `model.map` section.
    pub map: MapSection,
    /// Initial polyline anchors `[A, 2M]` row-major (m).
    pub anchors: Vec<f32>,
}

/// One decoder layer.
#[derive(Module, Debug)]
pub struct MapLayer {
    /// `temp_gnn` (temporal layers only).
    pub temp_attention: Option<PositionalAttention>,
    /// `gnn`.
    pub self_attention: PositionalAttention,
    /// The `norm` after the attention ops.
    pub attention_norm: LayerNorm,
    /// Key points along the polylines.
    pub key_points: PolylineKeyPoints,
    /// `deformable`.
    pub aggregation: DeformableAggregation,
    /// `ffn` (2D → D).
    pub ffn: AsymmetricFfn,
    /// The `norm` after the FFN.
    pub ffn_norm: LayerNorm,
    /// `refine`.
    pub refine: PolylineRefinement,
}

/// The map head: the sparse decoder over polyline anchors.
pub type MapHead = SparseHead<MapLayer, PolylineAnchorEncoder>;
/// Inputs of the map head.
pub type MapHeadInput<'a> = SparseHeadInput<'a>;
/// Outputs of the map head: per layer `cls [B, A, 3]`, `points [B, A, 2M]`.
pub type MapHeadOutput = SparseHeadOutput<PolylinePrediction>;

impl MapHeadConfig {
    /// Builds the head.
    ///
    /// # Panics
    /// If `anchors` is not `num_anchors · 2 · num_points` long.
    pub fn init(&self, device: &Device) -> MapHead {
        let (c, map) = (&self.common, &self.map);
        let d = c.embed_dims;
        let attention = || {
            PositionalAttentionConfig::new(d, c.num_heads)
                .with_dropout(c.attention_dropout)
                .init(device)
        };
        let layers = (0..map.num_layers)
            .map(|i| MapLayer {
                temp_attention: (i >= map.num_single_frame_layers && map.num_temporal > 0)
                    .then(attention),
                self_attention: attention(),
                attention_norm: LayerNormConfig::new(d).init(device),
                key_points: PolylineKeyPointsConfig::new(
                    d,
                    map.num_points,
                    map.num_learnable_points,
                    map.heights.clone(),
                    map.ground_height,
                )
                .init(device),
                aggregation: DeformableAggregationConfig::new(
                    d,
                    c.num_heads,
                    c.num_levels,
                    map.key_points(),
                )
                .with_dropout(c.dfa_dropout)
                .init(device),
                ffn: AsymmetricFfnConfig::new(2 * d, map.ffn_dims, d).init(device),
                ffn_norm: LayerNormConfig::new(d).init(device),
                refine: PolylineRefinementConfig::new(d, map.num_points).init(device),
            })
            .collect();
        SparseHead {
            bank: InstanceBankConfig::new(
                map.num_anchors,
                map.num_temporal,
                2 * map.num_points,
                d,
                AnchorKind::Polyline,
                self.anchors.clone(),
            )
            .with_learnable_features(true)
            .with_confidence_decay(map.confidence_decay)
            .with_max_time_interval_s(map.max_time_interval_s)
            .with_name("map".into())
            .init(device),
            anchor_encoder: PolylineAnchorEncoderConfig::new(map.num_points, d).init(device),
            layers,
            denoiser: c.denoiser(device),
            num_single_frame: map.num_single_frame_layers,
        }
    }
}

impl SparseLayer for MapLayer {
    type Prediction = PolylinePrediction;
    const NOISE_STREAM: u64 = MAP_NOISE_STREAM;
    const DROPOUT_SALT: u64 = 0x5DFA_0002;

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
        feature = self.self_attention.self_attention(feature, anchor_embed);
        self.attention_norm.forward(feature)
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

    /// Polylines are refined without a time interval.
    fn refine(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        anchor_embed: Tensor<3>,
        _time_interval: Tensor<3>,
    ) -> PolylinePrediction {
        self.refine.forward(feature, anchor, anchor_embed)
    }
}

impl SparsePrediction for PolylinePrediction {
    fn anchor(&self) -> Tensor<3> {
        self.points.clone()
    }

    fn cls(&self) -> Tensor<3> {
        self.cls.clone()
    }
}

impl AnchorEncoder for PolylineAnchorEncoder {
    fn encode(&self, anchor: Tensor<3>) -> Tensor<3> {
        self.forward(anchor)
    }
}
