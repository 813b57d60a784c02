//! Detection mAP / NDS exactly as the nuScenes devkit computes them (`detection_cvpr_2019`,
//! nuscenes-devkit 1.2.0, `nuscenes/eval/detection/`).
//!
//! Inputs are global-frame boxes with the result-JSON fields ([`DetectionPrediction`]) and the GT
//! boxes of the same samples ([`DetectionGtBox`], from `GtBox::global`). The port copies, in
//! order:
//! 1. **Filtering** of GT and predictions alike: keep `ego_dist < class_range` (strict; xy
//!    distance to the LIDAR_TOP keyframe's ego pose), drop GT with `num_pts == 0` (lidar + radar),
//!    drop bicycles/motorcycles whose centre lies inside a `static_object.bicycle_rack` box
//!    (inclusive 3-D test, `points_in_box`).
//! 2. **Greedy matching** per class and distance threshold (0.5, 1, 2, 4 m): predictions in
//!    descending score, ties to the larger flattened index (sample order, then list order), each to
//!    the closest untaken GT of its sample by xy centre distance, a match iff `< threshold`.
//! 3. The 101-point curve, AP and TP errors of [`super::devkit_curve`]; TP errors at the 2 m
//!    threshold: translation (xy distance), scale (1 − aligned IoU of `[w, l, h]`), orientation
//!    (|yaw difference|, period 2π, π for barriers), velocity (‖Δv_xy‖, NaN GT velocity allowed),
//!    attribute (1 − equality, NaN for a GT without attribute); forced NaN for the traffic cone's
//!    attribute/velocity/orientation errors and the barrier's attribute/velocity errors.
//! 4. **Summary**: mAP = mean over all 10 classes of the mean over the 4 thresholds; each mean TP
//!    error = nanmean over classes; `tp_score = max(0, 1 − err)`; `NDS = (5·mAP + Σ tp_scores) / 10`.
//!
//! Classes are visited in the devkit's order (car, truck, bus, trailer, construction_vehicle,
//! pedestrian, motorcycle, bicycle, traffic_cone, barrier) and means use numpy's pairwise
//! summation, so results agree with the devkit to rounding.
//!
//! Sample order matters for score ties: pass samples in the order the devkit flattens them (for a
//! custom `splits.json` split that is `sample.json` order; for a predefined split, the order of
//! the result JSON, which [`super::detection_results`] writes in the same order). GT boxes inside
//! a sample should keep `sample.anns` order (`sample_annotation.json` order), which only matters
//! when two GT boxes are exactly equally far from a prediction.

use std::collections::BTreeSet;
use std::fmt;

use momad_dataloader::classes::{ATTRIBUTES, DetClass};
use momad_dataloader::sample::{GtBox, Sample};
use serde::{Deserialize, Serialize};

use super::devkit_curve::{DevkitCurve, MatchRecord};
use super::greedy_matching::{
    MatchPred, angle_diff, center_distance, ego_distance, greedy_match, point_in_box,
    quaternion_yaw, score_order,
};
use super::metrics_error::MetricsError;
use super::numpy_compat::{mean, nanmean};

/// The devkit's class order (`class_range` keys of `detection_cvpr_2019.json`).
pub const DEVKIT_CLASS_ORDER: [DetClass; 10] = [
    DetClass::Car,
    DetClass::Truck,
    DetClass::Bus,
    DetClass::Trailer,
    DetClass::ConstructionVehicle,
    DetClass::Pedestrian,
    DetClass::Motorcycle,
    DetClass::Bicycle,
    DetClass::TrafficCone,
    DetClass::Barrier,
];

/// Category name of the bicycle racks used by the devkit's filter.
pub const BICYCLE_RACK_CATEGORY: &str = "static_object.bicycle_rack";

/// Number of TP error metrics.
const TP_METRIC_COUNT: usize = 5;
const TRANS: usize = 0;
const SCALE: usize = 1;
const ORIENT: usize = 2;
const VEL: usize = 3;
const ATTR: usize = 4;

/// The detection evaluation config (`DetectionConfig`); [`Default`] is `detection_cvpr_2019`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionConfig {
    /// Ego-distance limit per class (m), indexed by [`DetClass::index`].
    pub class_range: [f64; DetClass::COUNT],
    /// Matching thresholds (m).
    pub dist_ths: Vec<f64>,
    /// The threshold whose matches give the TP errors (must be one of `dist_ths`).
    pub dist_th_tp: f64,
    /// Recalls below this are ignored by AP and TP errors.
    pub min_recall: f64,
    /// Precision below this is clipped to zero by AP.
    pub min_precision: f64,
    /// Maximum predictions per sample.
    pub max_boxes_per_sample: usize,
    /// Weight of mAP in NDS.
    pub mean_ap_weight: f64,
}

impl Default for DetectionConfig {
    fn default() -> Self {
        let mut class_range = [0.0; DetClass::COUNT];
        for c in DetClass::ALL {
            class_range[c.index()] = c.eval_range();
        }
        Self {
            class_range,
            dist_ths: vec![0.5, 1.0, 2.0, 4.0],
            dist_th_tp: 2.0,
            min_recall: 0.1,
            min_precision: 0.1,
            max_boxes_per_sample: 500,
            mean_ap_weight: 5.0,
        }
    }
}

/// A ground-truth box in the global frame, as the devkit's `load_gt` builds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionGtBox {
    /// Detection class.
    pub class: DetClass,
    /// Centre (global, m).
    pub translation: [f64; 3],
    /// `[w, l, h]` (m).
    pub size_wlh: [f64; 3],
    /// Box → global rotation `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
    /// `box_velocity` xy (m/s); `None` where the devkit's value is NaN.
    pub velocity_xy: Option<[f64; 2]>,
    /// Attribute name; `None` for an annotation without attribute (the devkit's `""`).
    pub attribute: Option<String>,
    /// `num_lidar_pts + num_radar_pts`.
    pub num_pts: u32,
}

impl DetectionGtBox {
    /// The detection GT of an assembled box, `None` for categories outside the detection taxonomy.
    pub fn from_gt_box(b: &GtBox) -> Option<Self> {
        let class = b.label?;
        Some(Self {
            class,
            translation: b.global.translation,
            size_wlh: b.global.size_wlh,
            rotation_wxyz: b.global.rotation_wxyz,
            velocity_xy: b.global.velocity_xy,
            attribute: b.global.attribute.clone(),
            num_pts: b.num_lidar_pts + b.num_radar_pts,
        })
    }
}

/// A bicycle rack annotation (global frame), for the devkit's bike-rack filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BicycleRack {
    /// Centre (global, m).
    pub translation: [f64; 3],
    /// `[w, l, h]` (m).
    pub size_wlh: [f64; 3],
    /// Box → global rotation `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
}

/// A predicted box with the devkit result-JSON fields (global frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionPrediction {
    /// Detection class (`detection_name`).
    pub class: DetClass,
    /// Centre (global, m).
    pub translation: [f64; 3],
    /// `[w, l, h]` (m).
    pub size_wlh: [f64; 3],
    /// Box → global rotation `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
    /// Velocity xy (m/s, global).
    pub velocity_xy: [f64; 2],
    /// `detection_score`.
    pub score: f64,
    /// `attribute_name` (one of the 8 nuScenes attributes, or `""`).
    pub attribute: String,
}

impl DetectionPrediction {
    /// Converts a lidar-frame box of `sample` (centre, `[l, w, h]`, yaw from lidar +x, velocity)
    /// into the global result fields as SparseDrive's `_format_bbox` does (lidar → ego → global;
    /// velocity `(vx, vy, 0)` rotated along), with mmdet3d's attribute rule
    /// ([`predicted_attribute`]).
    pub fn from_lidar_box(
        sample: &Sample,
        class: DetClass,
        center: [f64; 3],
        size_lwh: [f64; 3],
        yaw: f64,
        velocity: [f64; 2],
        score: f64,
    ) -> Self {
        let l2g = sample.lidar2global();
        let translation = l2g
            .transform_point3(glam::DVec3::from_array(center))
            .to_array();
        let rot = glam::DQuat::from_mat3(&l2g.matrix3) * glam::DQuat::from_rotation_z(yaw);
        let v = l2g.matrix3 * glam::DVec3::new(velocity[0], velocity[1], 0.0);
        let velocity_xy = [v.x, v.y];
        Self {
            class,
            translation,
            size_wlh: [size_lwh[1], size_lwh[0], size_lwh[2]],
            rotation_wxyz: momad_dataloader::geometry::quat_to_wxyz(rot),
            velocity_xy,
            score,
            attribute: predicted_attribute(class, velocity_xy).to_string(),
        }
    }
}

/// mmdet3d's attribute rule for a predicted box: above 0.2 m/s vehicles are `vehicle.moving` and
/// cycles `cycle.with_rider`; at or below it pedestrians are `pedestrian.standing` and buses
/// `vehicle.stopped`; everything else takes [`DetClass::default_attribute`].
pub fn predicted_attribute(class: DetClass, velocity_xy: [f64; 2]) -> &'static str {
    let speed = (velocity_xy[0] * velocity_xy[0] + velocity_xy[1] * velocity_xy[1]).sqrt();
    let vehicle = matches!(
        class,
        DetClass::Car
            | DetClass::ConstructionVehicle
            | DetClass::Bus
            | DetClass::Truck
            | DetClass::Trailer
    );
    if speed > 0.2 {
        if vehicle {
            "vehicle.moving"
        } else if matches!(class, DetClass::Bicycle | DetClass::Motorcycle) {
            "cycle.with_rider"
        } else {
            class.default_attribute()
        }
    } else if class == DetClass::Pedestrian {
        "pedestrian.standing"
    } else if class == DetClass::Bus {
        "vehicle.stopped"
    } else {
        class.default_attribute()
    }
}

/// One evaluated sample: its GT, bicycle racks and predictions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionSample {
    /// Sample token.
    pub token: String,
    /// Translation of the LIDAR_TOP keyframe's ego pose (global).
    pub ego_translation: [f64; 3],
    /// GT boxes (detection classes), in `sample.anns` order.
    pub gt: Vec<DetectionGtBox>,
    /// All bicycle racks annotated in the sample.
    pub bicycle_racks: Vec<BicycleRack>,
    /// Predictions.
    pub predictions: Vec<DetectionPrediction>,
}

impl DetectionSample {
    /// The GT side of an assembled sample (GT boxes of detection classes and its bicycle racks)
    /// with the given predictions.
    ///
    /// `Sample::boxes` holds only annotations with at least one lidar or radar point, so a bicycle
    /// rack without points is missing here while the devkit would still use it for its filter.
    pub fn from_sample(sample: &Sample, predictions: Vec<DetectionPrediction>) -> Self {
        Self {
            token: sample.token.clone(),
            ego_translation: sample.ego2global.translation.to_array(),
            gt: sample
                .boxes
                .iter()
                .filter_map(DetectionGtBox::from_gt_box)
                .collect(),
            bicycle_racks: sample
                .boxes
                .iter()
                .filter(|b| b.category == BICYCLE_RACK_CATEGORY)
                .map(|b| BicycleRack {
                    translation: b.global.translation,
                    size_wlh: b.global.size_wlh,
                    rotation_wxyz: b.global.rotation_wxyz,
                })
                .collect(),
            predictions,
        }
    }
}

/// The five TP errors; `None` where the devkit's value is NaN.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TpErrors {
    /// Mean translation error (m), mATE.
    pub trans_err: Option<f64>,
    /// Mean scale error (1 − IoU), mASE.
    pub scale_err: Option<f64>,
    /// Mean orientation error (rad), mAOE.
    pub orient_err: Option<f64>,
    /// Mean velocity error (m/s), mAVE.
    pub vel_err: Option<f64>,
    /// Mean attribute error (1 − accuracy), mAAE.
    pub attr_err: Option<f64>,
}

impl TpErrors {
    fn from_array(v: [f64; TP_METRIC_COUNT]) -> Self {
        let o = |x: f64| if x.is_nan() { None } else { Some(x) };
        Self {
            trans_err: o(v[TRANS]),
            scale_err: o(v[SCALE]),
            orient_err: o(v[ORIENT]),
            vel_err: o(v[VEL]),
            attr_err: o(v[ATTR]),
        }
    }

    fn to_array(self) -> [f64; TP_METRIC_COUNT] {
        let f = |x: Option<f64>| x.unwrap_or(f64::NAN);
        [
            f(self.trans_err),
            f(self.scale_err),
            f(self.orient_err),
            f(self.vel_err),
            f(self.attr_err),
        ]
    }
}

/// AP of one class at one matching threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThresholdAp {
    /// Matching threshold (m).
    pub dist_th: f64,
    /// Average precision.
    pub ap: f64,
}

/// Per-class results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionClassMetrics {
    /// Class.
    pub class: DetClass,
    /// GT boxes after filtering.
    pub num_gt: usize,
    /// Predictions after filtering.
    pub num_pred: usize,
    /// AP per threshold, in `dist_ths` order.
    pub ap: Vec<ThresholdAp>,
    /// Mean AP over the thresholds (`mean_dist_aps`).
    pub mean_ap: f64,
    /// TP errors at `dist_th_tp`.
    pub tp_errors: TpErrors,
}

/// Summary of the detection evaluation (the devkit's `metrics_summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionMetrics {
    /// Mean AP over all 10 classes (absent classes count 0, as the devkit).
    pub mean_ap: f64,
    /// Mean AP over the classes with at least one GT box after filtering (`None` without any);
    /// absent from results written before it existed ([`DetectionMetrics::mean_ap_over_present`]
    /// recomputes it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_ap_present: Option<f64>,
    /// nuScenes detection score.
    pub nd_score: f64,
    /// Mean TP errors over classes (nanmean).
    pub tp_errors: TpErrors,
    /// `max(0, 1 − err)` per TP metric, in the order trans, scale, orient, vel, attr.
    pub tp_scores: [f64; TP_METRIC_COUNT],
    /// Per-class results in the devkit's class order.
    pub classes: Vec<DetectionClassMetrics>,
    /// Number of evaluated samples.
    pub num_samples: usize,
}

impl DetectionMetrics {
    /// Results of one class.
    pub fn class(&self, class: DetClass) -> Option<&DetectionClassMetrics> {
        self.classes.iter().find(|c| c.class == class)
    }

    /// Mean AP over the classes with GT boxes: the stored value, or computed from the per-class
    /// results for older results.
    pub fn mean_ap_over_present(&self) -> Option<f64> {
        self.mean_ap_present
            .or_else(|| mean_ap_over_present(&self.classes))
    }

    /// Header of the detection summary (`| mAP | mAP present | NDS | … |`).
    pub fn markdown_header() -> &'static str {
        "| mAP | mAP present | NDS | mATE | mASE | mAOE | mAVE | mAAE |\n|---|---|---|---|---|---|---|---|"
    }

    /// One markdown row matching [`DetectionMetrics::markdown_header`].
    pub fn markdown_row(&self) -> String {
        let e = self.tp_errors;
        format!(
            "| {:.3} | {} | {:.3} | {} | {} | {} | {} | {} |",
            self.mean_ap,
            fmt_opt(self.mean_ap_over_present()),
            self.nd_score,
            fmt_opt(e.trans_err),
            fmt_opt(e.scale_err),
            fmt_opt(e.orient_err),
            fmt_opt(e.vel_err),
            fmt_opt(e.attr_err)
        )
    }
}

impl fmt::Display for DetectionMetrics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{}", Self::markdown_header())?;
        writeln!(f, "{}", self.markdown_row())?;
        writeln!(f)?;
        writeln!(f, "| class | AP | ATE | ASE | AOE | AVE | AAE |")?;
        writeln!(f, "|---|---|---|---|---|---|---|")?;
        for c in &self.classes {
            let e = c.tp_errors;
            writeln!(
                f,
                "| {} | {:.3} | {} | {} | {} | {} | {} |",
                c.class.name(),
                c.mean_ap,
                fmt_opt(e.trans_err),
                fmt_opt(e.scale_err),
                fmt_opt(e.orient_err),
                fmt_opt(e.vel_err),
                fmt_opt(e.attr_err)
            )?;
        }
        Ok(())
    }
}

/// Mean AP over the classes with at least one GT box (`None` without any).
pub fn mean_ap_over_present(classes: &[DetectionClassMetrics]) -> Option<f64> {
    let present: Vec<f64> = classes
        .iter()
        .filter(|c| c.num_gt > 0)
        .map(|c| c.mean_ap)
        .collect();
    (!present.is_empty()).then(|| mean(&present))
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.3}"))
        .unwrap_or_else(|| "nan".to_string())
}

/// Validates the devkit's per-box assertions on a prediction.
fn validate_prediction(token: &str, p: &DetectionPrediction) -> Result<(), MetricsError> {
    let check = |field: &'static str, vals: &[f64]| -> Result<(), MetricsError> {
        match vals.iter().find(|v| !v.is_finite()) {
            Some(&value) => Err(MetricsError::NonFinite {
                token: token.to_string(),
                field,
                value,
            }),
            None => Ok(()),
        }
    };
    check("translation", &p.translation)?;
    check("size", &p.size_wlh)?;
    check("rotation", &p.rotation_wxyz)?;
    if p.score.is_nan() {
        return Err(MetricsError::NonFinite {
            token: token.to_string(),
            field: "detection_score",
            value: p.score,
        });
    }
    if p.size_wlh.iter().any(|&s| s <= 0.0) {
        return Err(MetricsError::NonPositiveSize {
            token: token.to_string(),
            size: p.size_wlh,
        });
    }
    validate_attribute(token, &p.attribute)
}

fn validate_attribute(token: &str, name: &str) -> Result<(), MetricsError> {
    if name.is_empty() || ATTRIBUTES.contains(&name) {
        Ok(())
    } else {
        Err(MetricsError::UnknownAttribute {
            token: token.to_string(),
            name: name.to_string(),
        })
    }
}

fn validate_gt(token: &str, g: &DetectionGtBox) -> Result<(), MetricsError> {
    for (field, vals) in [
        ("translation", &g.translation[..]),
        ("size", &g.size_wlh[..]),
        ("rotation", &g.rotation_wxyz[..]),
    ] {
        if let Some(&value) = vals.iter().find(|v| !v.is_finite()) {
            return Err(MetricsError::NonFinite {
                token: token.to_string(),
                field,
                value,
            });
        }
    }
    if g.size_wlh.iter().any(|&s| s <= 0.0) {
        return Err(MetricsError::NonPositiveSize {
            token: token.to_string(),
            size: g.size_wlh,
        });
    }
    validate_attribute(token, g.attribute.as_deref().unwrap_or(""))
}

/// True when a cycle's centre lies inside one of the racks.
fn in_bicycle_rack(class: DetClass, translation: &[f64; 3], racks: &[BicycleRack]) -> bool {
    matches!(class, DetClass::Bicycle | DetClass::Motorcycle)
        && racks
            .iter()
            .any(|r| point_in_box(translation, &r.translation, &r.size_wlh, &r.rotation_wxyz))
}

/// Scale IoU of two aligned boxes (`[w, l, h]`), as the devkit's `scale_iou`.
fn scale_iou(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let inter = a[0].min(b[0]) * a[1].min(b[1]) * a[2].min(b[2]);
    let va = a[0] * a[1] * a[2];
    let vb = b[0] * b[1] * b[2];
    inter / (va + vb - inter)
}

/// The raw TP errors of one match.
fn match_errors(class: DetClass, gt: &DetectionGtBox, pred: &DetectionPrediction) -> Vec<f64> {
    let trans = center_distance(&gt.translation, &pred.translation);
    let vel = match gt.velocity_xy {
        Some(v) => {
            let dx = pred.velocity_xy[0] - v[0];
            let dy = pred.velocity_xy[1] - v[1];
            (dx * dx + dy * dy).sqrt()
        }
        None => f64::NAN,
    };
    let scale = 1.0 - scale_iou(&gt.size_wlh, &pred.size_wlh);
    let period = if class == DetClass::Barrier {
        std::f64::consts::PI
    } else {
        2.0 * std::f64::consts::PI
    };
    let orient = angle_diff(
        quaternion_yaw(&gt.rotation_wxyz),
        quaternion_yaw(&pred.rotation_wxyz),
        period,
    )
    .abs();
    let attr = match gt.attribute.as_deref() {
        None | Some("") => f64::NAN,
        Some(a) => 1.0 - f64::from(u8::from(a == pred.attribute)),
    };
    let mut e = vec![0.0; TP_METRIC_COUNT];
    e[TRANS] = trans;
    e[SCALE] = scale;
    e[ORIENT] = orient;
    e[VEL] = vel;
    e[ATTR] = attr;
    e
}

/// Filtered boxes of one sample.
struct FilteredSample<'a> {
    gt: Vec<&'a DetectionGtBox>,
    preds: Vec<&'a DetectionPrediction>,
}

/// Runs the devkit's detection evaluation.
///
/// # Errors
/// A duplicated sample token, more than `max_boxes_per_sample` predictions in a sample, a
/// non-finite translation/size/rotation or NaN score, a non-positive size, or an unknown attribute
/// name (all of which the devkit asserts on).
pub fn evaluate_detection(
    samples: &[DetectionSample],
    cfg: &DetectionConfig,
) -> Result<DetectionMetrics, MetricsError> {
    validate_samples(samples, cfg)?;
    let filtered = filter_samples(samples, cfg);
    let classes: Vec<DetectionClassMetrics> = DEVKIT_CLASS_ORDER
        .iter()
        .map(|&class| evaluate_class(class, &filtered, cfg))
        .collect();
    let class_means: Vec<f64> = classes.iter().map(|c| c.mean_ap).collect();
    let mean_ap = mean(&class_means);
    let mut tp_mean = [0.0; TP_METRIC_COUNT];
    for (m, v) in tp_mean.iter_mut().enumerate() {
        let per_class: Vec<f64> = classes.iter().map(|c| c.tp_errors.to_array()[m]).collect();
        *v = nanmean(&per_class);
    }
    let mut tp_scores = [0.0; TP_METRIC_COUNT];
    for (s, e) in tp_scores.iter_mut().zip(tp_mean) {
        // `max(0.0, 1.0 - nan)` is 0 in Python (comparisons with NaN are false).
        let score = 1.0 - e;
        *s = if score > 0.0 { score } else { 0.0 };
    }
    let mut score_sum = 0.0;
    for s in tp_scores {
        score_sum += s;
    }
    let nd_score =
        (cfg.mean_ap_weight * mean_ap + score_sum) / (cfg.mean_ap_weight + TP_METRIC_COUNT as f64);
    Ok(DetectionMetrics {
        mean_ap,
        mean_ap_present: mean_ap_over_present(&classes),
        nd_score,
        tp_errors: TpErrors::from_array(tp_mean),
        tp_scores,
        classes,
        num_samples: samples.len(),
    })
}

/// The devkit's input assertions: unique sample tokens, at most `max_boxes_per_sample`
/// predictions, finite and valid boxes.
fn validate_samples(
    samples: &[DetectionSample],
    cfg: &DetectionConfig,
) -> Result<(), MetricsError> {
    let mut seen = BTreeSet::new();
    for s in samples {
        if !seen.insert(s.token.as_str()) {
            return Err(MetricsError::DuplicateSample {
                token: s.token.clone(),
            });
        }
        if s.predictions.len() > cfg.max_boxes_per_sample {
            return Err(MetricsError::TooManyBoxes {
                token: s.token.clone(),
                count: s.predictions.len(),
                max: cfg.max_boxes_per_sample,
            });
        }
        for p in &s.predictions {
            validate_prediction(&s.token, p)?;
        }
        for g in &s.gt {
            validate_gt(&s.token, g)?;
        }
    }
    Ok(())
}

/// The boxes the devkit evaluates: within the class range of the ego, GT with lidar points, none
/// inside a bicycle rack.
fn filter_samples<'a>(
    samples: &'a [DetectionSample],
    cfg: &DetectionConfig,
) -> Vec<FilteredSample<'a>> {
    let range = |c: DetClass| cfg.class_range[c.index()];
    samples
        .iter()
        .map(|s| FilteredSample {
            gt: s
                .gt
                .iter()
                .filter(|g| ego_distance(&g.translation, &s.ego_translation) < range(g.class))
                .filter(|g| g.num_pts != 0)
                .filter(|g| !in_bicycle_rack(g.class, &g.translation, &s.bicycle_racks))
                .collect(),
            preds: s
                .predictions
                .iter()
                .filter(|p| ego_distance(&p.translation, &s.ego_translation) < range(p.class))
                .filter(|p| !in_bicycle_rack(p.class, &p.translation, &s.bicycle_racks))
                .collect(),
        })
        .collect()
}

/// AP per distance threshold and the TP errors of one class.
fn evaluate_class(
    class: DetClass,
    filtered: &[FilteredSample<'_>],
    cfg: &DetectionConfig,
) -> DetectionClassMetrics {
    // Class-filtered views, flattened in sample order then list order.
    let gts: Vec<Vec<&DetectionGtBox>> = filtered
        .iter()
        .map(|f| f.gt.iter().copied().filter(|g| g.class == class).collect())
        .collect();
    let gt_xyz: Vec<Vec<[f64; 3]>> = gts
        .iter()
        .map(|v| v.iter().map(|g| g.translation).collect())
        .collect();
    let npos: usize = gts.iter().map(Vec::len).sum();
    let mut preds: Vec<(usize, &DetectionPrediction)> = Vec::new();
    for (si, f) in filtered.iter().enumerate() {
        preds.extend(
            f.preds
                .iter()
                .filter(|p| p.class == class)
                .map(|p| (si, *p)),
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

    let curve_at = |th: f64| -> DevkitCurve {
        let matched = greedy_match(&order, &match_preds, &gt_xyz, th);
        let records: Vec<MatchRecord> = order
            .iter()
            .zip(&matched)
            .map(|(&pi, m)| {
                let (si, pred) = preds[pi];
                MatchRecord {
                    score: pred.score,
                    errors: m.map(|gi| match_errors(class, gts[si][gi], pred)),
                }
            })
            .collect();
        DevkitCurve::from_matches(&records, npos, TP_METRIC_COUNT)
    };

    let ap: Vec<ThresholdAp> = cfg
        .dist_ths
        .iter()
        .map(|&th| ThresholdAp {
            dist_th: th,
            ap: curve_at(th).average_precision(cfg.min_recall, cfg.min_precision),
        })
        .collect();
    let tp_curve = curve_at(cfg.dist_th_tp);
    let mut errs = [0.0; TP_METRIC_COUNT];
    for (m, e) in errs.iter_mut().enumerate() {
        let forced_nan = match class {
            DetClass::TrafficCone => matches!(m, ATTR | VEL | ORIENT),
            DetClass::Barrier => matches!(m, ATTR | VEL),
            _ => false,
        };
        *e = if forced_nan {
            f64::NAN
        } else {
            tp_curve.tp_error(cfg.min_recall, m)
        };
    }
    let aps: Vec<f64> = ap.iter().map(|a| a.ap).collect();
    DetectionClassMetrics {
        class,
        num_gt: npos,
        num_pred: preds.len(),
        mean_ap: mean(&aps),
        ap,
        tp_errors: TpErrors::from_array(errs),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gt(class: DetClass, x: f64, y: f64) -> DetectionGtBox {
        DetectionGtBox {
            class,
            translation: [x, y, 1.0],
            size_wlh: [2.0, 4.0, 1.5],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
            velocity_xy: Some([1.0, 0.0]),
            attribute: Some("vehicle.moving".to_string()),
            num_pts: 10,
        }
    }

    fn pred(class: DetClass, x: f64, y: f64, score: f64) -> DetectionPrediction {
        DetectionPrediction {
            class,
            translation: [x, y, 1.0],
            size_wlh: [2.0, 4.0, 1.5],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
            velocity_xy: [1.0, 0.0],
            score,
            attribute: "vehicle.moving".to_string(),
        }
    }

    fn sample(
        token: &str,
        gt: Vec<DetectionGtBox>,
        predictions: Vec<DetectionPrediction>,
    ) -> DetectionSample {
        DetectionSample {
            token: token.to_string(),
            ego_translation: [0.0; 3],
            gt,
            bicycle_racks: vec![],
            predictions,
        }
    }

    #[test]
    fn perfect_cars_only_give_ap_one_for_car_and_map_one_tenth() {
        let s = vec![sample(
            "a",
            vec![gt(DetClass::Car, 10.0, 0.0)],
            vec![pred(DetClass::Car, 10.0, 0.0, 0.9)],
        )];
        let m = evaluate_detection(&s, &DetectionConfig::default()).expect("valid input");
        let car = m.class(DetClass::Car).expect("car");
        assert!((car.mean_ap - 1.0).abs() < 1e-12);
        assert!((m.mean_ap - 0.1).abs() < 1e-12);
        // Only cars have GT: the mean over present classes is the car AP.
        assert_eq!(m.mean_ap_present, Some(car.mean_ap));
        let mut old = m.clone();
        old.mean_ap_present = None;
        assert_eq!(old.mean_ap_over_present(), Some(car.mean_ap));
        assert_eq!(car.tp_errors.trans_err, Some(0.0));
        // Missing classes have error 1, cones and barriers NaN where forced.
        let cone = m.class(DetClass::TrafficCone).expect("cone");
        assert_eq!(cone.tp_errors.trans_err, Some(1.0));
        assert_eq!(cone.tp_errors.vel_err, None);
        // mATE = nanmean(0, 1 × 9) = 0.9.
        assert!((m.tp_errors.trans_err.unwrap_or(0.0) - 0.9).abs() < 1e-12);
    }

    #[test]
    fn range_filter_is_strict() {
        // A car at exactly 50 m (30, 40) is dropped on both sides: no GT, so AP is 0.
        let s = vec![sample(
            "a",
            vec![gt(DetClass::Car, 30.0, 40.0)],
            vec![pred(DetClass::Car, 30.0, 40.0, 0.9)],
        )];
        let m = evaluate_detection(&s, &DetectionConfig::default()).expect("valid input");
        let car = m.class(DetClass::Car).expect("car");
        assert_eq!(car.num_gt, 0);
        assert_eq!(car.num_pred, 0);
        assert_eq!(car.mean_ap, 0.0);
    }

    #[test]
    fn bicycle_in_rack_is_filtered() {
        let mut s = sample(
            "a",
            vec![gt(DetClass::Bicycle, 5.0, 5.0)],
            vec![pred(DetClass::Bicycle, 5.0, 5.0, 0.9)],
        );
        s.bicycle_racks.push(BicycleRack {
            translation: [5.0, 5.0, 1.0],
            size_wlh: [3.0, 3.0, 3.0],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
        });
        let m = evaluate_detection(&[s], &DetectionConfig::default()).expect("valid input");
        let b = m.class(DetClass::Bicycle).expect("bicycle");
        assert_eq!((b.num_gt, b.num_pred), (0, 0));
    }

    #[test]
    fn zero_point_gt_is_dropped_and_fp_lowers_ap() {
        let mut hidden = gt(DetClass::Car, 20.0, 0.0);
        hidden.num_pts = 0;
        let s = vec![sample(
            "a",
            vec![gt(DetClass::Car, 10.0, 0.0), hidden],
            vec![
                pred(DetClass::Car, 20.0, 0.0, 0.95),
                pred(DetClass::Car, 10.0, 0.0, 0.9),
            ],
        )];
        let m = evaluate_detection(&s, &DetectionConfig::default()).expect("valid input");
        let car = m.class(DetClass::Car).expect("car");
        assert_eq!(car.num_gt, 1);
        // FP first then TP: rec = [0, 1], prec = [0, 0.5]; interpolated precision rises linearly
        // from 0 at recall 0 to 0.5 at recall 1: p(r) = 0.5 r.
        let expected: f64 = (11..=100)
            .map(|i| (0.5 * (i as f64) * 0.01 - 0.1).max(0.0))
            .sum::<f64>()
            / 90.0
            / 0.9;
        assert!(
            (car.ap[0].ap - expected).abs() < 1e-12,
            "{} vs {}",
            car.ap[0].ap,
            expected
        );
    }

    #[test]
    fn bad_inputs_are_named() {
        let mut p = pred(DetClass::Car, 1.0, 1.0, f64::NAN);
        let s = vec![sample("tok", vec![], vec![p.clone()])];
        assert!(matches!(
            evaluate_detection(&s, &DetectionConfig::default()),
            Err(MetricsError::NonFinite {
                field: "detection_score",
                ..
            })
        ));
        p.score = 0.5;
        p.attribute = "vehicle.flying".to_string();
        let s = vec![sample("tok", vec![], vec![p])];
        assert!(matches!(
            evaluate_detection(&s, &DetectionConfig::default()),
            Err(MetricsError::UnknownAttribute { .. })
        ));
        let s = vec![sample("x", vec![], vec![]), sample("x", vec![], vec![])];
        assert!(matches!(
            evaluate_detection(&s, &DetectionConfig::default()),
            Err(MetricsError::DuplicateSample { .. })
        ));
    }

    #[test]
    fn attribute_rule() {
        assert_eq!(
            predicted_attribute(DetClass::Car, [1.0, 0.0]),
            "vehicle.moving"
        );
        assert_eq!(
            predicted_attribute(DetClass::Car, [0.1, 0.0]),
            "vehicle.parked"
        );
        assert_eq!(
            predicted_attribute(DetClass::Bus, [0.0, 0.0]),
            "vehicle.stopped"
        );
        assert_eq!(
            predicted_attribute(DetClass::Pedestrian, [0.0, 0.0]),
            "pedestrian.standing"
        );
        assert_eq!(
            predicted_attribute(DetClass::Pedestrian, [1.0, 0.0]),
            "pedestrian.moving"
        );
        assert_eq!(
            predicted_attribute(DetClass::Bicycle, [1.0, 0.0]),
            "cycle.with_rider"
        );
        assert_eq!(predicted_attribute(DetClass::Barrier, [1.0, 0.0]), "");
    }
}
