//! The sparse decoder shared by the detection and map heads (spec §1.3–1.4; SparseDrive uses one
//! `Sparse4DHead` class for both): anchors and a temporal instance bank, a stack of decoder
//! layers, the bank merge after the last single-frame layer followed by the robust instance
//! denoiser, and the bank update. What differs between the heads — attention kind, key points,
//! refinement, anchor encoding — is the layer type `L` and the encoder type `E`.
//!
//! Op order of one layer: `temp_gnn` (temporal layers), `gnn` (where present), `norm`,
//! `deformable`, `ffn`, `norm`, `refine`; the anchors are re-encoded after every layer but the
//! last.
//!
//! Dimension legend: B batch, A anchors, T temporal instances, D embedding, K key points.

use burn::prelude::*;

use crate::config::{DenoiseTarget, ModelConfig};
use crate::denoise::{InstanceDenoiser, InstanceDenoiserConfig};
use crate::dfa::{CameraGeometry, DeformableAggregation, DeformableAggregationInput, FeatureMaps};
use crate::error::InputError;
use crate::frame_meta::FrameMeta;
use crate::temporal::{InstanceBank, InstanceBankState, TemporalInstances};

/// The shared sizes of a sparse head, taken from the model section.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseHeadCommon {
    /// Embedding width D.
    pub embed_dims: usize,
    /// Attention heads (also the aggregation's channel groups).
    pub num_heads: usize,
    /// Attention dropout.
    pub attention_dropout: f64,
    /// Dropout of the aggregation's attention weights in training.
    pub dfa_dropout: f64,
    /// Feature pyramid levels sampled by the aggregation.
    pub num_levels: usize,
    /// Noise scale of this head's instance denoiser; `None` without one.
    pub denoise_noise_scale: Option<f64>,
}

impl SparseHeadCommon {
    /// The shared sizes of the head `target` of `model`.
    pub fn from_model(model: &ModelConfig, target: DenoiseTarget) -> Self {
        Self {
            embed_dims: model.embed_dims,
            num_heads: model.num_heads,
            attention_dropout: model.attention_dropout,
            dfa_dropout: model.dfa_dropout,
            num_levels: model.num_levels(),
            denoise_noise_scale: (model.denoise.enabled && model.denoise.targets.contains(&target))
                .then_some(model.denoise.noise_scale),
        }
    }

    /// The denoiser of a head, when it has one.
    pub fn denoiser(&self, device: &Device) -> Option<InstanceDenoiser> {
        self.denoise_noise_scale.map(|scale| {
            InstanceDenoiserConfig::new(self.embed_dims)
                .with_noise_scale(scale)
                .init(device)
        })
    }
}

/// What one decoder layer of a sparse head does; the loop of [`SparseHead::forward`] calls these
/// in the op order of the module docs.
pub trait SparseLayer {
    /// The output of `refine`.
    type Prediction: SparsePrediction;
    /// Noise stream of this head's denoiser.
    const NOISE_STREAM: u64;
    /// Salt of this head's per-layer aggregation dropout seeds.
    const DROPOUT_SALT: u64;

    /// `temp_gnn` (with the cached instances when any slot has them), `gnn` and their `norm`,
    /// as far as this layer has them.
    ///
    /// # Shapes
    /// - feature, anchor_embed: `[B, A, D]`; cached: `[B, T, D]` each → `[B, A, D]`
    fn attend(
        &self,
        feature: Tensor<3>,
        anchor_embed: Tensor<3>,
        cached: Option<(Tensor<3>, Tensor<3>)>,
        has_cache: &[bool],
    ) -> Tensor<3>;

    /// Key points around the anchors.
    ///
    /// # Shapes
    /// - anchor `[B, A, S]`, feature `[B, A, D]` → `[B, A, K, 3]`
    fn key_points(&self, anchor: Tensor<3>, feature: Tensor<3>) -> Tensor<4>;

    /// `deformable`.
    fn aggregation(&self) -> &DeformableAggregation;

    /// `ffn` and its `norm`.
    ///
    /// # Shapes
    /// - `[B, A, 2D]` → `[B, A, D]`
    fn ffn(&self, aggregated: Tensor<3>) -> Tensor<3>;

    /// `refine`: the new anchors and the class logits.
    ///
    /// # Shapes
    /// - feature, anchor_embed `[B, A, D]`, anchor `[B, A, S]`, time_interval `[B, 1, 1]`
    fn refine(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        anchor_embed: Tensor<3>,
        time_interval: Tensor<3>,
    ) -> Self::Prediction;
}

/// The part of a layer's prediction the decoder loop reads.
pub trait SparsePrediction {
    /// Refined anchors `[B, A, S]`.
    fn anchor(&self) -> Tensor<3>;
    /// Class logits `[B, A, C]`.
    fn cls(&self) -> Tensor<3>;
}

/// Encodes anchors into the positional embedding of the instances.
pub trait AnchorEncoder {
    /// # Shapes
    /// - `[B, A, S]` → `[B, A, D]`
    fn encode(&self, anchor: Tensor<3>) -> Tensor<3>;
}

/// A sparse head: decoder layers `L` over anchors encoded by `E`.
#[derive(Module, Debug)]
pub struct SparseHead<L, E> {
    /// Learnable anchors (and, for map, instance features) and the temporal bank.
    pub bank: InstanceBank,
    /// Anchor encoder (detection's is shared with stage 2's motion head).
    pub anchor_encoder: E,
    /// Decoder layers.
    pub layers: Vec<L>,
    /// Robust instance denoiser (when enabled for this head).
    pub denoiser: Option<InstanceDenoiser>,
    pub(crate) num_single_frame: usize,
}

/// Inputs of [`SparseHead::forward`].
#[derive(Debug, Clone)]
pub struct SparseHeadInput<'a> {
    /// Packed image features.
    pub features: &'a FeatureMaps,
    /// Camera geometry.
    pub cameras: &'a CameraGeometry,
    /// Bank state per slot.
    pub states: &'a [InstanceBankState],
    /// Time and pose per slot.
    pub frames: &'a [FrameMeta],
    /// Per-slot seeds of the training noise; `None` in evaluation.
    pub noise_seeds: Option<&'a [u64]>,
}

/// Outputs of [`SparseHead::forward`].
#[derive(Debug, Clone)]
pub struct SparseHeadOutput<P> {
    /// One prediction per decoder layer.
    pub layers: Vec<P>,
    /// Final instance features `[B, A, D]`.
    pub instance_feature: Tensor<3>,
    /// Anchor embedding used by the last layer `[B, A, D]` (as the reference returns it).
    pub anchor_embed: Tensor<3>,
    /// Track id of every final instance, per slot.
    pub instance_ids: Vec<Vec<i64>>,
    /// Per slot: the cached instances were merged (|Δt| within the limit).
    pub temporal_mask: Vec<bool>,
    /// Per slot Δt used for velocities (s).
    pub time_interval: Vec<f32>,
    /// New bank state per slot.
    pub states: Vec<InstanceBankState>,
}

impl<L: SparseLayer, E: AnchorEncoder> SparseHead<L, E> {
    /// Runs the decoder.
    ///
    /// # Shapes
    /// - input: see [`SparseHeadInput`] (B slots)
    /// - output: per layer the prediction of `L` over `[B, A, ·]`
    ///
    /// # Errors
    /// [`InputError`] when the states do not match the batch or this bank.
    pub fn forward(
        &self,
        input: SparseHeadInput<'_>,
    ) -> Result<SparseHeadOutput<L::Prediction>, InputError> {
        let b = input.frames.len();
        let device = input.features.flat.device();
        let temporal = self.bank.temporal(input.states, input.frames, &device)?;
        let dt = InstanceBank::time_interval_tensor(&temporal, &device);
        let (mut feature, mut anchor) = self.bank.initial(b);
        let mut anchor_embed = self.anchor_encoder.encode(anchor.clone());
        let mut temp_embed = temporal
            .anchor
            .clone()
            .map(|a| self.anchor_encoder.encode(a));
        let mut merged_ids = vec![vec![-1i64; self.bank.num_anchors()]; b];
        let mut predictions = Vec::with_capacity(self.layers.len());
        let t = self.bank.num_temporal();
        for (i, layer) in self.layers.iter().enumerate() {
            feature = layer.attend(
                feature,
                anchor_embed.clone(),
                temporal_keys(&temporal, &temp_embed),
                &temporal.has_cache,
            );
            let key_points = layer.key_points(anchor.clone(), feature.clone());
            let aggregated = layer.aggregation().forward(DeformableAggregationInput {
                instance_feature: feature,
                anchor_embed: anchor_embed.clone(),
                key_points,
                features: input.features,
                cameras: input.cameras,
                dropout_seeds: input.noise_seeds.map(|seeds| {
                    seeds
                        .iter()
                        .map(|s| {
                            s ^ (L::DROPOUT_SALT + i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                        })
                        .collect()
                }),
            });
            feature = layer.ffn(aggregated);
            let pred = layer.refine(feature.clone(), anchor, anchor_embed.clone(), dt.clone());
            anchor = pred.anchor();
            if i + 1 == self.num_single_frame {
                let (f, a, ids) = self.bank.merge(feature, anchor, pred.cls(), &temporal);
                feature = f;
                anchor = a;
                merged_ids = ids;
                if let Some(den) = &self.denoiser {
                    feature = den.forward(feature, input.noise_seeds, L::NOISE_STREAM);
                }
            }
            if i + 1 != self.layers.len() {
                anchor_embed = self.anchor_encoder.encode(anchor.clone());
                if i + 1 > self.num_single_frame && temp_embed.is_some() {
                    let [_, _, d] = anchor_embed.dims();
                    temp_embed = Some(anchor_embed.clone().slice([0..b, 0..t, 0..d]));
                }
            }
            predictions.push(pred);
        }
        let last_cls = predictions
            .last()
            .map(SparsePrediction::cls)
            .unwrap_or_else(|| Tensor::zeros([b, 1, 1], &device));
        let (states, instance_ids) = self.bank.cache(
            feature.clone(),
            anchor,
            last_cls,
            &temporal,
            &merged_ids,
            input.frames,
        );
        Ok(SparseHeadOutput {
            layers: predictions,
            instance_feature: feature,
            anchor_embed,
            instance_ids,
            temporal_mask: temporal.merge.clone(),
            time_interval: temporal.time_interval.clone(),
            states,
        })
    }
}

/// Cached features and their positional embedding for `temp_gnn`, if any slot has a cache.
fn temporal_keys(
    temporal: &TemporalInstances,
    temp_embed: &Option<Tensor<3>>,
) -> Option<(Tensor<3>, Tensor<3>)> {
    match (&temporal.feature, temp_embed) {
        (Some(f), Some(e)) => Some((f.clone(), e.clone())),
        _ => None,
    }
}
