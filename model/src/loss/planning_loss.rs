//! Planning loss (spec §5.5), for the base and the MPI plan heads: the modes of the GT command
//! are selected; the positive is the mode with the smallest masked ADE of cumulative positions
//! — of the fixed anchors when the head regresses residuals to them
//! ([`crate::PlanAnchoring::Residual`]), of the predicted candidates otherwise (the reference);
//! focal classification over those modes, L1 on the positive mode's per-step offsets with the
//! ego-future mask, and L1 on the ego status. All three are means over the batch (the
//! reference has no `avg_factor` here): sums divided by `samples · modes`, `samples · T · 2` and
//! `samples · 10`, with `samples` the global batch size.
//!
//! Dimension legend: B batch, K candidates, P modes per command, T steps, S = 10 status.

use burn::prelude::*;

use super::focal::sigmoid_focal;
use super::motion_loss::{best_mode, best_mode_of_positions, cumsum};
use crate::host::{from_f32, from_i64, to_f32};
use crate::planner::{PlanHeadOutput, PlannerLossSection};
use crate::stage_two_targets::EgoTarget;

/// The three planning terms.
#[derive(Debug, Clone)]
pub struct PlanningLoss {
    /// Focal classification, weighted, `[1]`.
    pub cls: Tensor<1>,
    /// L1 offsets, weighted, `[1]`.
    pub reg: Tensor<1>,
    /// L1 ego status, weighted, `[1]`.
    pub status: Tensor<1>,
}

/// The planning loss of one plan head. `samples` is the (global) batch size.
///
/// # Shapes
/// - pred: `cls [B, K]`, `reg [B, K, T, 2]`, `status [B, 10]`
/// - ego: B entries with at least T steps
pub fn planning_loss(
    pred: &PlanHeadOutput,
    ego: &[EgoTarget],
    modes: usize,
    samples: f64,
    w: &PlannerLossSection,
) -> PlanningLoss {
    let [b, k, t, _] = pred.reg.dims();
    let [_, s] = pred.status.dims();
    let device = pred.reg.device();
    let samples = samples.max(1.0);
    let reg_host = to_f32(pred.reg.clone().detach());
    let (mut cls_index, mut onehot, mut weight, mut best) = (vec![], vec![], vec![], vec![]);
    let (mut gt, mut mask, mut status) = (vec![], vec![], vec![]);
    for (slot, target) in ego.iter().enumerate().take(b) {
        let off: Vec<[f32; 2]> = target.offsets.iter().take(t).copied().collect();
        let m: Vec<bool> = target.mask.iter().take(t).copied().collect();
        let cum = cumsum(&off);
        let start = target.command * modes;
        let mode = match &pred.anchor_positions {
            Some(anchors) => best_mode_of_positions(
                &anchors[start * t * 2..(start + modes) * t * 2],
                modes,
                t,
                &cum,
                &m,
            ),
            None => best_mode(
                &reg_host[(slot * k + start) * t * 2..(slot * k + start + modes) * t * 2],
                modes,
                t,
                &cum,
                &m,
            ),
        };
        cls_index.extend((start..start + modes).map(|i| i as i64));
        onehot.extend((0..modes).map(|i| f32::from(u8::from(i == mode))));
        weight.push(f32::from(u8::from(m.iter().any(|v| *v))));
        best.push((start + mode) as i64);
        gt.extend(off.iter().flatten().copied());
        mask.extend(m.iter().flat_map(|v| [f32::from(u8::from(*v)); 2]));
        status.extend(target.ego_status.iter().take(s).copied());
    }
    let cls = pred
        .cls
        .clone()
        .gather(1, from_i64(cls_index, [b, modes], &device));
    let cls = (sigmoid_focal(cls, from_f32(onehot, [b, modes], &device))
        * from_f32(weight, [b, 1], &device))
    .sum()
        * (w.plan_cls_weight / (samples * modes as f64));
    let reg = pred
        .reg
        .clone()
        .reshape([b, k, t * 2])
        .gather(1, from_i64(best, [b, 1, 1], &device).expand([b, 1, t * 2]))
        .reshape([b, t * 2]);
    let reg = ((reg - from_f32(gt, [b, t * 2], &device)).abs()
        * from_f32(mask, [b, t * 2], &device))
    .sum()
        * (w.plan_reg_weight / (samples * (t * 2) as f64));
    let status = (pred.status.clone() - from_f32(status, [b, s], &device))
        .abs()
        .sum()
        * (w.plan_status_weight / (samples * s as f64));
    PlanningLoss { cls, reg, status }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loss::focal::sigmoid_host;

    /// One slot, 2 commands × 2 modes, 2 steps, GT command 1; candidates (offsets): 0, 1 far
    /// away, 2 = (0,1),(0,1), 3 = (3,0),(3,0); `anchors` (cumulative) when residual.
    fn fixture(anchors: Option<Vec<f32>>) -> (PlanHeadOutput, EgoTarget) {
        let device = Device::flex();
        let reg = vec![
            9.0, 9.0, 9.0, 9.0, //
            -9.0, 9.0, -9.0, 9.0, //
            0.0, 1.0, 0.0, 1.0, //
            3.0, 0.0, 3.0, 0.0,
        ];
        let pred = PlanHeadOutput {
            cls: from_f32(vec![0.0, 0.0, 1.0, -1.0], [1, 4], &device),
            reg: from_f32(reg, [1, 4, 2, 2], &device),
            status: from_f32(vec![0.5; 10], [1, 10], &device),
            anchor_positions: anchors,
        };
        let target = EgoTarget {
            offsets: vec![[0.0, 1.5], [0.0, 7.0]],
            mask: vec![true, false],
            command: 1,
            ego_status: vec![1.0; 10],
        };
        (pred, target)
    }

    /// Mode 0 of command 1 (candidate 2) is the positive. Every term against hand computation,
    /// normalised by a global batch of 4.
    #[test]
    fn hand_computed_terms() {
        let w = PlannerLossSection::default();
        let (pred, target) = fixture(None);
        let out = planning_loss(&pred, &[target], 2, 4.0, &w);
        let focal = |x: f64, t: f64| {
            let p = sigmoid_host(x);
            let (ce, pt, al) = if t == 1.0 {
                (-p.ln(), 1.0 - p, 0.25)
            } else {
                (-(1.0 - p).ln(), p, 0.75)
            };
            ce * al * pt * pt
        };
        let expect_cls = 0.5 * (focal(1.0, 1.0) + focal(-1.0, 0.0)) / (4.0 * 2.0);
        assert!((to_f32(out.cls)[0] as f64 - expect_cls).abs() < 1e-7);
        // offsets (0,1) vs (0,1.5) at step 0, step 1 masked: 0.5 / (4 · 4)
        assert!((to_f32(out.reg)[0] - 0.5 / 16.0).abs() < 1e-7);
        assert!((to_f32(out.status)[0] - 10.0 * 0.5 / 40.0).abs() < 1e-7);
    }

    /// With residual anchoring the positive is the mode whose *anchor* is nearest the GT, even
    /// when another mode's prediction is nearer.
    #[test]
    fn anchored_positive_follows_the_anchor() {
        let w = PlannerLossSection::default();
        // cumulative anchors: candidate 2 far to the left, candidate 3 on the GT
        let anchors = vec![
            0.0, 0.0, 0.0, 0.0, //
            0.0, 0.0, 0.0, 0.0, //
            -20.0, 0.0, -40.0, 0.0, //
            0.0, 1.5, 0.0, 3.0,
        ];
        let (pred, target) = fixture(Some(anchors));
        let out = planning_loss(&pred, &[target], 2, 4.0, &w);
        // positive = candidate 3: offsets (3,0) vs (0,1.5) at step 0 → (3 + 1.5) / 16
        assert!((to_f32(out.reg)[0] - 4.5 / 16.0).abs() < 1e-7);
    }
}
