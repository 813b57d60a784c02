//! The nuScenes devkit's 101-point metric curve (`DetectionMetricData`) and the two reductions on
//! it (`calc_ap`, `calc_tp`), shared by the detection and the motion evaluation.
//!
//! Port of `nuscenes/eval/detection/algo.py::accumulate` (from the sorted match list on),
//! `calc_ap` and `calc_tp` of nuscenes-devkit 1.2.0:
//! - cumulative TP/FP counts give `prec = tp / (tp + fp)` and `rec = tp / npos`;
//! - precision and confidence are put on the recall grid `linspace(0, 1, 101)` with `np.interp`
//!   (`right = 0`): plain linear interpolation of the raw precision, not a monotone envelope;
//! - every TP error is reduced by the NaN-aware cumulative mean over the matches (in score order)
//!   and re-interpolated on the confidence grid (`np.interp` on the reversed arrays);
//! - `AP = mean(max(prec[11:] − min_precision, 0)) / (1 − min_precision)`;
//! - a TP error is the mean over indices `11..=max_recall_ind` (`max_recall_ind` = last index with
//!   non-zero confidence), 1.0 when `max_recall_ind < 11`.

use super::numpy_compat::{cummean, interp, linspace, mean};

/// Number of points of the recall grid.
pub const CURVE_POINTS: usize = 101;

/// One prediction after greedy matching, in descending-score order.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchRecord {
    /// Detection score.
    pub score: f64,
    /// For a true positive, the raw TP errors of the match (in the caller's metric order; NaN
    /// allowed); `None` for a false positive.
    pub errors: Option<Vec<f64>>,
}

/// The interpolated curve of one class at one distance threshold.
#[derive(Debug, Clone, PartialEq)]
pub struct DevkitCurve {
    /// Recall grid (`linspace(0, 1, 101)`).
    pub recall: Vec<f64>,
    /// Interpolated precision.
    pub precision: Vec<f64>,
    /// Interpolated confidence.
    pub confidence: Vec<f64>,
    /// Interpolated cumulative-mean TP errors, one curve per metric.
    pub errors: Vec<Vec<f64>>,
}

impl DevkitCurve {
    /// The devkit's `no_predictions()`: zero precision and confidence, errors all one.
    pub fn no_predictions(num_errors: usize) -> Self {
        Self {
            recall: linspace(0.0, 1.0, CURVE_POINTS),
            precision: vec![0.0; CURVE_POINTS],
            confidence: vec![0.0; CURVE_POINTS],
            errors: vec![vec![1.0; CURVE_POINTS]; num_errors],
        }
    }

    /// Builds the curve from the matches in descending-score order and the number of GT boxes.
    /// No GT (`npos == 0`) or no true positive gives [`DevkitCurve::no_predictions`].
    pub fn from_matches(records: &[MatchRecord], npos: usize, num_errors: usize) -> Self {
        let n_tp = records.iter().filter(|r| r.errors.is_some()).count();
        if npos == 0 || n_tp == 0 {
            return Self::no_predictions(num_errors);
        }
        let mut tp = 0.0f64;
        let mut fp = 0.0f64;
        let mut prec = Vec::with_capacity(records.len());
        let mut rec = Vec::with_capacity(records.len());
        let mut conf = Vec::with_capacity(records.len());
        for r in records {
            if r.errors.is_some() {
                tp += 1.0;
            } else {
                fp += 1.0;
            }
            prec.push(tp / (fp + tp));
            rec.push(tp / npos as f64);
            conf.push(r.score);
        }
        let recall = linspace(0.0, 1.0, CURVE_POINTS);
        let precision = interp(&recall, &rec, &prec, prec[0], 0.0);
        let confidence = interp(&recall, &rec, &conf, conf[0], 0.0);

        // Match data, in match order.
        let match_conf: Vec<f64> = records
            .iter()
            .filter(|r| r.errors.is_some())
            .map(|r| r.score)
            .collect();
        let match_conf_rev: Vec<f64> = match_conf.iter().rev().copied().collect();
        let conf_rev: Vec<f64> = confidence.iter().rev().copied().collect();
        let errors = (0..num_errors)
            .map(|m| {
                let raw: Vec<f64> = records
                    .iter()
                    .filter_map(|r| {
                        r.errors
                            .as_ref()
                            .map(|e| e.get(m).copied().unwrap_or(f64::NAN))
                    })
                    .collect();
                let tmp = cummean(&raw);
                let tmp_rev: Vec<f64> = tmp.iter().rev().copied().collect();
                let left = tmp_rev[0];
                let right = tmp_rev[tmp_rev.len() - 1];
                let mut v = interp(&conf_rev, &match_conf_rev, &tmp_rev, left, right);
                v.reverse();
                v
            })
            .collect();
        Self {
            recall,
            precision,
            confidence,
            errors,
        }
    }

    /// The devkit's `max_recall_ind`: the last index with non-zero confidence (0 if none).
    pub fn max_recall_ind(&self) -> usize {
        self.confidence.iter().rposition(|&c| c != 0.0).unwrap_or(0)
    }

    /// The devkit's `calc_ap`.
    pub fn average_precision(&self, min_recall: f64, min_precision: f64) -> f64 {
        let first = first_index(min_recall);
        let clipped: Vec<f64> = self
            .precision
            .iter()
            .skip(first)
            .map(|&p| (p - min_precision).max(0.0))
            .collect();
        // `prec[prec < 0] = 0` keeps NaN; `max(0.0)` would drop it, but precision is never NaN.
        mean(&clipped) / (1.0 - min_precision)
    }

    /// The devkit's `calc_tp` for error curve `metric`.
    pub fn tp_error(&self, min_recall: f64, metric: usize) -> f64 {
        let first = first_index(min_recall);
        let last = self.max_recall_ind();
        if last < first {
            return 1.0;
        }
        match self.errors.get(metric) {
            Some(curve) => mean(&curve[first..=last]),
            None => 1.0,
        }
    }
}

/// `round(100 · min_recall) + 1` with Python's round-half-to-even.
fn first_index(min_recall: f64) -> usize {
    (100.0 * min_recall).round_ties_even().max(0.0) as usize + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tp(score: f64, err: f64) -> MatchRecord {
        MatchRecord {
            score,
            errors: Some(vec![err]),
        }
    }
    fn fp(score: f64) -> MatchRecord {
        MatchRecord {
            score,
            errors: None,
        }
    }

    #[test]
    fn perfect_single_class_gives_ap_one() {
        let records = vec![tp(0.9, 0.0), tp(0.8, 0.0)];
        let c = DevkitCurve::from_matches(&records, 2, 1);
        assert!((c.average_precision(0.1, 0.1) - 1.0).abs() < 1e-12);
        assert_eq!(c.max_recall_ind(), 100);
        assert_eq!(c.tp_error(0.1, 0), 0.0);
    }

    #[test]
    fn half_recall_hand_computed() {
        // One TP then one FP, 2 GT: recall reaches 0.5 with precision 1.
        let records = vec![tp(0.9, 0.4), fp(0.5)];
        let c = DevkitCurve::from_matches(&records, 2, 1);
        // rec = [0.5, 0.5], prec = [1, 0.5]: grid points ≤ 0.5 take prec 1 before 0.5 (left) and
        // the last duplicate's 0.5 at exactly 0.5; above 0.5 they are 0.
        assert_eq!(c.precision[49], 1.0);
        assert_eq!(c.precision[50], 0.5);
        assert_eq!(c.precision[51], 0.0);
        // AP = (sum over 11..=49 of 0.9 + 0.4 at index 50) / 90 / 0.9.
        let expected = (39.0 * 0.9 + 0.4) / 90.0 / 0.9;
        assert!((c.average_precision(0.1, 0.1) - expected).abs() < 1e-12);
        // Confidence: 0.9 up to 0.5 recall (the last duplicate has conf 0.5), 0 beyond.
        assert_eq!(c.confidence[50], 0.5);
        assert_eq!(c.max_recall_ind(), 50);
        assert!((c.tp_error(0.1, 0) - 0.4).abs() < 1e-12);
    }

    #[test]
    fn low_max_recall_gives_error_one() {
        // 1 TP out of 20 GT: recall 0.05 < min_recall.
        let c = DevkitCurve::from_matches(&[tp(0.7, 0.2)], 20, 1);
        assert_eq!(c.max_recall_ind(), 5);
        assert_eq!(c.tp_error(0.1, 0), 1.0);
        assert_eq!(c.average_precision(0.1, 0.1), 0.0);
    }

    #[test]
    fn no_gt_or_no_match_is_no_predictions() {
        let c = DevkitCurve::from_matches(&[fp(0.7)], 3, 2);
        assert_eq!(c, DevkitCurve::no_predictions(2));
        assert_eq!(c.tp_error(0.1, 1), 1.0);
        let c = DevkitCurve::from_matches(&[tp(0.7, 0.1)], 0, 2);
        assert_eq!(c.average_precision(0.1, 0.1), 0.0);
    }
}
