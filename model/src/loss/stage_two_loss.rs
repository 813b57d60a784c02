//! The stage-2 loss (spec §1.7, §5.4–5.6): the stage-1 terms, `motion_loss_{cls,reg}`,
//! `planning_loss_{cls,reg,status}` for the base plan head and, for MomAD,
//! `planning_loss_{cls,reg,status}_refined` for the MPI plan head; every term reported by name,
//! and their sum.
//!
//! Data parallelism: every term is a sum over this batch divided by a **global** count
//! ([`StageTwoCounts`]: det/map positives, matched agents, samples), so summing the ranks'
//! gradients (the runtime does not divide) equals the gradient of one large batch.

use burn::prelude::*;

use super::motion_loss::motion_loss;
use super::planning_loss::{PlanningLoss, planning_loss};
use super::stage_one_loss::{LossTerm, stage_one_loss};
use crate::config::ModelConfig;
use crate::error::InputError;
use crate::host::to_f32;
use crate::momad_output::MomadOutput;
use crate::planner::PlannerConfig;
use crate::stage_two_targets::{StageTwoCounts, StageTwoTargets};

/// The stage-2 loss of a batch.
#[derive(Debug, Clone)]
pub struct StageTwoLossOutput {
    /// Sum of all terms `[1]`; call `backward` on it.
    pub total: Tensor<1>,
    /// Every term: stage 1 first, then motion, planning and refined planning.
    pub terms: Vec<LossTerm>,
    /// The normalisers used.
    pub counts: StageTwoCounts,
    /// Last det layer's `(prediction, gt)` pairs per slot.
    pub det_matches: Vec<Vec<(usize, usize)>>,
}

impl StageTwoLossOutput {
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

fn push_planning(terms: &mut Vec<LossTerm>, loss: PlanningLoss, suffix: &str) {
    for (kind, value) in [
        ("cls", loss.cls),
        ("reg", loss.reg),
        ("status", loss.status),
    ] {
        terms.push(LossTerm {
            name: format!("planning_loss_{kind}{suffix}"),
            value,
        });
    }
}

/// Computes the stage-2 loss. `counts` overrides the per-batch normalisers (a data-parallel
/// caller passes the totals over all global slots); by default they come from `targets`.
///
/// # Errors
/// [`InputError::Shape`] when the output has no motion–planning part or the targets do not have
/// one entry per slot (or too few ego steps).
pub fn stage_two_loss(
    output: &MomadOutput,
    targets: &StageTwoTargets,
    model: &ModelConfig,
    planner: &PlannerConfig,
    counts: Option<StageTwoCounts>,
) -> Result<StageTwoLossOutput, InputError> {
    let Some(mp) = &output.motion_planning else {
        return Err(InputError::Shape {
            what: "model outputs",
            expected: "a stage-2 model (motion and planning)".into(),
            got: "a perception-only model".into(),
        });
    };
    let b = output.perception.det.instance_feature.dims()[0];
    let t = planner.ego_future_steps;
    for (what, n) in [
        ("agent futures", targets.agents.len()),
        ("ego targets", targets.ego.len()),
    ] {
        if n != b {
            return Err(InputError::Shape {
                what,
                expected: b.to_string(),
                got: n.to_string(),
            });
        }
    }
    if let Some(e) = targets
        .ego
        .iter()
        .find(|e| e.offsets.len() < t || e.mask.len() < t)
    {
        return Err(InputError::Shape {
            what: "ego target steps",
            expected: format!("≥ {t}"),
            got: e.offsets.len().min(e.mask.len()).to_string(),
        });
    }
    let counts =
        counts.unwrap_or_else(|| targets.counts(model.det.num_anchors, model.map.num_anchors));
    let s1 = stage_one_loss(
        &output.perception,
        &targets.stage_one,
        model,
        Some(counts.positives),
    )?;
    let mut terms = s1.terms;
    let w = &planner.loss;
    let motion = motion_loss(
        &mp.motion,
        &s1.det_matches,
        &targets.agents,
        counts.motion_positives,
        w,
    );
    terms.push(LossTerm {
        name: "motion_loss_cls".into(),
        value: motion.cls,
    });
    terms.push(LossTerm {
        name: "motion_loss_reg".into(),
        value: motion.reg,
    });
    let modes = planner.plan_modes;
    push_planning(
        &mut terms,
        planning_loss(&mp.plan, &targets.ego, modes, counts.samples, w),
        "",
    );
    if let Some(refined) = &mp.refined_plan {
        push_planning(
            &mut terms,
            planning_loss(refined, &targets.ego, modes, counts.samples, w),
            "_refined",
        );
    }
    let total = Tensor::cat(terms.iter().map(|t| t.value.clone()).collect(), 0).sum();
    Ok(StageTwoLossOutput {
        total,
        terms,
        counts,
        det_matches: s1.det_matches,
    })
}
