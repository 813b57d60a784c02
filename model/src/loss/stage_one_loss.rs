//! The stage-1 loss (spec §1.7, §5.1–5.2): per decoder layer `det_loss_{cls,box,cns,yns}_l` and
//! `map_loss_{cls,line}_l`, every term reported by name, and their sum; then the auxiliary dense terms
//! (`depth_loss`, `center_loss`) when their branches are on.

use burn::prelude::*;

use super::center_loss::center_loss;
use super::depth_loss::depth_loss;
use super::det_loss::det_layer_loss;
use super::map_loss::map_layer_loss;
use crate::config::ModelConfig;
use crate::error::InputError;
use crate::host::to_f32;
use crate::perception::PerceptionOutput;
use crate::targets::{NumPositives, StageOneTargets};

/// One named loss term.
#[derive(Debug, Clone)]
pub struct LossTerm {
    /// Name, e.g. `det_loss_cls_0`.
    pub name: String,
    /// Weighted value `[1]`.
    pub value: Tensor<1>,
}

/// The stage-1 loss of a batch.
#[derive(Debug, Clone)]
pub struct StageOneLossOutput {
    /// Sum of all terms `[1]`; call `backward` on it.
    pub total: Tensor<1>,
    /// Every term, det layers first, then map layers, then the dense terms.
    pub terms: Vec<LossTerm>,
    /// The normalisers used.
    pub num_positives: NumPositives,
    /// Last det layer's `(prediction, gt)` pairs per slot (stage 2's motion targets reuse them).
    pub det_matches: Vec<Vec<(usize, usize)>>,
}

impl StageOneLossOutput {
    /// Host values of the total (`loss`) and of every term, in order.
    pub fn values(&self) -> Vec<(String, f32)> {
        let mut parts = vec![self.total.clone()];
        parts.extend(self.terms.iter().map(|t| t.value.clone()));
        let host = to_f32(Tensor::cat(parts, 0).detach());
        std::iter::once("loss".to_string())
            .chain(self.terms.iter().map(|t| t.name.clone()))
            .zip(host)
            .collect()
    }
}

/// Computes the stage-1 loss. `num_positives` overrides the per-batch positive counts (a
/// data-parallel caller passes the totals over all ranks so that the summed gradients equal one
/// large batch); by default they come from `targets`.
///
/// # Errors
/// [`InputError::Shape`] when the targets do not have one entry per slot.
pub fn stage_one_loss(
    output: &PerceptionOutput,
    targets: &StageOneTargets,
    config: &ModelConfig,
    num_positives: Option<NumPositives>,
) -> Result<StageOneLossOutput, InputError> {
    let b = output.det.instance_feature.dims()[0];
    for (what, n) in [
        ("det targets", targets.det.len()),
        ("map targets", targets.map.len()),
    ] {
        if n != b {
            return Err(InputError::Shape {
                what,
                expected: b.to_string(),
                got: n.to_string(),
            });
        }
    }
    let npos = num_positives
        .unwrap_or_else(|| targets.num_positives(config.det.num_anchors, config.map.num_anchors));
    let w = &config.loss;
    let mut terms = Vec::new();
    let mut det_matches = Vec::new();
    for (l, pred) in output.det.layers.iter().enumerate() {
        let out = det_layer_loss(pred, &targets.det, npos.det, w);
        for (kind, value) in [
            ("cls", out.cls),
            ("box", out.bbox),
            ("cns", out.cns),
            ("yns", out.yns),
        ] {
            terms.push(LossTerm {
                name: format!("det_loss_{kind}_{l}"),
                value,
            });
        }
        det_matches = out.matches;
    }
    for (l, pred) in output.map.layers.iter().enumerate() {
        let out = map_layer_loss(pred, &targets.map, npos.map, config.map.roi, w);
        for (kind, value) in [("cls", out.cls), ("line", out.line)] {
            terms.push(LossTerm {
                name: format!("map_loss_{kind}_{l}"),
                value,
            });
        }
    }
    let samples = if npos.samples > 0.0 {
        npos.samples
    } else {
        b as f64
    };
    if let Some(pred) = &output.depth
        && config.depth.enabled
    {
        terms.push(LossTerm {
            name: "depth_loss".into(),
            value: depth_loss(
                pred,
                &targets.depth,
                samples,
                config.depth.max_depth_m,
                config.depth.weight,
            )?,
        });
    }
    if let Some(pred) = &output.center
        && config.center.enabled
        && !targets.center.is_empty()
    {
        terms.push(LossTerm {
            name: "center_loss".into(),
            value: center_loss(pred, &targets.center, samples, config.center.weight)?,
        });
    }
    let total = Tensor::cat(terms.iter().map(|t| t.value.clone()).collect(), 0).sum();
    Ok(StageOneLossOutput {
        total,
        terms,
        num_positives: npos,
        det_matches,
    })
}
