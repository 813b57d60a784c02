//! Map loss of one decoder layer (spec §5.2): polylines normalised by the ROI to [0, 1], Hungarian
//! matching with `focal cost + 10 · min over GT permutations of smooth-L1(β 0.01) / M`, then focal
//! classification and the gated smooth-L1 line loss against the permutation chosen by the match.
//!
//! GT permutations: open lines in both directions; closed rings (first point = last point) every
//! cyclic shift of the M − 1 distinct points in both directions, 2(M − 1) in all.
//!
//! Dimension legend: B batch, A anchors, M points, C = 3 classes, E matched-and-gated predictions.

use burn::prelude::*;

use super::focal::{focal_cost, sigmoid_focal, sigmoid_host, smooth_l1, smooth_l1_host};
use super::hungarian::assign_min_cost;
use crate::config::LossSection;
use crate::head::PolylinePrediction;
use crate::host::{from_f32, from_i64, to_f32};
use crate::targets::MapTargets;

/// β of the line smooth-L1.
pub const LINE_BETA: f64 = 0.01;

/// The two loss terms of one layer and its assignment.
#[derive(Debug, Clone)]
pub struct MapLayerLoss {
    /// Focal classification, weighted.
    pub cls: Tensor<1>,
    /// Smooth-L1 line loss, weighted.
    pub line: Tensor<1>,
    /// Per slot `(prediction, gt, permutation)` triples.
    pub matches: Vec<Vec<(usize, usize, usize)>>,
}

/// Normalises a point by the ROI `[x extent, y extent]`: `((x + X/2)/X, (y + Y/2)/Y)`.
pub fn normalise(p: [f32; 2], roi: [f64; 2]) -> [f64; 2] {
    [
        (p[0] as f64 + roi[0] / 2.0) / roi[0],
        (p[1] as f64 + roi[1] / 2.0) / roi[1],
    ]
}

/// All orderings of a GT polyline that describe the same shape.
pub fn permutations(points: &[[f64; 2]], closed: bool) -> Vec<Vec<[f64; 2]>> {
    let m = points.len();
    let mut out = Vec::new();
    if closed && m >= 3 {
        let ring = &points[..m - 1];
        for dir in 0..2 {
            for shift in 0..m - 1 {
                let mut p: Vec<[f64; 2]> = (0..m - 1)
                    .map(|k| {
                        let i = if dir == 0 {
                            (shift + k) % (m - 1)
                        } else {
                            (shift + m - 1 - k) % (m - 1)
                        };
                        ring[i]
                    })
                    .collect();
                p.push(p[0]);
                out.push(p);
            }
        }
    } else {
        out.push(points.to_vec());
        out.push(points.iter().rev().copied().collect());
    }
    out
}

/// Smooth-L1 (β 0.01) between a predicted and a GT polyline, summed over 2M values, divided by M.
pub fn line_cost(pred: &[f64], gt: &[[f64; 2]]) -> f64 {
    let m = gt.len();
    gt.iter()
        .enumerate()
        .map(|(k, g)| {
            smooth_l1_host(pred[2 * k] - g[0], LINE_BETA)
                + smooth_l1_host(pred[2 * k + 1] - g[1], LINE_BETA)
        })
        .sum::<f64>()
        / m as f64
}

/// The map loss of one decoder layer.
///
/// # Shapes
/// - pred: `cls [B, A, 3]`, `points [B, A, 2M]` (m)
/// - targets: B entries, polylines of M points
/// - output: scalars `[1]`
pub fn map_layer_loss(
    pred: &PolylinePrediction,
    targets: &[MapTargets],
    num_pos: f64,
    roi: [f64; 2],
    w: &LossSection,
) -> MapLayerLoss {
    let [b, a, c] = pred.cls.dims();
    let [_, _, s] = pred.points.dims();
    let m = s / 2;
    let device = pred.cls.device();
    let cls = to_f32(pred.cls.clone().detach());
    let pts = to_f32(pred.points.clone().detach());
    let num_pos = num_pos.max(1.0);
    let mut onehot = vec![0.0f32; b * a * c];
    let mut matches = Vec::with_capacity(b);
    let mut rows = Vec::new();
    let mut line_targets = Vec::new();
    for (si, t) in targets.iter().enumerate().take(b) {
        let perms: Vec<Vec<Vec<[f64; 2]>>> = t
            .polylines
            .iter()
            .zip(&t.closed)
            .map(|(pl, closed)| {
                permutations(
                    &pl.iter().map(|p| normalise(*p, roi)).collect::<Vec<_>>(),
                    *closed,
                )
            })
            .collect();
        let g = t.labels.len();
        let mut cost = Vec::with_capacity(a * g);
        let mut best_perm = Vec::with_capacity(a * g);
        for i in 0..a {
            let row = si * a + i;
            let pred_n: Vec<f64> = (0..m)
                .flat_map(|k| normalise([pts[row * s + 2 * k], pts[row * s + 2 * k + 1]], roi))
                .collect();
            for j in 0..g {
                let p = sigmoid_host(cls[row * c + t.labels[j]] as f64);
                let (bp, bc) = perms[j]
                    .iter()
                    .enumerate()
                    .map(|(k, perm)| (k, line_cost(&pred_n, perm)))
                    .fold(
                        (0, f64::INFINITY),
                        |best, x| if x.1 < best.1 { x } else { best },
                    );
                cost.push(w.map_cls_weight * focal_cost(p) + w.map_line_weight * bc);
                best_perm.push(bp);
            }
        }
        let pairs = assign_min_cost(&cost, a, g);
        let mut slot_matches = Vec::with_capacity(pairs.len());
        for (i, j) in pairs {
            let row = si * a + i;
            let perm = best_perm[i * g + j];
            slot_matches.push((i, j, perm));
            onehot[row * c + t.labels[j]] = 1.0;
            let max_prob = cls[row * c..(row + 1) * c]
                .iter()
                .map(|x| sigmoid_host(*x as f64))
                .fold(0.0, f64::max);
            if max_prob <= w.cls_threshold_to_reg {
                continue;
            }
            rows.push(row as i64);
            line_targets.extend(
                perms[j][perm]
                    .iter()
                    .flat_map(|p| [p[0] as f32, p[1] as f32]),
            );
        }
        matches.push(slot_matches);
    }
    let cls_loss = sigmoid_focal(
        pred.cls.clone().reshape([b * a, c]),
        from_f32(onehot, [b * a, c], &device),
    )
    .sum()
        * (w.map_cls_weight / num_pos);
    let n = rows.len();
    let line = if n == 0 {
        Tensor::<1>::zeros([1], &device)
    } else {
        let idx = from_i64(rows, [n], &device);
        let sel = pred
            .points
            .clone()
            .reshape([b * a, s])
            .select(0, idx)
            .reshape([n, m, 2]);
        let offset = from_f32(
            vec![(roi[0] / 2.0) as f32, (roi[1] / 2.0) as f32],
            [1, 1, 2],
            &device,
        );
        let scale = from_f32(vec![roi[0] as f32, roi[1] as f32], [1, 1, 2], &device);
        let normed = (sel + offset) / scale;
        let target = from_f32(line_targets, [n, m, 2], &device);
        smooth_l1(normed - target, LINE_BETA).sum() * (w.map_line_weight / (num_pos * m as f64))
    };
    MapLayerLoss {
        cls: cls_loss,
        line,
        matches,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permutation_counts() {
        let open: Vec<[f64; 2]> = (0..5).map(|i| [i as f64, 0.0]).collect();
        let p = permutations(&open, false);
        assert_eq!(p.len(), 2);
        assert_eq!(p[1][0], [4.0, 0.0]);
        let mut ring: Vec<[f64; 2]> = vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        ring.push(ring[0]);
        let p = permutations(&ring, true);
        assert_eq!(p.len(), 8);
        for perm in &p {
            assert_eq!(perm.len(), 5);
            assert_eq!(perm[0], perm[4]);
        }
        assert!(p.contains(&vec![
            [1.0, 1.0],
            [1.0, 0.0],
            [0.0, 0.0],
            [0.0, 1.0],
            [1.0, 1.0]
        ]));
    }

    /// A prediction equal to the reversed GT line costs nothing in the line term and is matched
    /// with the reversed permutation; the line loss is the hand-computed smooth-L1.
    #[test]
    fn permutation_minimum_and_line_loss() {
        let device = Device::flex();
        let w = LossSection::default();
        let roi = [30.0, 60.0];
        let gt: Vec<[f32; 2]> = vec![[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]];
        // prediction = reversed GT, with the middle point off by 0.3 m in x (0.01 normalised)
        let pts = vec![6.0f32, 0.0, 3.3, 0.0, 0.0, 0.0];
        let p = PolylinePrediction {
            points: from_f32(pts.clone(), [1, 1, 6], &device),
            cls: from_f32(vec![0.0, 2.0, 0.0], [1, 1, 3], &device),
        };
        let t = MapTargets {
            polylines: vec![gt.clone()],
            labels: vec![1],
            closed: vec![false],
        };
        let out = map_layer_loss(&p, std::slice::from_ref(&t), 1.0, roi, &w);
        assert_eq!(out.matches, vec![vec![(0, 0, 1)]]);
        // smooth-L1(0.01, β = 0.01) = 0.01 − 0.005 = 0.005; / (num_pos · M = 3) · 10
        let expect = 0.005 / 3.0 * 10.0;
        let line = to_f32(out.line)[0] as f64;
        assert!((line - expect).abs() < 1e-5, "{line}");
        // the forward direction would have cost far more
        let pred_n: Vec<f64> = pts
            .chunks(2)
            .flat_map(|q| normalise([q[0], q[1]], roi))
            .collect();
        let gt_n: Vec<[f64; 2]> = gt.iter().map(|q| normalise(*q, roi)).collect();
        assert!(
            line_cost(&pred_n, &gt_n) > 10.0 * line_cost(&pred_n, &permutations(&gt_n, false)[1])
        );
    }
}
