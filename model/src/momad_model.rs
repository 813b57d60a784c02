//! The top-level model. Stage 1 is perception only; stage 2 adds a
//! `motion_planning: Option<MotionPlanningHead>` field here (Burn derives modules for `Option`),
//! reading [`PerceptionOutput`] (det/map instance features, anchor embeddings, the det anchor
//! encoder on [`crate::head::DetHead`], the det temporal mask and the packed features) and
//! extending [`SlotState`] with its queue and previous plan.

use burn::prelude::*;

use crate::error::InputError;
use crate::model_input::ModelInput;
use crate::perception::{Perception, PerceptionConfig, PerceptionOutput};
use crate::temporal::SlotState;

/// Configuration of a [`MomadModel`].
#[derive(Debug, Clone)]
pub struct MomadModelConfig {
    /// Perception (and the model section it holds).
    pub perception: PerceptionConfig,
}

/// MomAD.
#[derive(Module, Debug)]
pub struct MomadModel {
    /// Sparse perception.
    pub perception: Perception,
}

/// Outputs of [`MomadModel::forward`].
#[derive(Debug, Clone)]
pub struct MomadOutput {
    /// Perception outputs.
    pub perception: PerceptionOutput,
    /// New temporal state per slot (detached host data).
    pub states: Vec<SlotState>,
}

impl MomadModelConfig {
    /// Builds the model.
    pub fn init(&self, device: &Device) -> MomadModel {
        MomadModel {
            perception: self.perception.init(device),
        }
    }
}

impl MomadModel {
    /// One forward pass over a batch of slots.
    ///
    /// # Shapes
    /// - input: see [`ModelInput`]
    ///
    /// # Errors
    /// [`InputError`] when shapes or per-slot vectors do not fit the model.
    pub fn forward(
        &self,
        input: &ModelInput,
        states: &[SlotState],
    ) -> Result<MomadOutput, InputError> {
        let (perception, states) = self.perception.forward(input, states)?;
        Ok(MomadOutput { perception, states })
    }
}
