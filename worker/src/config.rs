//! `[train]` and `[comm]`: the user-facing sections the worker owns (stepping, optimiser,
//! schedule, checkpoints; collective and supervision timeouts).

use std::path::PathBuf;

use momad_dataloader::config::ConfigValueError;
use serde::{Deserialize, Serialize};

/// `[train]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// 1 = perception (detection + map), 2 = joint (perception + motion + planning); read
    /// through [`Stage`](crate::stage::Stage).
    pub stage: u8,
    /// Optimiser steps to run.
    pub steps: u64,
    /// Batch slots per worker (the global batch is `world_size × batch`).
    pub batch: usize,
    /// Worker processes.
    pub world_size: usize,
    /// Seed of initialisation, sampling, augmentation and noise.
    pub seed: u64,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Learning-rate multiplier of the image backbone.
    pub backbone_lr_mult: f64,
    /// Linear warm-up steps.
    pub warmup_steps: u64,
    /// Warm-up starts at `lr × warmup_start_ratio`.
    pub warmup_start_ratio: f64,
    /// Cosine annealing ends at `lr × min_lr_ratio`.
    pub min_lr_ratio: f64,
    /// Gradient clipping by the global L2 norm (0 disables).
    pub grad_clip: f64,
    /// Write a checkpoint every N steps (0: only at the end).
    pub checkpoint_every: u64,
    /// Checkpoints to keep (older ones are deleted).
    pub keep_checkpoints: usize,
    /// Restarts of all workers from the last checkpoint after a failure.
    pub max_restarts: usize,
    /// Stop after this many consecutive skipped (non-finite) steps.
    pub max_consecutive_nonfinite: u32,
    /// Compare a hash of every rank's parameters every N steps (0 disables).
    pub param_hash_every: u64,
    /// Stage-2 initialisation: a stage-1 run directory or checkpoint directory.
    pub init_from: Option<PathBuf>,
    /// Anchor file (`momad data kmeans`); when absent, k-means anchors are computed from the
    /// training split into the run directory.
    pub anchors: Option<PathBuf>,
    /// Backend of every worker (training and evaluation): `"flex"` (CPU, default), `"wgpu"`,
    /// `"tch-cpu"`, `"tch-cuda"`, `"cuda"`; all but flex need their cargo feature.
    pub device: crate::backend_device::DeviceChoice,
    /// GPUs of a GPU device: rank `r` uses `gpus[r mod len]`; empty = GPU `r mod n` of the `n`
    /// visible ones.
    pub gpus: Vec<usize>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            stage: 1,
            steps: 100,
            batch: 1,
            world_size: 2,
            seed: 0,
            lr: 4e-4,
            weight_decay: 1e-3,
            backbone_lr_mult: 0.5,
            warmup_steps: 20,
            warmup_start_ratio: 1.0 / 3.0,
            min_lr_ratio: 1e-3,
            grad_clip: 25.0,
            checkpoint_every: 50,
            keep_checkpoints: 3,
            max_restarts: 0,
            max_consecutive_nonfinite: 5,
            param_hash_every: 10,
            init_from: None,
            anchors: None,
            device: crate::backend_device::DeviceChoice::Flex,
            gpus: Vec::new(),
        }
    }
}

impl TrainConfig {
    /// Global batch size.
    pub fn global_batch(&self) -> usize {
        self.world_size * self.batch
    }

    /// Checks value ranges (`train.stage` and `train.init_from` are checked together with
    /// `[planner]` by [`Stage::resolve`](crate::stage::Stage::resolve)).
    ///
    /// # Errors
    /// The first out-of-range value, naming its full key.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        if self.steps == 0 {
            return Err(ConfigValueError::new("train.steps", "must be >= 1", 0));
        }
        if self.batch == 0 {
            return Err(ConfigValueError::new("train.batch", "must be >= 1", 0));
        }
        if !(1..=64).contains(&self.world_size) {
            return Err(ConfigValueError::new(
                "train.world_size",
                "must be in 1..=64",
                self.world_size,
            ));
        }
        for (key, v) in [
            ("train.lr", self.lr),
            ("train.backbone_lr_mult", self.backbone_lr_mult),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ConfigValueError::new(key, "must be > 0", v));
            }
        }
        if !(self.weight_decay >= 0.0) {
            return Err(ConfigValueError::new(
                "train.weight_decay",
                "must be >= 0",
                self.weight_decay,
            ));
        }
        for (key, v) in [
            ("train.warmup_start_ratio", self.warmup_start_ratio),
            ("train.min_lr_ratio", self.min_lr_ratio),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(ConfigValueError::new(key, "must be in [0, 1]", v));
            }
        }
        if !(self.grad_clip >= 0.0) {
            return Err(ConfigValueError::new(
                "train.grad_clip",
                "must be >= 0 (0 disables)",
                self.grad_clip,
            ));
        }
        if self.keep_checkpoints == 0 {
            return Err(ConfigValueError::new(
                "train.keep_checkpoints",
                "must be >= 1",
                0,
            ));
        }
        if self.max_consecutive_nonfinite == 0 {
            return Err(ConfigValueError::new(
                "train.max_consecutive_nonfinite",
                "must be >= 1",
                0,
            ));
        }
        if !self.device.compiled() {
            return Err(ConfigValueError::new(
                "train.device",
                &format!(
                    "needs momad built with the `{}` cargo feature (this build has: {})",
                    self.device.feature().unwrap_or("flex"),
                    crate::backend_device::DeviceChoice::built()
                ),
                self.device,
            ));
        }
        Ok(())
    }
}

/// `[comm]`: collective and supervision timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommConfig {
    /// A collective that waits longer than this for a peer fails (s).
    pub collective_timeout_s: f64,
    /// Workers send a heartbeat this often (s).
    pub heartbeat_interval_s: f64,
    /// The coordinator declares a worker hung after this long without a heartbeat (s).
    pub heartbeat_timeout_s: f64,
    /// Workers must report ready within this long after launch (s).
    pub startup_timeout_s: f64,
    /// Step watchdog: the job fails, naming the rank that is not waiting for its peers, when no
    /// step finishes for this long (s). 0 = automatic: `max(60 s, 20 × the median step time)`,
    /// and 600 s until the first step of a launch has finished.
    pub step_timeout_s: f64,
}

impl CommConfig {
    /// The step watchdog's limit given the median step time so far (`None` before any step).
    pub fn step_timeout(&self, median_step_s: Option<f64>) -> f64 {
        if self.step_timeout_s > 0.0 {
            return self.step_timeout_s;
        }
        median_step_s.map_or(600.0, |m| (20.0 * m).max(60.0))
    }
}

impl Default for CommConfig {
    fn default() -> Self {
        Self {
            collective_timeout_s: 120.0,
            heartbeat_interval_s: 0.5,
            heartbeat_timeout_s: 10.0,
            startup_timeout_s: 600.0,
            step_timeout_s: 0.0,
        }
    }
}

impl CommConfig {
    /// Checks value ranges.
    ///
    /// # Errors
    /// The first out-of-range value, naming its full key.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        for (key, v) in [
            ("comm.collective_timeout_s", self.collective_timeout_s),
            ("comm.heartbeat_interval_s", self.heartbeat_interval_s),
            ("comm.heartbeat_timeout_s", self.heartbeat_timeout_s),
            ("comm.startup_timeout_s", self.startup_timeout_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(ConfigValueError::new(key, "must be > 0 seconds", v));
            }
        }
        if !(self.step_timeout_s >= 0.0 && self.step_timeout_s.is_finite()) {
            return Err(ConfigValueError::new(
                "comm.step_timeout_s",
                "must be >= 0 seconds (0 = automatic)",
                self.step_timeout_s,
            ));
        }
        if self.heartbeat_timeout_s <= self.heartbeat_interval_s * 2.0 {
            return Err(ConfigValueError::new(
                "comm.heartbeat_timeout_s",
                "must exceed twice comm.heartbeat_interval_s",
                self.heartbeat_timeout_s,
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        TrainConfig::default().validate().unwrap();
        CommConfig::default().validate().unwrap();
    }

    #[test]
    fn errors_name_the_key_and_value() {
        let c = TrainConfig {
            batch: 0,
            ..TrainConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "train.batch must be >= 1, got 0"
        );
        let c = TrainConfig {
            stage: 2,
            ..TrainConfig::default()
        };
        assert!(
            crate::stage::Stage::resolve(&c, &momad_model::PlannerConfig::default())
                .unwrap_err()
                .to_string()
                .starts_with("train.init_from must name")
        );
        let c = CommConfig {
            heartbeat_timeout_s: 0.5,
            ..CommConfig::default()
        };
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("comm.heartbeat_timeout_s")
        );
    }
}

/// The sections a worker process needs, written by the coordinator as `worker.json` in the run
/// directory (the full resolved config is `config.toml` next to it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkerConfig {
    /// `[data]`.
    pub data: momad_dataloader::config::DataConfig,
    /// `[model]`.
    pub model: momad_model::ModelConfig,
    /// `[train]`.
    pub train: TrainConfig,
    /// `[comm]`.
    pub comm: CommConfig,
    /// `[planner]` (read when `train.stage = 2`).
    #[serde(default)]
    pub planner: momad_model::PlannerConfig,
}

impl WorkerConfig {
    /// What this run trains.
    ///
    /// # Errors
    /// `train.stage` other than 1 or 2, or stage 2 without `train.init_from` (the coordinator
    /// validated the config, so a worker only sees this for a hand-edited `worker.json`).
    pub fn stage(&self) -> Result<crate::stage::Stage<'_>, ConfigValueError> {
        crate::stage::Stage::resolve(&self.train, &self.planner)
    }
}
