//! Motion-forecasting metrics minADE / minFDE / MR and EPA, as SparseDrive's UniAD-style
//! evaluator (`evaluation/motion/{motion_eval_uniad,motion_utils}.py`), which MomAD inherits.
//!
//! - Classes: "car" = car, truck, construction vehicle, bus, trailer, motorcycle, bicycle;
//!   "pedestrian". Traffic cones and barriers are not evaluated.
//! - Predictions with score `≥ score_threshold` (0.2) are kept; each has `M` modes (6) of `T`
//!   absolute future positions (12, 0.5 s apart), in the same frame as the GT futures.
//! - Filtering as the detection eval, but on the *mapped* class: ego distance `<` 50 m for "car"
//!   (so bicycles and motorcycles get 50 m, not 40) and 40 m for pedestrians; GT without lidar or
//!   radar points dropped; the bike-rack filter never fires (the mapped names are never
//!   "bicycle"/"motorcycle").
//! - Greedy matching per class by global xy centre distance `< 2 m`, in descending score (ties to
//!   the later index), exactly as the detection eval at one threshold.
//! - Per match, over the GT's valid future steps `V` (its leading valid prefix):
//!   `minADE = min_m mean_{t<V} ‖p_m[t] − g[t]‖`, `minFDE = min_m ‖p_m[V−1] − g[V−1]‖`,
//!   `MR = [min_m max_{t<V} ‖p_m[t] − g[t]‖ > 2 m]`; a GT without any future step gives 0, 0, 0
//!   (the reference's behaviour).
//! - Reported values are the nuScenes TP-metric reduction of these per-match errors
//!   ([`super::devkit_curve`]: cumulative mean in score order, on the confidence grid, averaged over
//!   recalls 0.1 … max recall).
//! - `EPA = (#trajectory matches − 0.5 · #FP) / #GT`: a second greedy pass in which a prediction
//!   takes its closest untaken GT only when the centre distance is `< 2 m` **and** its min-over-modes
//!   error at the GT's last valid step (at most step 12) is `< 2 m`; `#FP` is the detection pass's
//!   false-positive count. (Where the reference would crash — a class without any match — momad
//!   still reports the formula's value.)

use std::fmt;

use momad_dataloader::classes::DetClass;
use momad_dataloader::sample::{GtBox, Sample};
use serde::{Deserialize, Serialize};

use super::devkit_curve::{DevkitCurve, MatchRecord};
use super::greedy_matching::{MatchPred, center_distance, ego_distance, greedy_match, score_order};
use super::metrics_error::MetricsError;

/// The evaluated motion classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionClass {
    /// Vehicles and cycles.
    Car,
    /// Pedestrians.
    Pedestrian,
}

impl MotionClass {
    /// Both classes, car first.
    pub const ALL: [MotionClass; 2] = [MotionClass::Car, MotionClass::Pedestrian];

    /// The motion class of a detection class (`None` for traffic cones and barriers).
    pub fn of(class: DetClass) -> Option<Self> {
        match class {
            DetClass::Car
            | DetClass::Truck
            | DetClass::ConstructionVehicle
            | DetClass::Bus
            | DetClass::Trailer
            | DetClass::Motorcycle
            | DetClass::Bicycle => Some(MotionClass::Car),
            DetClass::Pedestrian => Some(MotionClass::Pedestrian),
            DetClass::TrafficCone | DetClass::Barrier => None,
        }
    }

    /// Name in reports.
    pub fn name(self) -> &'static str {
        match self {
            MotionClass::Car => "car",
            MotionClass::Pedestrian => "pedestrian",
        }
    }

    /// Ego-distance limit (m) of the mapped class in `detection_cvpr_2019`.
    pub fn eval_range(self) -> f64 {
        match self {
            MotionClass::Car => DetClass::Car.eval_range(),
            MotionClass::Pedestrian => DetClass::Pedestrian.eval_range(),
        }
    }
}

/// A GT agent with its future.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionGt {
    /// Detection class.
    pub class: DetClass,
    /// Centre in the global frame (matching and ego distance).
    pub translation: [f64; 3],
    /// `num_lidar_pts + num_radar_pts`.
    pub num_pts: u32,
    /// Absolute future positions over the valid steps (at most 12), in the trajectory frame.
    pub future: Vec<[f64; 2]>,
}

impl MotionGt {
    /// The motion GT of an assembled box: future positions in the sample's lidar frame (centre plus
    /// cumulative offsets over the leading valid steps), translation from the global box. `None`
    /// for boxes without a detection class.
    pub fn from_gt_box(b: &GtBox) -> Option<Self> {
        let class = b.label?;
        let mut acc = [b.center[0], b.center[1]];
        let future = b
            .future
            .offsets
            .iter()
            .take(b.future.valid_prefix())
            .map(|o| {
                acc[0] += f64::from(o[0]);
                acc[1] += f64::from(o[1]);
                acc
            })
            .collect();
        Some(Self {
            class,
            translation: b.global.translation,
            num_pts: b.num_lidar_pts + b.num_radar_pts,
            future,
        })
    }
}

/// A predicted agent with its multi-modal forecast.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionPrediction {
    /// Detection class.
    pub class: DetClass,
    /// Centre in the global frame.
    pub translation: [f64; 3],
    /// Detection score.
    pub score: f64,
    /// Modes × steps absolute positions, in the same frame as [`MotionGt::future`].
    pub modes: Vec<Vec<[f64; 2]>>,
}

/// One sample of the motion evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionSample {
    /// Sample token.
    pub token: String,
    /// Translation of the LIDAR_TOP keyframe's ego pose (global).
    pub ego_translation: [f64; 3],
    /// GT agents.
    pub gt: Vec<MotionGt>,
    /// Predictions.
    pub predictions: Vec<MotionPrediction>,
}

impl MotionSample {
    /// The GT side of an assembled sample with the given predictions (lidar-frame trajectories,
    /// global translations).
    pub fn from_sample(sample: &Sample, predictions: Vec<MotionPrediction>) -> Self {
        Self {
            token: sample.token.clone(),
            ego_translation: sample.ego2global.translation.to_array(),
            gt: sample
                .boxes
                .iter()
                .filter_map(MotionGt::from_gt_box)
                .collect(),
            predictions,
        }
    }
}

/// Settings of the motion evaluation; [`Default`] is the reference's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionConfig {
    /// Predictions below this score are dropped.
    pub score_threshold: f64,
    /// Centre-distance threshold of a match (m, strict).
    pub match_distance: f64,
    /// Miss threshold of MR (m).
    pub miss_threshold: f64,
    /// Final-displacement threshold of EPA's trajectory match (m, strict).
    pub epa_fde_threshold: f64,
    /// Longest horizon EPA looks at (steps).
    pub epa_final_step: usize,
    /// Recalls below this are ignored by the TP reduction.
    pub min_recall: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            score_threshold: 0.2,
            match_distance: 2.0,
            miss_threshold: 2.0,
            epa_fde_threshold: 2.0,
            epa_final_step: 12,
            min_recall: 0.1,
        }
    }
}

/// Results of one motion class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionClassMetrics {
    /// Class.
    pub class: MotionClass,
    /// GT agents after filtering.
    pub num_gt: usize,
    /// Predictions after filtering.
    pub num_pred: usize,
    /// Matched predictions.
    pub num_tp: usize,
    /// minADE (m).
    pub min_ade: f64,
    /// minFDE (m).
    pub min_fde: f64,
    /// Miss rate.
    pub miss_rate: f64,
    /// End-to-end prediction accuracy.
    pub epa: f64,
}

/// The motion evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionMetrics {
    /// Per class (car, pedestrian).
    pub classes: Vec<MotionClassMetrics>,
}

impl MotionMetrics {
    /// Results of one class.
    pub fn class(&self, class: MotionClass) -> Option<&MotionClassMetrics> {
        self.classes.iter().find(|c| c.class == class)
    }

    /// Header of the motion columns (the paper's Table 3 reports the car minADE as "mADE").
    pub fn markdown_header() -> &'static str {
        "| minADE car | minFDE car | MR car | EPA car | minADE ped | minFDE ped | MR ped | EPA ped |\n|---|---|---|---|---|---|---|---|"
    }

    /// One row matching [`MotionMetrics::markdown_header`].
    pub fn markdown_row(&self) -> String {
        let mut cells = Vec::new();
        for c in MotionClass::ALL {
            match self.class(c) {
                Some(m) => {
                    cells.push(format!("{:.2}", m.min_ade));
                    cells.push(format!("{:.2}", m.min_fde));
                    cells.push(format!("{:.3}", m.miss_rate));
                    cells.push(format!("{:.3}", m.epa));
                }
                None => cells.extend(std::iter::repeat_n("–".to_string(), 4)),
            }
        }
        format!("| {} |", cells.join(" | "))
    }
}

impl fmt::Display for MotionMetrics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", Self::markdown_header())?;
        write!(f, "{}", self.markdown_row())
    }
}

/// Per-step distances of each mode to the GT over the first `valid` steps.
fn mode_errors(gt: &[[f64; 2]], modes: &[Vec<[f64; 2]>], valid: usize) -> Vec<Vec<f64>> {
    modes
        .iter()
        .map(|m| {
            (0..valid)
                .map(|t| ((m[t][0] - gt[t][0]).powi(2) + (m[t][1] - gt[t][1]).powi(2)).sqrt())
                .collect()
        })
        .collect()
}

/// `prediction_metrics`: (minADE, minFDE, MR) of one match.
fn prediction_metrics(gt: &MotionGt, pred: &MotionPrediction, miss_threshold: f64) -> [f64; 3] {
    let steps = pred.modes.iter().map(Vec::len).min().unwrap_or(0);
    let valid = gt.future.len().min(steps);
    if valid == 0 {
        return [0.0, 0.0, 0.0];
    }
    let d = mode_errors(&gt.future, &pred.modes, valid);
    let min_over = |f: &dyn Fn(&Vec<f64>) -> f64| d.iter().map(f).fold(f64::INFINITY, f64::min);
    let ade = min_over(&|e| e.iter().sum::<f64>() / e.len() as f64);
    let fde = min_over(&|e| e[valid - 1]);
    let max_err = min_over(&|e| e.iter().copied().fold(f64::NEG_INFINITY, f64::max));
    [ade, fde, if max_err > miss_threshold { 1.0 } else { 0.0 }]
}

/// `traj_fde`: min-over-modes error at the GT's last valid step (capped at `final_step`);
/// infinite without GT future.
fn trajectory_fde(gt: &MotionGt, pred: &MotionPrediction, final_step: usize) -> f64 {
    let steps = pred.modes.iter().map(Vec::len).min().unwrap_or(0);
    let last = gt.future.len().min(final_step).min(steps);
    if last == 0 {
        return f64::INFINITY;
    }
    let g = gt.future[last - 1];
    pred.modes
        .iter()
        .map(|m| ((g[0] - m[last - 1][0]).powi(2) + (g[1] - m[last - 1][1]).powi(2)).sqrt())
        .fold(f64::INFINITY, f64::min)
}

fn validate(samples: &[MotionSample]) -> Result<(), MetricsError> {
    for s in samples {
        for (index, p) in s.predictions.iter().enumerate() {
            if p.score.is_nan() {
                return Err(MetricsError::NonFinite {
                    token: s.token.clone(),
                    field: "motion score",
                    value: p.score,
                });
            }
            let detail = if p.modes.is_empty() {
                Some("no modes".to_string())
            } else if p.modes.iter().any(Vec::is_empty) {
                Some("a mode without steps".to_string())
            } else {
                None
            };
            if let Some(detail) = detail {
                return Err(MetricsError::MotionModes {
                    token: s.token.clone(),
                    index,
                    detail,
                });
            }
        }
    }
    Ok(())
}

/// Evaluates motion forecasts.
///
/// # Errors
/// [`MetricsError::NonFinite`] for a NaN score, [`MetricsError::MotionModes`] for a prediction
/// without modes or with an empty mode.
pub fn evaluate_motion(
    samples: &[MotionSample],
    cfg: &MotionConfig,
) -> Result<MotionMetrics, MetricsError> {
    validate(samples)?;
    let mut classes = Vec::new();
    for class in MotionClass::ALL {
        let range = class.eval_range();
        let gts: Vec<Vec<&MotionGt>> = samples
            .iter()
            .map(|s| {
                s.gt.iter()
                    .filter(|g| MotionClass::of(g.class) == Some(class))
                    .filter(|g| ego_distance(&g.translation, &s.ego_translation) < range)
                    .filter(|g| g.num_pts != 0)
                    .collect()
            })
            .collect();
        let gt_xyz: Vec<Vec<[f64; 3]>> = gts
            .iter()
            .map(|v| v.iter().map(|g| g.translation).collect())
            .collect();
        let npos: usize = gts.iter().map(Vec::len).sum();
        let mut preds: Vec<(usize, &MotionPrediction)> = Vec::new();
        for (si, s) in samples.iter().enumerate() {
            preds.extend(
                s.predictions
                    .iter()
                    .filter(|p| p.score >= cfg.score_threshold)
                    .filter(|p| MotionClass::of(p.class) == Some(class))
                    .filter(|p| ego_distance(&p.translation, &s.ego_translation) < range)
                    .map(|p| (si, p)),
            );
        }
        let scores: Vec<f64> = preds.iter().map(|(_, p)| p.score).collect();
        let order = score_order(&scores);
        let match_preds: Vec<MatchPred> = preds
            .iter()
            .map(|(si, p)| MatchPred {
                sample: *si,
                translation: p.translation,
            })
            .collect();
        let matched = greedy_match(&order, &match_preds, &gt_xyz, cfg.match_distance);
        let records: Vec<MatchRecord> = order
            .iter()
            .zip(&matched)
            .map(|(&pi, m)| {
                let (si, pred) = preds[pi];
                MatchRecord {
                    score: pred.score,
                    errors: m.map(|gi| {
                        prediction_metrics(gts[si][gi], pred, cfg.miss_threshold).to_vec()
                    }),
                }
            })
            .collect();
        let num_tp = matched.iter().filter(|m| m.is_some()).count();
        let num_fp = matched.len() - num_tp;
        let curve = DevkitCurve::from_matches(&records, npos, 3);

        // EPA: the trajectory-aware greedy pass.
        let mut taken: Vec<Vec<bool>> = gts.iter().map(|g| vec![false; g.len()]).collect();
        let mut traj_matched = 0usize;
        for &pi in &order {
            let (si, pred) = preds[pi];
            let mut min_dist = f64::INFINITY;
            let mut best: Option<(usize, f64)> = None;
            for (gi, g) in gts[si].iter().enumerate() {
                if taken[si][gi] {
                    continue;
                }
                let d = center_distance(&g.translation, &pred.translation);
                if d < min_dist {
                    min_dist = d;
                    best = Some((gi, trajectory_fde(g, pred, cfg.epa_final_step)));
                }
            }
            if let Some((gi, fde)) = best
                && min_dist < cfg.match_distance
                && fde < cfg.epa_fde_threshold
            {
                taken[si][gi] = true;
                traj_matched += 1;
            }
        }
        let epa = if npos == 0 {
            0.0
        } else {
            (traj_matched as f64 - 0.5 * num_fp as f64) / npos as f64
        };
        classes.push(MotionClassMetrics {
            class,
            num_gt: npos,
            num_pred: preds.len(),
            num_tp,
            min_ade: curve.tp_error(cfg.min_recall, 0),
            min_fde: curve.tp_error(cfg.min_recall, 1),
            miss_rate: curve.tp_error(cfg.min_recall, 2),
            epa,
        });
    }
    Ok(MotionMetrics { classes })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(x0: f64, vy: f64, n: usize) -> Vec<[f64; 2]> {
        (1..=n).map(|t| [x0, vy * t as f64]).collect()
    }

    fn gt(class: DetClass, x: f64, future: Vec<[f64; 2]>) -> MotionGt {
        MotionGt {
            class,
            translation: [x, 0.0, 0.0],
            num_pts: 5,
            future,
        }
    }

    fn pred(class: DetClass, x: f64, score: f64, modes: Vec<Vec<[f64; 2]>>) -> MotionPrediction {
        MotionPrediction {
            class,
            translation: [x, 0.0, 0.0],
            score,
            modes,
        }
    }

    #[test]
    fn hand_computed_errors() {
        // GT moves 1 m per step along y for 12 steps. Mode 0 is 1 m off laterally everywhere,
        // mode 1 is exact for 6 steps then stops (errors 1, 2, …, 6).
        let g = straight(0.0, 1.0, 12);
        let off: Vec<[f64; 2]> = g.iter().map(|p| [p[0] + 1.0, p[1]]).collect();
        let mut stop = g[..6].to_vec();
        stop.extend(std::iter::repeat_n(g[5], 6));
        let p = pred(DetClass::Car, 0.5, 0.9, vec![off, stop]);
        let gt_box = gt(DetClass::Truck, 0.0, g);
        let [ade, fde, mr] = prediction_metrics(&gt_box, &p, 2.0);
        // Mode 0: ADE 1, FDE 1, max 1. Mode 1: ADE (1+…+6)/12 = 1.75, FDE 6, max 6.
        assert!((ade - 1.0).abs() < 1e-12);
        assert!((fde - 1.0).abs() < 1e-12);
        assert_eq!(mr, 0.0);
        // Only the first 4 GT steps valid: mode 1 is exact there.
        let short = gt(DetClass::Car, 0.0, straight(0.0, 1.0, 4));
        assert_eq!(prediction_metrics(&short, &p, 2.0), [0.0, 0.0, 0.0]);
        // No GT future: zeros, and no EPA trajectory match.
        let none = gt(DetClass::Car, 0.0, vec![]);
        assert_eq!(prediction_metrics(&none, &p, 2.0), [0.0, 0.0, 0.0]);
        assert_eq!(trajectory_fde(&none, &p, 12), f64::INFINITY);
    }

    #[test]
    fn matching_classes_threshold_and_epa() {
        let g = straight(0.0, 1.0, 12);
        let far: Vec<[f64; 2]> = g.iter().map(|p| [p[0] + 3.0, p[1]]).collect();
        let s = MotionSample {
            token: "a".into(),
            ego_translation: [0.0; 3],
            gt: vec![
                gt(DetClass::Bicycle, 0.0, g.clone()), // a "car"
                gt(DetClass::Car, 10.0, g.clone()),    // its prediction is 2 m away: no match
                gt(DetClass::Pedestrian, 20.0, g.clone()),
            ],
            predictions: vec![
                pred(DetClass::Car, 0.5, 0.9, vec![g.clone()]),
                pred(DetClass::Car, 12.0, 0.8, vec![g.clone()]),
                pred(DetClass::Car, 30.0, 0.1, vec![g.clone()]), // below the score threshold
                pred(DetClass::Pedestrian, 20.5, 0.7, vec![far]), // matched, FDE 3 m
                pred(DetClass::Barrier, 0.0, 0.9, vec![g.clone()]), // not evaluated
            ],
        };
        let m = evaluate_motion(&[s], &MotionConfig::default()).expect("valid input");
        let car = m.class(MotionClass::Car).expect("car");
        assert_eq!((car.num_gt, car.num_pred, car.num_tp), (2, 2, 1));
        // Recall 0.5: errors averaged over recall 0.11 … 0.5, all from the one exact match.
        assert_eq!(car.min_ade, 0.0);
        assert_eq!(car.miss_rate, 0.0);
        // EPA = (1 trajectory match − 0.5 · 1 FP) / 2 GT.
        assert!((car.epa - 0.25).abs() < 1e-12);
        let ped = m.class(MotionClass::Pedestrian).expect("pedestrian");
        assert_eq!(ped.num_tp, 1);
        assert!((ped.min_ade - 3.0).abs() < 1e-12);
        assert!((ped.min_fde - 3.0).abs() < 1e-12);
        assert_eq!(ped.miss_rate, 1.0);
        // Matched by centre but FDE ≥ 2 m: no EPA credit.
        assert_eq!(ped.epa, 0.0);
    }

    #[test]
    fn range_uses_the_mapped_class() {
        // A bicycle at 45 m counts as a "car" (50 m range), a pedestrian at 45 m is out (40 m).
        let g = straight(45.0, 1.0, 12);
        let s = MotionSample {
            token: "a".into(),
            ego_translation: [0.0; 3],
            gt: vec![
                gt(DetClass::Bicycle, 45.0, g.clone()),
                gt(DetClass::Pedestrian, 45.0, g.clone()),
            ],
            predictions: vec![],
        };
        let m = evaluate_motion(&[s], &MotionConfig::default()).expect("valid input");
        assert_eq!(m.class(MotionClass::Car).map(|c| c.num_gt), Some(1));
        assert_eq!(m.class(MotionClass::Pedestrian).map(|c| c.num_gt), Some(0));
    }

    #[test]
    fn malformed_modes_are_errors() {
        let s = MotionSample {
            token: "tok".into(),
            ego_translation: [0.0; 3],
            gt: vec![],
            predictions: vec![pred(DetClass::Car, 0.0, 0.9, vec![])],
        };
        assert!(matches!(
            evaluate_motion(&[s], &MotionConfig::default()),
            Err(MetricsError::MotionModes { .. })
        ));
    }
}
