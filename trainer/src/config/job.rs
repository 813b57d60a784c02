//! [`JobConfig`]: every section of an experiment, composed from the crates that own them.

use momad_dataloader::config::{ConfigValueError, DataConfig};
use momad_model::{ModelConfig, PlannerConfig};
use momad_worker::config::{CommConfig, TrainConfig};
use momad_worker::stage::Stage;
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
    /// `[planner]`: the motion–planning head and MomAD's variants (stage 2; a stage-1 config
    /// that sets any of it is refused, since it would be ignored).
    pub planner: PlannerConfig,
}

impl JobConfig {
    /// Validates every section.
    ///
    /// # Errors
    /// The first invalid value, naming its full key.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        self.data.validate()?;
        self.model.validate()?;
        self.train.validate()?;
        self.comm.validate()?;
        self.eval.validate()?;
        self.planner.validate()?;
        match self.stage()? {
            Stage::Joint { planner, .. } => planner.check_fits(&self.model)?,
            Stage::Perception => {
                if let Some((key, value)) =
                    first_difference(&self.planner, &PlannerConfig::default())
                {
                    return Err(ConfigValueError::new(
                        &format!("planner.{key}"),
                        "is set, but train.stage = 1 does not train a planner (remove it, or \
                         set train.stage = 2)",
                        value,
                    ));
                }
            }
        }
        Ok(())
    }

    /// What this experiment trains.
    ///
    /// # Errors
    /// `train.stage` other than 1 or 2, or stage 2 without `train.init_from`.
    pub fn stage(&self) -> Result<Stage<'_>, ConfigValueError> {
        Stage::resolve(&self.train, &self.planner)
    }
}

/// The first key (dotted, below the section) whose value differs between `a` and `b`, with
/// `a`'s value.
fn first_difference<T: Serialize>(a: &T, b: &T) -> Option<(String, String)> {
    let (Ok(toml::Value::Table(a)), Ok(toml::Value::Table(b))) =
        (toml::Value::try_from(a), toml::Value::try_from(b))
    else {
        return None;
    };
    differing_key(&a, &b)
}

fn differing_key(a: &toml::Table, b: &toml::Table) -> Option<(String, String)> {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    keys.into_iter().find_map(|k| match (a.get(k), b.get(k)) {
        (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
            differing_key(x, y).map(|(sub, v)| (format!("{k}.{sub}"), v))
        }
        (x, y) => (x != y).then(|| {
            let shown = x.map_or_else(|| "nothing".to_string(), ToString::to_string);
            (k.clone(), shown)
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<JobConfig, String> {
        crate::config::load_str("t.toml", text, &[])
            .map(|r| r.config)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_planner_setting_in_stage_one_is_refused_naming_its_key() {
        load("[train]\nstage = 1").unwrap();
        let err = load("[train]\nstage = 1\n[planner]\nhistory_frames = 3").unwrap_err();
        assert!(
            err.contains("planner.history_frames is set, but train.stage = 1"),
            "{err}"
        );
        assert!(err.ends_with("got 3"), "{err}");
        let joint = load(
            "[train]\nstage = 2\ninit_from = \"runs/s1\"\n[planner]\npreset = \"tiny\"\nhistory_frames = 3",
        )
        .unwrap();
        assert!(matches!(
            joint.stage(),
            Ok(Stage::Joint { planner, .. }) if planner.history_frames == 3
        ));
    }
}
