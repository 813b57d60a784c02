//! Dense depth loss (spec §5.3): L1 between the predicted depth clipped to `[0, max]` and the
//! lidar depth on the cells a point lands in. The reference divides each level's error sum by
//! `valid cells × levels` of the batch; here each sample's level error is divided by that
//! sample's valid cells and the sum over samples by `levels × samples` of the global batch, so
//! the loss of a data-parallel run equals that of one large batch (identical for batch 1).
//!
//! Dimension legend: B batch, N cameras, H_l × W_l level size.

use burn::prelude::*;

use crate::error::InputError;
use crate::host::from_f32;
use crate::targets::DepthTargets;

/// The weighted depth loss `[1]`; zero when no slot has targets.
///
/// # Shapes
/// - pred `l`: `[B·N, 1, H_l, W_l]`
/// - targets: B entries (`None` = no lidar for that slot), each level `[N·H_l·W_l]`
///
/// # Errors
/// [`InputError::Shape`] when a slot's targets do not have the predicted levels' sizes.
pub fn depth_loss(
    pred: &[Tensor<4>],
    targets: &[Option<DepthTargets>],
    samples: f64,
    max_depth: f64,
    weight: f64,
) -> Result<Tensor<1>, InputError> {
    let device = match pred.first() {
        Some(p) => p.device(),
        None => return Ok(Tensor::zeros([1], &Device::flex())),
    };
    let levels = pred.len();
    let b = targets.len();
    let mut total = Tensor::<1>::zeros([1], &device);
    for (l, p) in pred.iter().enumerate() {
        let [bn, _, h, w] = p.dims();
        let n = bn / b.max(1);
        let cells = n * h * w;
        let (mut gt, mut mask) = (vec![0.0f32; b * cells], vec![0.0f32; b * cells]);
        let mut any = false;
        for (slot, t) in targets.iter().enumerate() {
            let Some(t) = t else { continue };
            let Some(level) = t.levels.get(l).filter(|v| v.len() == cells) else {
                return Err(InputError::Shape {
                    what: "depth targets",
                    expected: format!("slot {slot}: {levels} levels, level {l} of {n}×{h}×{w}"),
                    got: format!(
                        "{} levels, level {l} of {} cells",
                        t.levels.len(),
                        t.levels.get(l).map_or(0, Vec::len)
                    ),
                });
            };
            let valid = level.iter().filter(|d| **d > 0.0).count();
            if valid == 0 {
                continue;
            }
            any = true;
            let norm = 1.0 / valid as f32;
            for (c, d) in level.iter().enumerate() {
                if *d > 0.0 {
                    gt[slot * cells + c] = *d;
                    mask[slot * cells + c] = norm;
                }
            }
        }
        if !any {
            continue;
        }
        let p = p.clone().reshape([b, cells]).clamp(0.0, max_depth);
        let err =
            (p - from_f32(gt, [b, cells], &device)).abs() * from_f32(mask, [b, cells], &device);
        total = total + err.sum();
    }
    Ok(total * (weight / (levels as f64 * samples.max(1.0))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;

    #[test]
    fn hand_computed_and_masked() {
        let device = Device::flex();
        // B = 2 slots, N = 1 camera, one 1×2 level; slot 1 has no lidar
        let pred = vec![from_f32(vec![10.0, 70.0, 5.0, 5.0], [2, 1, 1, 2], &device)];
        let targets = vec![
            Some(DepthTargets {
                levels: vec![vec![12.0, 50.0]],
            }),
            None,
        ];
        // slot 0: (|10 − 12| + |60 − 50|) / 2 valid = 6; / (1 level · 2 samples) · 0.2
        let v = to_f32(depth_loss(&pred, &targets, 2.0, 60.0, 0.2).unwrap())[0];
        assert!((v - 6.0 / 2.0 * 0.2).abs() < 1e-6, "{v}");
        // an empty cell (−1) adds nothing
        let targets = vec![
            Some(DepthTargets {
                levels: vec![vec![12.0, -1.0]],
            }),
            None,
        ];
        let v = to_f32(depth_loss(&pred, &targets, 2.0, 60.0, 0.2).unwrap())[0];
        assert!((v - 2.0 / 2.0 * 0.2).abs() < 1e-6, "{v}");
        // no targets at all: zero
        let v = to_f32(depth_loss(&pred, &[None, None], 2.0, 60.0, 0.2).unwrap())[0];
        assert_eq!(v, 0.0);
        // targets of another size are an error naming them
        let bad = vec![
            Some(DepthTargets {
                levels: vec![vec![1.0; 3]],
            }),
            None,
        ];
        let e = depth_loss(&pred, &bad, 2.0, 60.0, 0.2).unwrap_err();
        assert!(e.to_string().contains("depth targets"), "{e}");
    }
}
