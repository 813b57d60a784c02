//! [`MomadOutput`]: what one forward pass of the model returns (its own file so the decoders and
//! losses that read it do not depend on the model).

use crate::motion::MotionPlanningOutput;
use crate::perception::PerceptionOutput;
use crate::temporal::SlotState;

/// Outputs of [`crate::MomadModel::forward`].
#[derive(Debug, Clone)]
pub struct MomadOutput {
    /// Perception outputs.
    pub perception: PerceptionOutput,
    /// Motion and planning outputs (stage 2).
    pub motion_planning: Option<MotionPlanningOutput>,
    /// New temporal state per slot (detached host data).
    pub states: Vec<SlotState>,
}
