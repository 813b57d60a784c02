//! [`JobConfig`]: every section of an experiment, composed from the crates that own them.

use momad_dataloader::config::{ConfigValueError, DataConfig};
use momad_model::{ModelConfig, PlannerConfig};
use momad_worker::config::{CommConfig, TrainConfig};
use serde::{Deserialize, Serialize};

/// `[eval]`: evaluation settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Rescore plans that collide with detected agents (SparseDrive's collision-aware decode).
    pub collision_rescore: bool,
    /// Minimum detection score exported / used for motion evaluation.
    pub score_threshold: f64,
    /// Evaluate the Turning split as well as the validation split.
    pub turning: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            collision_rescore: true,
            score_threshold: 0.2,
            turning: true,
        }
    }
}

impl EvalConfig {
    /// Checks value ranges.
    ///
    /// # Errors
    /// The first out-of-range value, naming its full key.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        if !(0.0..=1.0).contains(&self.score_threshold) {
            return Err(ConfigValueError::new(
                "eval.score_threshold",
                "must be in [0, 1]",
                self.score_threshold,
            ));
        }
        Ok(())
    }
}

/// An invalid value of a resolved config; both kinds name the full key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidConfig {
    /// A `[data]`, `[train]`, `[comm]` or `[eval]` value.
    #[error(transparent)]
    Value(#[from] ConfigValueError),
    /// A `[model]` or `[planner]` value, or a planner that does not fit the model.
    #[error(transparent)]
    Model(#[from] momad_model::ConfigError),
}

/// A whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct JobConfig {
    /// A config file this one extends (path relative to this file). Resolved and dropped by the
    /// loader; always absent in a resolved config.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extends: Option<String>,
    /// `[data]`.
    pub data: DataConfig,
    /// `[model]`.
    pub model: ModelConfig,
    /// `[train]`.
    pub train: TrainConfig,
    /// `[comm]`.
    pub comm: CommConfig,
    /// `[eval]`.
    pub eval: EvalConfig,
    /// `[planner]`: the motion–planning head and MomAD's variants (stage 2; stage 1 ignores
    /// it).
    pub planner: PlannerConfig,
}

impl JobConfig {
    /// Validates every section.
    ///
    /// # Errors
    /// The first invalid value, naming its full key.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        self.data.validate()?;
        self.model.validate()?;
        self.train.validate()?;
        self.comm.validate()?;
        self.eval.validate()?;
        self.planner.validate()?;
        if self.train.stage == 2 {
            self.planner.check_fits(&self.model)?;
        }
        Ok(())
    }
}
