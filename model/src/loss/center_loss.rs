//! Loss of the auxiliary centre heatmap (`model.center`): CenterNet's penalty-reduced focal loss
//! ([`gaussian_focal`], α 2, γ 4, probabilities clamped to `[1e-4, 1 − 1e-4]`) summed over the
//! cells and classes of a sample's cameras and divided by that sample's GT centres (at least 1);
//! the sum over samples and levels is divided by `levels × samples` of the global batch, as the
//! dense depth loss, so a data-parallel run's loss equals that of one large batch.
//!
//! Dimension legend: B batch, N cameras, C = 10 classes, H_l × W_l level size.

use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use super::focal::gaussian_focal;
use crate::error::InputError;
use crate::host::from_f32;
use crate::targets::CenterTargets;

/// The weighted heatmap loss `[1]`; zero without predictions.
///
/// # Shapes
/// - pred `l`: logits `[B·N, C, H_l, W_l]`
/// - targets: B entries, each level `[N·C·H_l·W_l]`
///
/// # Errors
/// [`InputError::Shape`] when a slot's targets do not have the predicted levels' sizes.
pub fn center_loss(
    pred: &[Tensor<4>],
    targets: &[CenterTargets],
    samples: f64,
    weight: f64,
) -> Result<Tensor<1>, InputError> {
    let device = match pred.first() {
        Some(p) => p.device(),
        None => return Ok(Tensor::zeros([1], &Device::flex())),
    };
    let b = targets.len();
    let levels = pred.len();
    let mut total = Tensor::<1>::zeros([1], &device);
    for (l, p) in pred.iter().enumerate() {
        let [bn, c, h, w] = p.dims();
        if b == 0 || bn % b != 0 {
            return Err(InputError::Shape {
                what: "center targets",
                expected: format!("a divisor of {bn} slots × cameras"),
                got: b.to_string(),
            });
        }
        let n = bn / b;
        let cells = n * c * h * w;
        let mut gt = Vec::with_capacity(b * cells);
        let mut scale = Vec::with_capacity(bn);
        for (slot, t) in targets.iter().enumerate() {
            let Some(level) = t.levels.get(l).filter(|v| v.len() == cells) else {
                return Err(InputError::Shape {
                    what: "center targets",
                    expected: format!("slot {slot}: {levels} levels, level {l} of {n}×{c}×{h}×{w}"),
                    got: format!(
                        "{} levels, level {l} of {} values",
                        t.levels.len(),
                        t.levels.get(l).map_or(0, Vec::len)
                    ),
                });
            };
            gt.extend_from_slice(level);
            let per_slot = 1.0 / t.centres.get(l).copied().unwrap_or(0).max(1) as f32;
            scale.extend(std::iter::repeat_n(per_slot, n));
        }
        let gt = from_f32(gt, [bn, c, h, w], &device);
        let scale = from_f32(scale, [bn, 1, 1, 1], &device);
        let prob = sigmoid(p.clone()).clamp(1e-4, 1.0 - 1e-4);
        total = total + (gaussian_focal(prob, gt) * scale).sum();
    }
    Ok(total * (weight / (levels as f64 * samples.max(1.0))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;

    fn targets(peak_at: usize, cells: usize) -> CenterTargets {
        let mut level = vec![0.0; cells];
        level[peak_at] = 1.0;
        CenterTargets {
            levels: vec![level],
            centres: vec![1],
        }
    }

    #[test]
    fn a_confident_correct_map_costs_less_than_the_prior_and_a_wrong_one_more() {
        let device = Device::flex();
        // one slot, one camera, 10 classes, 2×2 cells; the GT centre is class 0, cell 0
        let cells = 10 * 4;
        let t = [targets(0, cells)];
        let logits = |v: Vec<f32>| vec![from_f32(v, [1, 10, 2, 2], &device)];
        let loss = |v: Vec<f32>| to_f32(center_loss(&logits(v), &t, 1.0, 1.0).unwrap())[0];
        let prior = loss(vec![-2.197; cells]);
        let mut right = vec![-6.0; cells];
        right[0] = 6.0;
        let mut wrong = vec![-6.0; cells];
        wrong[5] = 6.0;
        let (right, wrong) = (loss(right), loss(wrong));
        assert!(
            right < 0.05 && right < prior && prior < wrong,
            "{right} {prior} {wrong}"
        );
        // the weight scales and the global batch divides
        let scaled = to_f32(center_loss(&logits(vec![-2.197; cells]), &t, 2.0, 3.0).unwrap())[0];
        assert!((scaled - prior * 1.5).abs() < 1e-5, "{scaled} vs {prior}");
    }

    #[test]
    fn targets_of_the_wrong_size_are_named() {
        let device = Device::flex();
        let pred = vec![Tensor::<4>::zeros([2, 10, 2, 2], &device)];
        let err = center_loss(&pred, &[targets(0, 7)], 1.0, 1.0).unwrap_err();
        assert!(err.to_string().contains("center targets"), "{err}");
    }
}
