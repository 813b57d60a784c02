//! Detection loss of one decoder layer (spec §5.1): Hungarian matching with
//! `2·focal cost + 0.25·weighted L1`, then focal classification, gated L1 box loss, centerness BCE
//! and yawness Gaussian focal, each averaged by the number of positives.
//!
//! Dimension legend: B batch, A anchors, C = 10 classes, E matched-and-gated predictions.

use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::focal::{bce_with_logits, focal_cost, gaussian_focal, sigmoid_focal, sigmoid_host};
use super::hungarian::assign_min_cost;
use crate::config::{BOX_STATE_DIMS, BOX_TARGET_DIMS, LossSection, NUM_DET_CLASSES};
use crate::head::BoxPrediction;
use crate::host::{from_f32, from_i64, to_f32};
use crate::targets::DetTargets;

/// Label id of `barrier` (its yaw may be predicted reversed).
pub const BARRIER: usize = 5;
/// Label id of `traffic_cone` (no yaw supervision).
pub const TRAFFIC_CONE: usize = 9;
/// Per-dimension weights of the L1 matching cost.
pub const MATCH_REG_WEIGHTS: [f64; BOX_TARGET_DIMS] =
    [2.0, 2.0, 2.0, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0];
/// Per-dimension weights of the L1 box loss.
pub const LOSS_REG_WEIGHTS: [f32; BOX_TARGET_DIMS] =
    [2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
/// Per-box weights of traffic cones (replacing 1 for every other class).
pub const CONE_WEIGHTS: [f32; BOX_TARGET_DIMS] = [2.0, 2.0, 2.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0];

/// The four loss terms of one layer and its assignment.
#[derive(Debug, Clone)]
pub struct DetLayerLoss {
    /// Focal classification, weighted.
    pub cls: Tensor<1>,
    /// L1 box, weighted.
    pub bbox: Tensor<1>,
    /// Centerness BCE, weighted.
    pub cns: Tensor<1>,
    /// Yawness Gaussian focal, weighted.
    pub yns: Tensor<1>,
    /// Per slot `(prediction, gt)` pairs.
    pub matches: Vec<Vec<(usize, usize)>>,
}

/// Per-box target weights: 1, or [`CONE_WEIGHTS`] for traffic cones.
fn gt_weights(label: usize) -> [f32; BOX_TARGET_DIMS] {
    if label == TRAFFIC_CONE {
        CONE_WEIGHTS
    } else {
        [1.0; BOX_TARGET_DIMS]
    }
}

/// Matching cost matrix `[A, M]` of one slot (host).
pub fn det_cost(
    cls: &[f32],
    boxes: &[f32],
    anchors: usize,
    t: &DetTargets,
    w: &LossSection,
) -> Vec<f64> {
    let m = t.labels.len();
    let mut cost = Vec::with_capacity(anchors * m);
    for i in 0..anchors {
        let pb = &boxes[i * BOX_STATE_DIMS..i * BOX_STATE_DIMS + BOX_TARGET_DIMS];
        for j in 0..m {
            let label = t.labels[j];
            let p = sigmoid_host(cls[i * NUM_DET_CLASSES + label] as f64);
            let gw = gt_weights(label);
            let l1: f64 = (0..BOX_TARGET_DIMS)
                .map(|d| {
                    (pb[d] as f64 - t.boxes[j][d] as f64).abs()
                        * gw[d] as f64
                        * MATCH_REG_WEIGHTS[d]
                })
                .sum();
            cost.push(w.det_cls_weight * focal_cost(p) + w.det_box_weight * l1);
        }
    }
    cost
}

/// The detection loss of one decoder layer.
///
/// # Shapes
/// - pred: `cls [B, A, 10]`, `boxes [B, A, 11]`, `quality [B, A, 2]`
/// - targets: B entries
/// - output: scalars `[1]`
pub fn det_layer_loss(
    pred: &BoxPrediction,
    targets: &[DetTargets],
    num_pos: f64,
    w: &LossSection,
) -> DetLayerLoss {
    let [b, a, c] = pred.cls.dims();
    let device = pred.cls.device();
    let cls = to_f32(pred.cls.clone().detach());
    let boxes = to_f32(pred.boxes.clone().detach());
    let num_pos = num_pos.max(1.0);
    let mut onehot = vec![0.0f32; b * a * c];
    let mut matches = Vec::with_capacity(b);
    let mut rows = Vec::new();
    let mut reg_targets = Vec::new();
    let mut reg_weights = Vec::new();
    let mut cns_targets = Vec::new();
    let mut yns_targets = Vec::new();
    for (s, t) in targets.iter().enumerate().take(b) {
        let cls_s = &cls[s * a * c..(s + 1) * a * c];
        let box_s = &boxes[s * a * BOX_STATE_DIMS..(s + 1) * a * BOX_STATE_DIMS];
        let pairs = assign_min_cost(&det_cost(cls_s, box_s, a, t, w), a, t.labels.len());
        for &(i, j) in &pairs {
            let label = t.labels[j];
            onehot[(s * a + i) * c + label] = 1.0;
            let max_prob = cls_s[i * c..(i + 1) * c]
                .iter()
                .map(|x| sigmoid_host(*x as f64))
                .fold(0.0, f64::max);
            if max_prob <= w.cls_threshold_to_reg {
                continue;
            }
            let pb = &box_s[i * BOX_STATE_DIMS..(i + 1) * BOX_STATE_DIMS];
            let mut target = t.boxes[j];
            let cos_sim = |tg: &[f32; BOX_TARGET_DIMS]| {
                let (ps, pc, ts, tc) = (pb[6] as f64, pb[7] as f64, tg[6] as f64, tg[7] as f64);
                (ps * ts + pc * tc)
                    / ((ps * ps + pc * pc).sqrt() * (ts * ts + tc * tc).sqrt()).max(1e-8)
            };
            if label == BARRIER && cos_sim(&target) < 0.0 {
                target[6] = -target[6];
                target[7] = -target[7];
            }
            let dist = ((0..3)
                .map(|d| (target[d] as f64 - pb[d] as f64).powi(2))
                .sum::<f64>())
            .sqrt();
            cns_targets.push((-dist).exp() as f32);
            yns_targets.push(f32::from(u8::from(cos_sim(&target) > 0.0)));
            let gw = gt_weights(label);
            reg_weights.extend((0..BOX_TARGET_DIMS).map(|d| gw[d] * LOSS_REG_WEIGHTS[d]));
            reg_targets.extend_from_slice(&target);
            rows.push((s * a + i) as i64);
        }
        matches.push(pairs);
    }
    let cls_loss = sigmoid_focal(
        pred.cls.clone().reshape([b * a, c]),
        from_f32(onehot, [b * a, c], &device),
    )
    .sum()
        * (w.det_cls_weight / num_pos);
    let n = rows.len();
    let (bbox, cns, yns) = if n == 0 {
        let z = || Tensor::<1>::zeros([1], &device);
        (z(), z(), z())
    } else {
        let idx = from_i64(rows, [n], &device);
        let pb = pred
            .boxes
            .clone()
            .reshape([b * a, BOX_STATE_DIMS])
            .select(0, idx.clone())
            .slice([0..n, 0..BOX_TARGET_DIMS]);
        let tgt = from_f32(reg_targets, [n, BOX_TARGET_DIMS], &device);
        let wts = from_f32(reg_weights, [n, BOX_TARGET_DIMS], &device);
        let bbox = ((pb - tgt).abs() * wts).sum() * (w.det_box_weight / num_pos);
        let q = pred.quality.clone().reshape([b * a, 2]).select(0, idx);
        let cns_logit = q.clone().slice([0..n, 0..1]).reshape([n]);
        let yns_logit = q.slice([0..n, 1..2]).reshape([n]);
        let cns = bce_with_logits(cns_logit, from_f32(cns_targets, [n], &device)).sum()
            * (w.det_cns_weight / num_pos);
        let yns = gaussian_focal(sigmoid(yns_logit), from_f32(yns_targets, [n], &device)).sum()
            * (w.det_yns_weight / num_pos);
        (bbox, cns, yns)
    };
    DetLayerLoss {
        cls: cls_loss,
        bbox,
        cns,
        yns,
        matches,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;

    fn pred(
        device: &Device,
        cls: Vec<f32>,
        boxes: Vec<f32>,
        quality: Vec<f32>,
        a: usize,
    ) -> BoxPrediction {
        BoxPrediction {
            cls: from_f32(cls, [1, a, NUM_DET_CLASSES], device),
            boxes: from_f32(boxes, [1, a, BOX_STATE_DIMS], device),
            quality: from_f32(quality, [1, a, 2], device),
        }
    }

    /// Two predictions, one car GT. Prediction 1 sits on the GT and is matched; prediction 0 is
    /// background. All four terms are checked against hand computation.
    #[test]
    fn hand_computed_terms() {
        let device = Device::flex();
        let w = LossSection::default();
        let gt = [1.0f32, 2.0, 0.0, 1.5, 0.7, 0.4, 0.0, 1.0, 3.0, 0.0];
        let mut boxes = vec![0.0f32; 22];
        boxes[..11].copy_from_slice(&[20.0, 20.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        boxes[11..22].copy_from_slice(&[1.5, 2.0, 0.0, 1.5, 0.7, 0.4, 0.6, 0.8, 2.0, 0.0, 5.0]);
        let mut cls = vec![-5.0f32; 20];
        cls[10] = 0.0; // prediction 1: p(car) = 0.5
        let quality = vec![0.0, 0.0, 0.3, -0.2];
        let p = pred(&device, cls.clone(), boxes.clone(), quality, 2);
        let t = DetTargets {
            boxes: vec![gt],
            labels: vec![0],
            instance_tokens: vec!["a".into()],
        };
        let out = det_layer_loss(&p, std::slice::from_ref(&t), 1.0, &w);
        assert_eq!(out.matches, vec![vec![(1, 0)]]);

        // cls: focal over all 20 logits; target 1 only at (1, car)
        let focal = |x: f64, t: f64| {
            let p = sigmoid_host(x);
            let ce = if t == 1.0 { -p.ln() } else { -(1.0 - p).ln() };
            let (pt, a) = if t == 1.0 { (1.0 - p, 0.25) } else { (p, 0.75) };
            ce * a * pt * pt
        };
        let expect_cls: f64 = cls
            .iter()
            .enumerate()
            .map(|(k, x)| focal(*x as f64, f64::from(u8::from(k == 10))))
            .sum::<f64>()
            * 2.0;
        assert!((to_f32(out.cls)[0] as f64 - expect_cls).abs() < 1e-5);

        // box: 0.25 · Σ |Δ| · [2,2,2,1,1,1,1,1,1,1]: Δx 0.5·2 + Δsin 0.6 + Δcos 0.2 + Δvx 1.0
        let expect_box = 0.25 * (1.0 + 0.6 + 0.2 + 1.0);
        assert!((to_f32(out.bbox)[0] as f64 - expect_box).abs() < 1e-5);

        // cns: BCE(0.3, exp(−0.5)); yns: Gaussian focal(σ(−0.2), 1) since cos-sim > 0
        let tc = (-0.5f64).exp();
        let expect_cns = 0.3f64.max(0.0) - 0.3 * tc + (-(0.3f64.abs())).exp().ln_1p();
        assert!((to_f32(out.cns)[0] as f64 - expect_cns).abs() < 1e-5);
        let py = sigmoid_host(-0.2);
        let expect_yns = -(py + 1e-12).ln() * (1.0 - py).powi(2);
        assert!((to_f32(out.yns)[0] as f64 - expect_yns).abs() < 1e-5);
    }

    /// The 0.05 gate: a matched prediction with low class confidence gets classification loss but
    /// no box/quality loss; num_pos still counts it.
    #[test]
    fn low_confidence_match_is_not_regressed() {
        let device = Device::flex();
        let w = LossSection::default();
        let gt = [0.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let boxes = vec![3.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
        let cls = vec![-4.0f32; 10]; // σ(−4) = 0.018 < 0.05
        let p = pred(&device, cls, boxes, vec![0.0, 0.0], 1);
        let t = DetTargets {
            boxes: vec![gt],
            labels: vec![0],
            instance_tokens: vec!["a".into()],
        };
        let out = det_layer_loss(&p, &[t], 1.0, &w);
        assert_eq!(out.matches, vec![vec![(0, 0)]]);
        assert_eq!(to_f32(out.bbox)[0], 0.0);
        assert_eq!(to_f32(out.cns)[0], 0.0);
        assert!(to_f32(out.cls)[0] > 0.0);
    }

    /// Barrier targets are flipped when the prediction points the other way; cones get no yaw
    /// weight.
    #[test]
    fn barrier_flip_and_cone_weights() {
        let device = Device::flex();
        let w = LossSection::default();
        let gt = [0.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let boxes = vec![0.0f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0];
        let cls = vec![0.0f32; 10];
        for (label, expect) in [(BARRIER, 0.0), (0, 0.25 * 2.0), (TRAFFIC_CONE, 0.0)] {
            let p = pred(&device, cls.clone(), boxes.clone(), vec![0.0, 0.0], 1);
            let t = DetTargets {
                boxes: vec![gt],
                labels: vec![label],
                instance_tokens: vec!["a".into()],
            };
            let out = det_layer_loss(&p, &[t], 1.0, &w);
            assert!((to_f32(out.bbox)[0] - expect).abs() < 1e-6, "label {label}");
        }
    }

    #[test]
    fn matching_picks_the_cheaper_assignment() {
        let w = LossSection::default();
        let t = DetTargets {
            boxes: vec![
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
                [10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            ],
            labels: vec![0, 1],
            instance_tokens: vec!["a".into(), "b".into()],
        };
        let mut boxes = vec![0.0f32; 33];
        boxes[0] = 9.5; // pred 0 near gt 1
        boxes[11] = 0.2; // pred 1 near gt 0
        boxes[22] = 50.0;
        let cls = vec![0.0f32; 30];
        let cost = det_cost(&cls, &boxes, 3, &t, &w);
        assert_eq!(assign_min_cost(&cost, 3, 2), vec![(0, 1), (1, 0)]);
    }
}
