//! [`Stage`]: what a run trains, the one reading of `train.stage`, `train.init_from` and
//! `[planner]` together.

use std::path::Path;

use momad_dataloader::config::ConfigValueError;
use momad_model::PlannerConfig;

use crate::config::TrainConfig;

/// What a run trains. Built only by [`Stage::resolve`], so a joint run without the stage-1
/// weights it starts from cannot be held, and code that needs the planner gets it from the
/// stage rather than from a `stage == 2` test beside an always-present `[planner]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stage<'a> {
    /// Stage 1: detection and online mapping (`[planner]` is not read).
    Perception,
    /// Stage 2: perception, motion and planning, initialised from a stage-1 run.
    Joint {
        /// The motion–planning head and MomAD's variants.
        planner: &'a PlannerConfig,
        /// The stage-1 run directory, checkpoint folder or weights file.
        init_from: &'a Path,
    },
}

impl<'a> Stage<'a> {
    /// The stage of `train` with `planner` as its `[planner]` section.
    ///
    /// # Errors
    /// `train.stage` other than 1 or 2, or stage 2 without `train.init_from`.
    pub fn resolve(
        train: &'a TrainConfig,
        planner: &'a PlannerConfig,
    ) -> Result<Self, ConfigValueError> {
        match (train.stage, train.init_from.as_deref()) {
            (1, _) => Ok(Self::Perception),
            (2, Some(init_from)) => Ok(Self::Joint { planner, init_from }),
            (2, None) => Err(ConfigValueError::new(
                "train.init_from",
                "must name the stage-1 run or checkpoint directory when train.stage = 2",
                "nothing",
            )),
            (other, _) => Err(ConfigValueError::new(
                "train.stage",
                "must be 1 or 2",
                other,
            )),
        }
    }

    /// The planner a joint run trains; `None` in stage 1.
    pub fn planner(self) -> Option<&'a PlannerConfig> {
        match self {
            Self::Perception => None,
            Self::Joint { planner, .. } => Some(planner),
        }
    }

    /// The stage's number as written in `train.stage`.
    pub fn number(self) -> u8 {
        match self {
            Self::Perception => 1,
            Self::Joint { .. } => 2,
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    #[test]
    fn resolves_each_stage_and_refuses_what_cannot_run() {
        let planner = PlannerConfig::default();
        let mut train = TrainConfig::default();
        assert_eq!(Stage::resolve(&train, &planner), Ok(Stage::Perception));
        assert_eq!(Stage::Perception.planner(), None);

        train.stage = 2;
        let err = Stage::resolve(&train, &planner).unwrap_err();
        assert_eq!(err.key, "train.init_from");

        train.init_from = Some(PathBuf::from("runs/stage1"));
        let joint = Stage::resolve(&train, &planner).unwrap();
        assert_eq!(joint.planner(), Some(&planner));
        assert_eq!(joint.number(), 2);
        assert!(
            matches!(joint, Stage::Joint { init_from, .. } if init_from == Path::new("runs/stage1"))
        );

        train.stage = 3;
        assert_eq!(
            Stage::resolve(&train, &planner).unwrap_err().key,
            "train.stage"
        );
    }
}
