//! Elementwise classification losses (mmdet semantics) on tensors, and the focal matching cost
//! on the host.
//!
//! Dimension legend: `…` any shape (all inputs of one call share it).

use burn::prelude::*;
use burn::tensor::activation::{relu, sigmoid};

/// Focal loss α.
pub const FOCAL_ALPHA: f64 = 0.25;
/// Focal loss γ.
pub const FOCAL_GAMMA: f64 = 2.0;
/// ε of the matching cost and the Gaussian focal loss.
pub const EPS: f64 = 1e-12;

/// `BCE_with_logits(x, t) = max(x, 0) − x·t + log(1 + e^{−|x|})`, elementwise.
///
/// # Shapes
/// - logits, targets: `[…]` → `[…]`
pub fn bce_with_logits<const D: usize>(logits: Tensor<D>, targets: Tensor<D>) -> Tensor<D> {
    relu(logits.clone()) - logits.clone() * targets + logits.abs().neg().exp().log1p()
}

/// Sigmoid focal loss (α 0.25, γ 2), elementwise: `BCE(x, t) · (α t + (1−α)(1−t)) · p_t^γ` with
/// `p_t = (1−p) t + p (1−t)`.
///
/// # Shapes
/// - logits, targets (0/1): `[…]` → `[…]`
pub fn sigmoid_focal<const D: usize>(logits: Tensor<D>, targets: Tensor<D>) -> Tensor<D> {
    let p = sigmoid(logits.clone());
    let one_minus_t = targets.clone().neg() + 1.0;
    let pt = (p.clone().neg() + 1.0) * targets.clone() + p * one_minus_t.clone();
    let weight = (targets.clone() * FOCAL_ALPHA + one_minus_t * (1.0 - FOCAL_ALPHA))
        * pt.powf_scalar(FOCAL_GAMMA);
    bce_with_logits(logits, targets) * weight
}

/// Gaussian focal loss (α 2, γ 4) on probabilities with binary targets, elementwise:
/// `−log(p+ε)(1−p)^α·t − log(1−p+ε) p^α (1−t)^γ`.
///
/// # Shapes
/// - probs, targets: `[…]` → `[…]`
pub fn gaussian_focal<const D: usize>(probs: Tensor<D>, targets: Tensor<D>) -> Tensor<D> {
    let one_minus_p = probs.clone().neg() + 1.0;
    let pos =
        (probs.clone() + EPS).log().neg() * one_minus_p.clone().powf_scalar(2.0) * targets.clone();
    let neg = (one_minus_p + EPS).log().neg()
        * probs.powf_scalar(2.0)
        * (targets.neg() + 1.0).powf_scalar(4.0);
    pos + neg
}

/// Smooth-L1 with threshold β, elementwise: `0.5 d²/β` for `|d| < β`, else `|d| − β/2`.
///
/// # Shapes
/// - diff: `[…]` → `[…]`
pub fn smooth_l1<const D: usize>(diff: Tensor<D>, beta: f64) -> Tensor<D> {
    let a = diff.abs();
    let quadratic = a.clone().powf_scalar(2.0) * (0.5 / beta);
    let linear = a.clone() - 0.5 * beta;
    linear.mask_where(a.lower_elem(beta), quadratic)
}

/// Host smooth-L1 of one difference.
pub fn smooth_l1_host(d: f64, beta: f64) -> f64 {
    let a = d.abs();
    if a < beta {
        0.5 * a * a / beta
    } else {
        a - 0.5 * beta
    }
}

/// The focal matching cost at the GT class for a probability `p` (mmdet `FocalLossCost`):
/// `−α (1−p)^γ log(p+ε) + (1−α) p^γ log(1−p+ε)`.
pub fn focal_cost(p: f64) -> f64 {
    let pos = -FOCAL_ALPHA * (1.0 - p).powf(FOCAL_GAMMA) * (p + EPS).ln();
    let neg = -(1.0 - FOCAL_ALPHA) * p.powf(FOCAL_GAMMA) * (1.0 - p + EPS).ln();
    pos - neg
}

/// `1 / (1 + e^{−x})`.
pub fn sigmoid_host(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::{from_f32, to_f32};

    #[test]
    fn focal_loss_matches_hand_values() {
        let device = Device::flex();
        let x = [2.0f32, -1.0, 0.5, -3.0];
        let t = [1.0f32, 0.0, 0.0, 1.0];
        let got = to_f32(sigmoid_focal(
            from_f32(x.to_vec(), [4], &device),
            from_f32(t.to_vec(), [4], &device),
        ));
        for i in 0..4 {
            let (x, t) = (x[i] as f64, t[i] as f64);
            let p = sigmoid_host(x);
            let ce = if t == 1.0 {
                -(p.ln())
            } else {
                -((1.0 - p).ln())
            };
            let (pt, a) = if t == 1.0 { (1.0 - p, 0.25) } else { (p, 0.75) };
            let expect = ce * a * pt * pt;
            assert!(
                (got[i] as f64 - expect).abs() < 1e-6,
                "{i}: {} vs {expect}",
                got[i]
            );
        }
        // e.g. x = 2, t = 1: −log σ(2) · 0.25 · (1 − σ(2))² = 0.1269 · 0.25 · 0.01419 = 4.5e-4
        assert!((got[0] - 4.503e-4).abs() < 1e-6);
    }

    #[test]
    fn gaussian_focal_and_smooth_l1_hand_values() {
        let device = Device::flex();
        let g = to_f32(gaussian_focal(
            from_f32(vec![0.8, 0.3], [2], &device),
            from_f32(vec![1.0, 0.0], [2], &device),
        ));
        assert!((g[0] as f64 - (-(0.8f64).ln() * 0.04)).abs() < 1e-6);
        assert!((g[1] as f64 - (-(0.7f64).ln() * 0.09)).abs() < 1e-6);
        let s = to_f32(smooth_l1(
            from_f32(vec![0.005, -0.5, 0.0], [3], &device),
            0.01,
        ));
        assert!((s[0] - 0.00125).abs() < 1e-7);
        assert!((s[1] - 0.495).abs() < 1e-6);
        assert_eq!(s[2], 0.0);
        assert!((smooth_l1_host(-0.5, 0.01) - 0.495).abs() < 1e-12);
    }

    #[test]
    fn focal_cost_prefers_confident_predictions() {
        assert!(focal_cost(0.9) < focal_cost(0.5));
        assert!(focal_cost(0.5) < focal_cost(0.1));
        let p: f64 = 0.3;
        let expect = -0.25 * 0.49 * p.ln() + 0.75 * 0.09 * (0.7f64).ln();
        assert!((focal_cost(p) - expect).abs() < 1e-12);
    }
}
