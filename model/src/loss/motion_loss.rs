//! Motion loss (spec §5.4): targets from the last detection layer's Hungarian assignment; the
//! positive mode of a matched agent is the one with the smallest masked ADE of cumulative
//! positions; focal classification over the modes and L1 on the positive mode's cumulative
//! positions (step-masked), both summed and divided by the number of matched agents.
//!
//! Dimension legend: B batch, A agents, M modes, Tm steps, E matched agents.

use burn::prelude::*;

use super::focal::sigmoid_focal;
use crate::host::{from_f32, from_i64, to_f32};
use crate::motion::MotionPrediction;
use crate::planner::PlannerLossSection;
use crate::stage_two_targets::AgentFutures;

/// The two motion terms.
#[derive(Debug, Clone)]
pub struct MotionLoss {
    /// Focal classification, weighted, `[1]`.
    pub cls: Tensor<1>,
    /// L1 regression, weighted, `[1]`.
    pub reg: Tensor<1>,
}

/// Index of the mode whose cumulative positions are closest to `target` (mean over steps of
/// the masked L2 distances); ties keep the lower index. `pred_offsets` are per-step offsets
/// `[modes, steps, 2]`.
pub fn best_mode(
    pred_offsets: &[f32],
    modes: usize,
    steps: usize,
    target_cum: &[[f32; 2]],
    mask: &[bool],
) -> usize {
    let mut positions = Vec::with_capacity(pred_offsets.len());
    for mode in pred_offsets.chunks_exact(steps * 2) {
        let mut p = [0.0f32; 2];
        for o in mode.chunks_exact(2) {
            p[0] += o[0];
            p[1] += o[1];
            positions.extend_from_slice(&p);
        }
    }
    best_mode_of_positions(&positions, modes, steps, target_cum, mask)
}

/// [`best_mode`] over cumulative positions `[modes, steps, 2]` (e.g. fixed anchors).
pub fn best_mode_of_positions(
    positions: &[f32],
    modes: usize,
    steps: usize,
    target_cum: &[[f32; 2]],
    mask: &[bool],
) -> usize {
    let mut best = (0usize, f64::INFINITY);
    for m in 0..modes {
        let mut sum = 0.0;
        for t in 0..steps {
            let o = (m * steps + t) * 2;
            if mask[t] {
                sum += (positions[o] as f64 - target_cum[t][0] as f64)
                    .hypot(positions[o + 1] as f64 - target_cum[t][1] as f64);
            }
        }
        let ade = sum / steps as f64;
        if ade < best.1 {
            best = (m, ade);
        }
    }
    best.0
}

/// Cumulative positions of per-step offsets.
pub fn cumsum(offsets: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut p = [0.0f32; 2];
    offsets
        .iter()
        .map(|o| {
            p[0] += o[0];
            p[1] += o[1];
            p
        })
        .collect()
}

/// The motion loss of a batch. `num_pos` is the (global) number of matched agents.
///
/// # Shapes
/// - pred: `cls [B, A, M]`, `reg [B, A, M, Tm, 2]`
/// - matches, agents: B entries
pub fn motion_loss(
    pred: &MotionPrediction,
    matches: &[Vec<(usize, usize)>],
    agents: &[AgentFutures],
    num_pos: f64,
    w: &PlannerLossSection,
) -> MotionLoss {
    let [b, a, m, tm, _] = pred.reg.dims();
    let device = pred.reg.device();
    let num_pos = num_pos.max(1.0);
    let reg_host = to_f32(pred.reg.clone().detach());
    let mut rows = Vec::new();
    let mut onehot = Vec::new();
    let mut modes = Vec::new();
    let mut targets = Vec::new();
    let mut masks = Vec::new();
    for (slot, pairs) in matches.iter().enumerate().take(b) {
        let Some(fut) = agents.get(slot) else {
            continue;
        };
        for &(i, j) in pairs {
            let (Some(off), Some(mask)) = (fut.offsets.get(j), fut.masks.get(j)) else {
                continue;
            };
            let mut off = off.clone();
            let mut mask = mask.clone();
            off.resize(tm, [0.0; 2]);
            mask.resize(tm, false);
            off.truncate(tm);
            mask.truncate(tm);
            if !mask.iter().any(|v| *v) {
                continue;
            }
            let cum = cumsum(&off);
            let row = slot * a + i;
            let mode = best_mode(
                &reg_host[row * m * tm * 2..(row + 1) * m * tm * 2],
                m,
                tm,
                &cum,
                &mask,
            );
            rows.push(row as i64);
            onehot.extend((0..m).map(|k| f32::from(u8::from(k == mode))));
            modes.push(mode as i64);
            targets.extend(cum.iter().flatten().copied());
            masks.extend(mask.iter().flat_map(|v| [f32::from(u8::from(*v)); 2]));
        }
    }
    let e = rows.len();
    if e == 0 {
        let z = || Tensor::<1>::zeros([1], &device);
        return MotionLoss { cls: z(), reg: z() };
    }
    let idx = from_i64(rows, [e], &device);
    let cls = pred.cls.clone().reshape([b * a, m]).select(0, idx.clone());
    let cls_loss = sigmoid_focal(cls, from_f32(onehot, [e, m], &device)).sum()
        * (w.motion_cls_weight / num_pos);
    let reg = pred
        .reg
        .clone()
        .reshape([b * a, m, tm * 2])
        .select(0, idx)
        .gather(
            1,
            from_i64(modes, [e, 1, 1], &device).expand([e, 1, tm * 2]),
        )
        .reshape([e, tm, 2])
        .cumsum(1);
    let diff =
        (reg - from_f32(targets, [e, tm, 2], &device)).abs() * from_f32(masks, [e, tm, 2], &device);
    MotionLoss {
        cls: cls_loss,
        reg: diff.sum() * (w.motion_reg_weight / num_pos),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::loss::focal::sigmoid_host;

    /// One slot, two agents, 2 modes × 2 steps; agent 1 is matched to GT 0 whose second step is
    /// invalid. Mode 1 is closer; both terms are checked by hand.
    #[test]
    fn hand_computed_terms() {
        let device = Device::flex();
        let w = PlannerLossSection::default();
        // reg [1, 2, 2, 2, 2]: agent 1 mode 0 offsets (0,0),(0,0); mode 1 (1,1),(5,5)
        let mut reg = vec![0.0f32; 16];
        reg[8 + 4..8 + 8].copy_from_slice(&[1.0, 1.0, 5.0, 5.0]);
        let cls = vec![0.0f32, 0.0, 0.5, -0.5];
        let pred = MotionPrediction {
            cls: from_f32(cls, [1, 2, 2], &device),
            reg: from_f32(reg, [1, 2, 2, 2, 2], &device),
        };
        let agents = AgentFutures {
            offsets: vec![vec![[1.5, 1.0], [9.0, 9.0]]],
            masks: vec![vec![true, false]],
        };
        let out = motion_loss(&pred, &[vec![(1, 0)]], &[agents], 2.0, &w);
        // mode 1: |(1,1) − (1.5,1)| = 0.5 at step 0 (step 1 masked) → positive
        let focal = |x: f64, t: f64| {
            let p = sigmoid_host(x);
            let (ce, pt, al) = if t == 1.0 {
                (-p.ln(), 1.0 - p, 0.25)
            } else {
                (-(1.0 - p).ln(), p, 0.75)
            };
            ce * al * pt * pt
        };
        let expect_cls = 0.2 / 2.0 * (focal(0.5, 0.0) + focal(-0.5, 1.0));
        assert!((to_f32(out.cls)[0] as f64 - expect_cls).abs() < 1e-6);
        // reg: cumulative (1,1) vs (1.5,1) at step 0 only: 0.5 → 0.2 · 0.5 / 2
        assert!((to_f32(out.reg)[0] - 0.05).abs() < 1e-6);
    }

    #[test]
    fn best_mode_uses_the_mask() {
        let pred = [0.0, 0.0, 10.0, 0.0, 1.0, 0.0, 1.0, 0.0];
        let target = [[1.0, 0.0], [11.0, 0.0]];
        assert_eq!(best_mode(&pred, 2, 2, &target, &[true, true]), 0);
        assert_eq!(best_mode(&pred, 2, 2, &target, &[true, false]), 1);
    }
}
