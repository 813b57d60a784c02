//! Vectorised-map AP at Chamfer thresholds 0.5 / 1.0 / 1.5 m, as SparseDrive's (StreamMapNet
//! style) `evaluation/map/{vector_eval,AP,distance}.py`, which MomAD inherits.
//!
//! - Every predicted and GT polyline (closed ped-crossing rings included, as stored) is resampled
//!   to 200 points uniformly by arc length (`LineString.interpolate` at `linspace(0, length, 200)`).
//! - Chamfer distance = ½ (mean nearest-neighbour distance pred → GT + GT → pred).
//! - Matching, per sample and class: each prediction is paired only with its **nearest** GT (first
//!   on ties); in descending score order it is a TP when that distance is `≤ threshold`
//!   (inclusive) and that GT is not yet covered, else an FP. This is `instance_match` of
//!   SparseDrive and MapTR's `tpfp` (MapTR compares `−chamfer ≥ −threshold`); neither falls back to
//!   the second-nearest GT.
//! - Per class, all samples' (tp, fp, score) are sorted by descending score,
//!   `recall = cumsum(tp) / max(num_gts, ε)`, `precision = cumsum(tp) / max(cumsum(tp + fp), ε)`
//!   with ε = float32 eps, and AP is mmdet's `'area'` mode: the area under the precision envelope
//!   (precision made non-increasing from the right, recall padded with 0 and 1, precision with 0).
//! - Class AP = mean over the three thresholds; mAP = mean over ped_crossing, divider, boundary.
//!
//! Score ties are ordered stably (sample order, then list order); numpy's default `argsort` is
//! not stable above 16 elements, so the reference's order among tied scores is unspecified.
//! The reference's GT is Douglas–Peucker-simplified (0.2 m) before resampling; that belongs to
//! whoever builds the GT polylines.

use std::fmt;

use momad_dataloader::classes::MapClass;
use momad_dataloader::sample::MapElement;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::metrics_error::MetricsError;
use super::numpy_compat::linspace;

/// Points every polyline is resampled to.
pub const MAP_INTERP_POINTS: usize = 200;
/// Chamfer thresholds (m).
pub const MAP_THRESHOLDS: [f64; 3] = [0.5, 1.0, 1.5];

/// A polyline of a class (GT) in the lidar frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapLine {
    /// Class.
    pub class: MapClass,
    /// Points `[x, y]` (m), at least 2.
    pub points: Vec<[f64; 2]>,
}

impl MapLine {
    /// The GT line of an assembled map element.
    pub fn from_element(e: &MapElement) -> Self {
        Self {
            class: e.class,
            points: e
                .points
                .iter()
                .map(|p| [f64::from(p[0]), f64::from(p[1])])
                .collect(),
        }
    }
}

/// A predicted polyline with its score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapPrediction {
    /// Class.
    pub class: MapClass,
    /// Points `[x, y]` (m), at least 2.
    pub points: Vec<[f64; 2]>,
    /// Confidence.
    pub score: f64,
}

/// The GT and predictions of one sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSample {
    /// Sample token.
    pub token: String,
    /// GT polylines.
    pub gt: Vec<MapLine>,
    /// Predicted polylines.
    pub predictions: Vec<MapPrediction>,
}

/// AP of one class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapClassAp {
    /// Class.
    pub class: MapClass,
    /// GT polylines of this class.
    pub num_gts: usize,
    /// Predicted polylines of this class.
    pub num_preds: usize,
    /// AP at each threshold of [`MAP_THRESHOLDS`].
    pub ap_by_threshold: Vec<f64>,
    /// Mean over the thresholds.
    pub ap: f64,
}

/// The map evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapMetrics {
    /// Thresholds (m) of `ap_by_threshold`.
    pub thresholds: Vec<f64>,
    /// Per class, in [`MapClass::ALL`] order.
    pub classes: Vec<MapClassAp>,
    /// Mean AP over the 3 classes.
    pub mean_ap: f64,
}

impl MapMetrics {
    /// AP of one class.
    pub fn class_ap(&self, class: MapClass) -> Option<f64> {
        self.classes.iter().find(|c| c.class == class).map(|c| c.ap)
    }

    /// Header of the paper's Table 3 online-mapping columns.
    pub fn markdown_header() -> &'static str {
        "| map mAP | AP_ped | AP_divider | AP_boundary |\n|---|---|---|---|"
    }

    /// One row matching [`MapMetrics::markdown_header`], in % with one decimal as the paper.
    pub fn markdown_row(&self) -> String {
        let pct = |c: MapClass| {
            self.class_ap(c)
                .map(|v| format!("{:.1}", 100.0 * v))
                .unwrap_or_else(|| "–".into())
        };
        format!(
            "| {:.1} | {} | {} | {} |",
            100.0 * self.mean_ap,
            pct(MapClass::PedCrossing),
            pct(MapClass::Divider),
            pct(MapClass::Boundary)
        )
    }
}

impl fmt::Display for MapMetrics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", Self::markdown_header())?;
        write!(f, "{}", self.markdown_row())
    }
}

/// Resamples a polyline to `n` points uniformly spaced by arc length, as shapely's
/// `LineString.interpolate` at `linspace(0, length, n)`. A zero-length line repeats its first point.
pub fn resample_polyline(points: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let Some(&first) = points.first() else {
        return Vec::new();
    };
    let seg_len: Vec<f64> = points
        .windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .collect();
    let total: f64 = seg_len.iter().sum();
    if total <= 0.0 {
        return vec![first; n];
    }
    let mut out = Vec::with_capacity(n);
    let mut seg = 0usize;
    let mut start = 0.0f64; // arc length at the start of `seg`
    for d in linspace(0.0, total, n) {
        while seg + 1 < seg_len.len() && start + seg_len[seg] < d {
            start += seg_len[seg];
            seg += 1;
        }
        let len = seg_len[seg];
        let t = if len > 0.0 {
            ((d - start) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (points[seg], points[seg + 1]);
        out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
    }
    out
}

/// Chamfer distance of two resampled lines: ½ (mean NN distance a → b + mean NN distance b → a).
pub fn chamfer_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return f64::INFINITY;
    }
    let mut min_a = vec![f64::INFINITY; a.len()];
    let mut min_b = vec![f64::INFINITY; b.len()];
    for (i, p) in a.iter().enumerate() {
        for (j, q) in b.iter().enumerate() {
            let d2 = (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]);
            if d2 < min_a[i] {
                min_a[i] = d2;
            }
            if d2 < min_b[j] {
                min_b[j] = d2;
            }
        }
    }
    let sa: f64 = min_a.iter().map(|v| v.sqrt()).sum();
    let sb: f64 = min_b.iter().map(|v| v.sqrt()).sum();
    0.5 * (sa / a.len() as f64 + sb / b.len() as f64)
}

/// `[xmin, ymin, xmax, ymax]` of a point set.
fn bounding_box(points: &[[f64; 2]]) -> [f64; 4] {
    points.iter().fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, p| {
            [
                b[0].min(p[0]),
                b[1].min(p[1]),
                b[2].max(p[0]),
                b[3].max(p[1]),
            ]
        },
    )
}

/// Distance between two axis-aligned boxes (0 when they overlap): a lower bound of every
/// point-to-point distance between their contents.
fn box_distance(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let dx = (b[0] - a[2]).max(a[0] - b[2]).max(0.0);
    let dy = (b[1] - a[3]).max(a[1] - b[3]).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

/// mmdet's `average_precision(recalls, precisions, mode='area')`.
pub fn area_average_precision(recalls: &[f64], precisions: &[f64]) -> f64 {
    let mut mrec = Vec::with_capacity(recalls.len() + 2);
    mrec.push(0.0);
    mrec.extend_from_slice(recalls);
    mrec.push(1.0);
    let mut mpre = Vec::with_capacity(precisions.len() + 2);
    mpre.push(0.0);
    mpre.extend_from_slice(precisions);
    mpre.push(0.0);
    for i in (1..mpre.len()).rev() {
        mpre[i - 1] = mpre[i - 1].max(mpre[i]);
    }
    let mut ap = 0.0;
    for i in 0..mrec.len() - 1 {
        if mrec[i + 1] != mrec[i] {
            ap += (mrec[i + 1] - mrec[i]) * mpre[i + 1];
        }
    }
    ap
}

/// TP flags (per threshold) of one sample and class; predictions in input order.
fn match_sample(pred: &[(Vec<[f64; 2]>, f64)], gt: &[Vec<[f64; 2]>]) -> Vec<Vec<bool>> {
    let n_pred = pred.len();
    if gt.is_empty() || n_pred == 0 {
        return vec![vec![false; n_pred]; MAP_THRESHOLDS.len()];
    }
    // Nearest GT of each prediction (first minimum on ties, as np.argmin). The Chamfer distance is
    // at least the distance between the two lines' bounding boxes; a pair whose boxes are farther
    // apart than the largest threshold is an FP at every threshold whichever GT is nearest, so its
    // exact distance is not needed (it is taken as infinite).
    let max_thr = MAP_THRESHOLDS.iter().copied().fold(0.0, f64::max);
    let gt_boxes: Vec<[f64; 4]> = gt.iter().map(|g| bounding_box(g)).collect();
    let nearest: Vec<(usize, f64)> = pred
        .iter()
        .map(|(p, _)| {
            let pb = bounding_box(p);
            gt.iter()
                .zip(&gt_boxes)
                .enumerate()
                .map(|(j, (g, gb))| {
                    (
                        j,
                        if box_distance(&pb, gb) > max_thr {
                            f64::INFINITY
                        } else {
                            chamfer_distance(p, g)
                        },
                    )
                })
                .fold(
                    (0, f64::INFINITY),
                    |best, cur| if cur.1 < best.1 { cur } else { best },
                )
        })
        .collect();
    let mut order: Vec<usize> = (0..n_pred).collect();
    order.sort_by(|&a, &b| {
        pred[b]
            .1
            .partial_cmp(&pred[a].1)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    MAP_THRESHOLDS
        .iter()
        .map(|&thr| {
            let mut covered = vec![false; gt.len()];
            let mut tp = vec![false; n_pred];
            for &i in &order {
                let (g, d) = nearest[i];
                if d <= thr && !covered[g] {
                    covered[g] = true;
                    tp[i] = true;
                }
            }
            tp
        })
        .collect()
}

fn validate(samples: &[MapSample]) -> Result<(), MetricsError> {
    for s in samples {
        for (i, g) in s.gt.iter().enumerate() {
            if g.points.len() < 2 {
                return Err(MetricsError::MapPolyline {
                    token: s.token.clone(),
                    what: "ground truth",
                    index: i,
                    points: g.points.len(),
                });
            }
        }
        for (i, p) in s.predictions.iter().enumerate() {
            if p.points.len() < 2 {
                return Err(MetricsError::MapPolyline {
                    token: s.token.clone(),
                    what: "prediction",
                    index: i,
                    points: p.points.len(),
                });
            }
            if p.score.is_nan() {
                return Err(MetricsError::NonFinite {
                    token: s.token.clone(),
                    field: "map score",
                    value: p.score,
                });
            }
        }
    }
    Ok(())
}

/// Evaluates the vectorised map predictions of `samples`.
///
/// # Errors
/// [`MetricsError::MapPolyline`] for a polyline with fewer than two points,
/// [`MetricsError::NonFinite`] for a NaN score.
pub fn evaluate_map(samples: &[MapSample]) -> Result<MapMetrics, MetricsError> {
    validate(samples)?;
    let eps = f64::from(f32::EPSILON);
    let classes: Vec<MapClassAp> = MapClass::ALL
        .iter()
        .map(|&class| {
            // Per sample: (tp flags per threshold, scores), computed in parallel, kept in order.
            let per_sample: Vec<(Vec<Vec<bool>>, Vec<f64>)> = samples
                .par_iter()
                .map(|s| {
                    let preds: Vec<(Vec<[f64; 2]>, f64)> = s
                        .predictions
                        .iter()
                        .filter(|p| p.class == class)
                        .map(|p| (resample_polyline(&p.points, MAP_INTERP_POINTS), p.score))
                        .collect();
                    let gts: Vec<Vec<[f64; 2]>> =
                        s.gt.iter()
                            .filter(|g| g.class == class)
                            .map(|g| resample_polyline(&g.points, MAP_INTERP_POINTS))
                            .collect();
                    let scores = preds.iter().map(|p| p.1).collect();
                    (match_sample(&preds, &gts), scores)
                })
                .collect();
            let num_gts: usize = samples
                .iter()
                .map(|s| s.gt.iter().filter(|g| g.class == class).count())
                .sum();
            let scores: Vec<f64> = per_sample
                .iter()
                .flat_map(|(_, sc)| sc.iter().copied())
                .collect();
            let mut order: Vec<usize> = (0..scores.len()).collect();
            order.sort_by(|&a, &b| {
                scores[b]
                    .partial_cmp(&scores[a])
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
            let ap_by_threshold: Vec<f64> = (0..MAP_THRESHOLDS.len())
                .map(|t| {
                    let flags: Vec<bool> = per_sample
                        .iter()
                        .flat_map(|(tp, _)| tp[t].iter().copied())
                        .collect();
                    let (mut tp, mut fp) = (0.0f64, 0.0f64);
                    let mut recalls = Vec::with_capacity(order.len());
                    let mut precisions = Vec::with_capacity(order.len());
                    for &i in &order {
                        if flags[i] {
                            tp += 1.0;
                        } else {
                            fp += 1.0;
                        }
                        recalls.push(tp / (num_gts as f64).max(eps));
                        precisions.push(tp / (tp + fp).max(eps));
                    }
                    area_average_precision(&recalls, &precisions)
                })
                .collect();
            let ap = ap_by_threshold.iter().sum::<f64>() / MAP_THRESHOLDS.len() as f64;
            MapClassAp {
                class,
                num_gts,
                num_preds: scores.len(),
                ap_by_threshold,
                ap,
            }
        })
        .collect();
    let mean_ap = classes.iter().map(|c| c.ap).sum::<f64>() / classes.len() as f64;
    Ok(MapMetrics {
        thresholds: MAP_THRESHOLDS.to_vec(),
        classes,
        mean_ap,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(y0: f64, x0: f64, x1: f64) -> Vec<[f64; 2]> {
        vec![[x0, y0], [x1, y0]]
    }

    #[test]
    fn resampling_keeps_ends_and_spacing() {
        let r = resample_polyline(&[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]], 8);
        assert_eq!(r.len(), 8);
        assert_eq!(r[0], [0.0, 0.0]);
        assert!((r[7][0] - 3.0).abs() < 1e-12 && (r[7][1] - 4.0).abs() < 1e-12);
        // Total length 7, spacing 1: the 4th point (arc 3) is the corner, the 5th is (3, 1).
        assert!((r[3][0] - 3.0).abs() < 1e-12 && r[3][1].abs() < 1e-12);
        assert!((r[4][1] - 1.0).abs() < 1e-12);
        // A closed 4 × 4 ring: perimeter 16, the point at arc 8 is the opposite corner.
        let ring = resample_polyline(
            &[[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [0.0, 0.0]],
            5,
        );
        assert!((ring[2][0] - 4.0).abs() < 1e-12 && (ring[2][1] - 4.0).abs() < 1e-12);
        assert!(ring[4][0].abs() < 1e-12 && ring[4][1].abs() < 1e-12);
    }

    #[test]
    fn chamfer_of_parallel_lines_is_their_offset() {
        let a = resample_polyline(&line(0.0, 0.0, 10.0), MAP_INTERP_POINTS);
        let b = resample_polyline(&line(0.7, 0.0, 10.0), MAP_INTERP_POINTS);
        assert!((chamfer_distance(&a, &b) - 0.7).abs() < 1e-12);
        assert_eq!(chamfer_distance(&a, &a), 0.0);
    }

    #[test]
    fn area_ap_hand_computed() {
        // FP then TP with one GT: rec [0, 1], prec [0, 0.5] → envelope 0.5 over the whole range.
        assert_eq!(area_average_precision(&[0.0, 1.0], &[0.0, 0.5]), 0.5);
        // TP, FP, TP with two GT: rec [.5, .5, 1], prec [1, .5, 2/3] → 0.5·1 + 0.5·(2/3).
        let ap = area_average_precision(&[0.5, 0.5, 1.0], &[1.0, 0.5, 2.0 / 3.0]);
        assert!((ap - (0.5 + 1.0 / 3.0)).abs() < 1e-12);
        assert_eq!(area_average_precision(&[], &[]), 0.0);
    }

    #[test]
    fn thresholds_and_classes() {
        // One divider GT; prediction offset by 0.7 m: FP at 0.5, TP at 1.0 and 1.5.
        let s = MapSample {
            token: "a".into(),
            gt: vec![MapLine {
                class: MapClass::Divider,
                points: line(0.0, 0.0, 10.0),
            }],
            predictions: vec![MapPrediction {
                class: MapClass::Divider,
                points: line(0.7, 0.0, 10.0),
                score: 0.9,
            }],
        };
        let m = evaluate_map(&[s]).expect("valid input");
        let d = &m.classes[MapClass::Divider.index()];
        assert_eq!(d.ap_by_threshold, vec![0.0, 1.0, 1.0]);
        assert!((d.ap - 2.0 / 3.0).abs() < 1e-12);
        // Classes without GT or predictions score 0; mAP averages all three.
        assert_eq!(m.class_ap(MapClass::PedCrossing), Some(0.0));
        assert!((m.mean_ap - 2.0 / 9.0).abs() < 1e-12);
    }

    #[test]
    fn only_the_nearest_gt_is_considered() {
        // Two GT lines 0.8 m apart; two predictions both nearest to GT 0. The second (lower score)
        // is an FP even though GT 1 is free and within 1.0 m.
        let s = MapSample {
            token: "a".into(),
            gt: vec![
                MapLine {
                    class: MapClass::Boundary,
                    points: line(0.0, 0.0, 10.0),
                },
                MapLine {
                    class: MapClass::Boundary,
                    points: line(0.8, 0.0, 10.0),
                },
            ],
            predictions: vec![
                MapPrediction {
                    class: MapClass::Boundary,
                    points: line(0.1, 0.0, 10.0),
                    score: 0.9,
                },
                MapPrediction {
                    class: MapClass::Boundary,
                    points: line(0.3, 0.0, 10.0),
                    score: 0.8,
                },
            ],
        };
        let m = evaluate_map(&[s]).expect("valid input");
        let b = &m.classes[MapClass::Boundary.index()];
        // At 1.0 m: TP then FP, 2 GT → rec [.5, .5], prec [1, .5] → AP 0.5.
        assert!((b.ap_by_threshold[1] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn far_lines_are_fps_and_do_not_hide_the_nearest_gt() {
        // GT 0 far away (pruned), GT 1 at 1.2 m: the prediction must match GT 1 at 1.5 m only.
        let s = MapSample {
            token: "a".into(),
            gt: vec![
                MapLine {
                    class: MapClass::Divider,
                    points: line(20.0, 0.0, 10.0),
                },
                MapLine {
                    class: MapClass::Divider,
                    points: line(1.2, 0.0, 10.0),
                },
            ],
            predictions: vec![MapPrediction {
                class: MapClass::Divider,
                points: line(0.0, 0.0, 10.0),
                score: 0.9,
            }],
        };
        let m = evaluate_map(&[s]).expect("valid input");
        // 1 TP out of 2 GT at 1.5 m: rec 0.5, prec 1 → AP 0.5; nothing below.
        assert_eq!(
            m.classes[MapClass::Divider.index()].ap_by_threshold,
            vec![0.0, 0.0, 0.5]
        );
        assert!(
            box_distance(
                &bounding_box(&line(20.0, 0.0, 10.0)),
                &bounding_box(&line(0.0, 0.0, 10.0))
            ) > 19.0
        );
    }

    #[test]
    fn closed_ring_matches_itself() {
        let ring = vec![[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0], [0.0, 0.0]];
        let s = MapSample {
            token: "a".into(),
            gt: vec![MapLine {
                class: MapClass::PedCrossing,
                points: ring.clone(),
            }],
            predictions: vec![MapPrediction {
                class: MapClass::PedCrossing,
                points: ring,
                score: 0.5,
            }],
        };
        let m = evaluate_map(&[s]).expect("valid input");
        assert_eq!(m.class_ap(MapClass::PedCrossing), Some(1.0));
    }

    #[test]
    fn degenerate_polyline_is_an_error() {
        let s = MapSample {
            token: "tok".into(),
            gt: vec![MapLine {
                class: MapClass::Divider,
                points: vec![[0.0, 0.0]],
            }],
            predictions: vec![],
        };
        assert!(matches!(
            evaluate_map(&[s]),
            Err(MetricsError::MapPolyline { .. })
        ));
    }
}
