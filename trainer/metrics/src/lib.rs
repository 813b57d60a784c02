//! `momad-metrics`: the evaluation metrics of momad — plain functions over trajectories and
//! boxes, with serde-serialisable results and markdown rows in the MomAD paper's table layout.
//! No Burn types; the trainer re-exports this crate as `momad_trainer::metrics`.
//!
//! | family | module | what it reproduces |
//! |---|---|---|
//! | planning L2 / collision / TPC | [`planning`], [`collision`], [`collision_gt`], [`tpc`], [`horizon_series`] | MomAD's `planning_eval_roboAD.py` (VAD/SparseDrive running-mean and UniAD at-horizon protocols), TPC as the paper defines it and as the released code computes it |
//! | detection mAP / NDS | [`detection`], [`detection_results`] | nuscenes-devkit 1.2.0 `detection_cvpr_2019`, rule for rule; the devkit's result JSON |
//! | online-mapping AP | [`map_ap`] | SparseDrive's / MapTR's Chamfer AP at 0.5 / 1.0 / 1.5 m |
//! | motion minADE / minFDE / MR / EPA | [`motion`] | SparseDrive's UniAD-style motion evaluator |
//! | yardsticks and diagnostics | [`constant_velocity`], [`command_mean`], [`plan_diagnostics`], [`scene_bootstrap`], [`detection_band`] | reference planners, oracle selection / mode histogram / speed R², bootstrap intervals over scenes, AP by distance band |
//!
//! Frames: planning works in each sample's lidar frame (x right, y forward, `docs/frames.md`);
//! detection and motion matching in the global frame, as the devkit; map AP in the lidar frame.
//!
//! Interpretation choices (each documented in its module):
//! - **TPC** ([`tpc`]): the paper's formula is read as the mean per-step Euclidean distance
//!   between the current plan and the previous frame's plan moved into the current frame, on the
//!   overlapping steps (current `k` ↔ previous `k + 1`), per scene; the released code's
//!   index-aligned, untransformed, list-order variant is reported beside it.
//! - **Map AP** ([`map_ap`]): nearest-GT-only matching with an inclusive threshold and mmdet's
//!   `'area'` AP over the precision envelope, as SparseDrive/MapTR.

#![warn(missing_docs)]

pub mod collision;
pub mod collision_gt;
pub mod command_mean;
pub mod constant_velocity;
pub mod detection;
pub mod detection_band;
pub mod detection_results;
pub mod devkit_curve;
pub mod greedy_matching;
pub mod horizon_series;
pub mod map_ap;
pub mod metrics_error;
pub mod motion;
pub mod numpy_compat;
pub mod paper_tables;
pub mod plan_diagnostics;
pub mod planning;
pub mod scene_bootstrap;
#[cfg(any(test, feature = "testkit"))]
pub mod test_samples;
pub mod tpc;

pub use collision::BevBox;
pub use collision_gt::{CollisionGt, collision_gt_from_samples};
pub use command_mean::CommandMean;
pub use constant_velocity::{constant_velocity_plan, constant_velocity_plans};
pub use detection::{
    BicycleRack, DetectionConfig, DetectionGtBox, DetectionMetrics, DetectionPrediction,
    DetectionSample, evaluate_detection,
};
pub use detection_band::{DISTANCE_BANDS_M, DetectionBand, evaluate_detection_bands};
pub use detection_results::{
    DetectionResultsMeta, detection_results_json, write_detection_results,
};
pub use horizon_series::{HorizonSeries, Protocol};
pub use map_ap::{MapLine, MapMetrics, MapPrediction, MapSample, evaluate_map};
pub use metrics_error::MetricsError;
pub use motion::{
    MotionConfig, MotionGt, MotionMetrics, MotionPrediction, MotionSample, evaluate_motion,
};
pub use paper_tables::{table3_header, table3_row};
pub use plan_diagnostics::{PlanChoice, PlanDiagnostics};
pub use planning::{
    PlanningFrame, PlanningMetrics, PlanningOutcome, evaluate_planning, evaluate_planning_samples,
    planning_frames, planning_outcomes,
};
pub use scene_bootstrap::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Interval, PlanningIntervals, ScenePlanningSums,
    bootstrap_intervals, paired_difference, scene_planning_sums,
};
pub use tpc::TpcVariant;
