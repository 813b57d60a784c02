//! `momad-model`: the Burn modules of MomAD — sparse perception (ResNet + FPN backbone,
//! deformable feature aggregation, detection and map heads with temporal instance banks, robust
//! instance denoising), motion prediction and momentum-aware planning (instance memory queue,
//! Topological Trajectory Matching, Momentum Planning Interactor), their losses and Hungarian
//! matching, prediction decoding, anchor files and k-means, and model description / benchmark
//! helpers.
//!
//! Modules carry no backend type parameter (Burn 0.22): the backend is the [`burn::prelude::Device`]
//! passed to every `FooConfig::init`. Temporal state is a value ([`SlotState`]) passed into
//! and out of the forward pass; no module holds hidden state. The model never reads dataset
//! metadata and knows nothing about processes or parallelism.
#![warn(missing_docs)]

pub mod anchor_set;
pub mod backbone;
pub mod bench;
pub mod camera_rig;
pub mod config;
pub mod denoise;
pub mod describe;
pub mod dfa;
pub mod error;
pub mod frame_meta;
pub mod head;
pub mod host;
pub mod kmeans;
pub mod loss;
pub mod model_input;
pub mod momad_model;
pub mod momad_output;
pub mod motion;
pub mod nn;
pub mod param_init;
pub mod parity;
pub mod perception;
pub mod planner;
pub mod prediction;
pub mod stage_two_targets;
pub mod targets;
pub mod temporal;

pub use anchor_set::{AnchorSet, AnchorTensor};
pub use bench::{
    AggregationHead, AggregationReport, BenchConfig, BenchReport, bench_aggregation, bench_model,
};
pub use config::{DenoiseTarget, ModelConfig, NormKind, Preset};
pub use describe::describe;
pub use error::{AnchorError, ConfigValueError, InputError};
pub use frame_meta::FrameMeta;
pub use model_input::ModelInput;
pub use momad_model::{MomadModel, MomadModelConfig, MomadOutput};
pub use perception::{Perception, PerceptionConfig, PerceptionOutput};
pub use planner::PlanMemory;
pub use planner::{
    EgoVelocity, MpiFusion, PlanAnchoring, PlannerConfig, PlannerVariant, QueueValues, TtmDistance,
};
pub use prediction::{
    DetectedBox, FramePrediction, MapPolyline, MotionForecast, PlanPrediction, PredictOptions,
};
pub use stage_two_targets::{AgentFutures, EgoTarget, StageTwoCounts, StageTwoTargets};
pub use targets::{
    CenterTargets, DepthTargets, DetTargets, MapTargets, NumPositives, StageOneTargets,
};
pub use temporal::{InstanceBankState, MotionQueueState, SlotState};

/// Serialises tests that seed or draw from the backend's global RNG (flex has one per process,
/// and the test harness runs tests in parallel threads).
#[cfg(test)]
pub(crate) fn rng_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
