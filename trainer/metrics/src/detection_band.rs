//! Detection AP by ego-distance band (0–20, 20–30, 30–50 m).
//!
//! Choice: GT boxes and predictions are each kept when their own BEV centre distance to the
//! keyframe's ego pose (the devkit's `ego_dist`) lies in `[min, max)`, and the kept boxes go
//! through the unchanged devkit evaluation ([`evaluate_detection`]), whose class ranges still
//! apply on top (so cones and barriers, range 30 m, have no GT in the 30–50 m band). A prediction
//! just inside a band edge whose GT lies just outside counts as a false positive there and the GT
//! as a miss in the next band: band APs are slightly pessimistic near the edges.

use momad_dataloader::classes::DetClass;
use serde::{Deserialize, Serialize};

use super::detection::{DetectionConfig, DetectionSample, evaluate_detection};
use super::greedy_matching::ego_distance;
use super::metrics_error::MetricsError;

/// The bands the reports show (m).
pub const DISTANCE_BANDS_M: [(f64, f64); 3] = [(0.0, 20.0), (20.0, 30.0), (30.0, 50.0)];

/// AP of one class within a band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BandClassAp {
    /// Class.
    pub class: DetClass,
    /// GT boxes in the band after the devkit's filters.
    pub num_gt: usize,
    /// Mean AP over the matching thresholds.
    pub ap: f64,
}

/// Detection AP within one distance band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionBand {
    /// Inclusive lower bound (m).
    pub min_m: f64,
    /// Exclusive upper bound (m).
    pub max_m: f64,
    /// Devkit mAP (all 10 classes, absent ones 0).
    pub mean_ap: f64,
    /// Mean AP over the classes with GT in the band.
    pub mean_ap_present: Option<f64>,
    /// Per class, in the devkit's order.
    pub classes: Vec<BandClassAp>,
}

impl DetectionBand {
    /// Band label (`0–20 m`).
    pub fn label(&self) -> String {
        format!("{}–{} m", self.min_m, self.max_m)
    }
}

/// `samples` with only the GT boxes and predictions whose ego distance is in `[min_m, max_m)`.
pub fn band_samples(samples: &[DetectionSample], min_m: f64, max_m: f64) -> Vec<DetectionSample> {
    let inside = |t: &[f64; 3], ego: &[f64; 3]| {
        let d = ego_distance(t, ego);
        d >= min_m && d < max_m
    };
    samples
        .iter()
        .map(|s| DetectionSample {
            token: s.token.clone(),
            ego_translation: s.ego_translation,
            gt: s
                .gt
                .iter()
                .filter(|g| inside(&g.translation, &s.ego_translation))
                .cloned()
                .collect(),
            bicycle_racks: s.bicycle_racks.clone(),
            predictions: s
                .predictions
                .iter()
                .filter(|p| inside(&p.translation, &s.ego_translation))
                .cloned()
                .collect(),
        })
        .collect()
}

/// The devkit evaluation of every band in `bands`.
///
/// # Errors
/// As [`evaluate_detection`].
pub fn evaluate_detection_bands(
    samples: &[DetectionSample],
    cfg: &DetectionConfig,
    bands: &[(f64, f64)],
) -> Result<Vec<DetectionBand>, MetricsError> {
    bands
        .iter()
        .map(|&(min_m, max_m)| {
            let m = evaluate_detection(&band_samples(samples, min_m, max_m), cfg)?;
            Ok(DetectionBand {
                min_m,
                max_m,
                mean_ap: m.mean_ap,
                mean_ap_present: m.mean_ap_over_present(),
                classes: m
                    .classes
                    .iter()
                    .map(|c| BandClassAp {
                        class: c.class,
                        num_gt: c.num_gt,
                        ap: c.mean_ap,
                    })
                    .collect(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detection::{DetectionGtBox, DetectionPrediction};

    fn gt(x: f64) -> DetectionGtBox {
        DetectionGtBox {
            class: DetClass::Car,
            translation: [x, 0.0, 1.0],
            size_wlh: [2.0, 4.0, 1.5],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
            velocity_xy: Some([0.0, 0.0]),
            attribute: Some("vehicle.parked".into()),
            num_pts: 5,
        }
    }

    fn pred(x: f64, score: f64) -> DetectionPrediction {
        DetectionPrediction {
            class: DetClass::Car,
            translation: [x, 0.0, 1.0],
            size_wlh: [2.0, 4.0, 1.5],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
            velocity_xy: [0.0, 0.0],
            score,
            attribute: "vehicle.parked".into(),
        }
    }

    #[test]
    fn bands_split_boxes_by_ego_distance() {
        // A near car found, a mid car missed (a false positive far off instead), no far car.
        let s = vec![DetectionSample {
            token: "a".into(),
            ego_translation: [0.0; 3],
            gt: vec![gt(10.0), gt(25.0)],
            bicycle_racks: vec![],
            predictions: vec![pred(10.0, 0.9), pred(40.0, 0.8)],
        }];
        let kept = band_samples(&s, 20.0, 30.0);
        assert_eq!(kept[0].gt.len(), 1);
        assert!(kept[0].predictions.is_empty());
        // The lower bound is inclusive, the upper one exclusive.
        assert_eq!(band_samples(&s, 10.0, 25.0)[0].gt.len(), 1);
        let b = evaluate_detection_bands(&s, &DetectionConfig::default(), &DISTANCE_BANDS_M)
            .expect("valid input");
        assert_eq!(b.len(), 3);
        assert_eq!(b[0].label(), "0–20 m");
        assert!((b[0].mean_ap - 0.1).abs() < 1e-12);
        assert!((b[0].mean_ap_present.unwrap_or(0.0) - 1.0).abs() < 1e-12);
        assert_eq!(b[1].mean_ap_present, Some(0.0));
        assert_eq!(b[1].classes[0].num_gt, 1);
        // No GT beyond 30 m: no class present, AP 0.
        assert_eq!(b[2].mean_ap_present, None);
        assert_eq!(b[2].mean_ap, 0.0);
    }
}
