//! The temporal state of one batch slot, carried from one frame of its sequence group to the
//! next (detached), checkpointed by the worker and reset at a new group.

use serde::{Deserialize, Serialize};

use super::instance_bank_state::InstanceBankState;
use super::motion_queue_state::MotionQueueState;
use crate::planner::PlanMemory;

/// Everything the model carries between consecutive frames of one slot: the perception instance
/// banks and, in stage 2, the motion instance queue and the plan memory (previous plan queries,
/// scores, selected plan and ego status). Plain, detached host data; `Default` is always the
/// state at the start of a sequence group.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SlotState {
    /// Detection instance bank.
    pub det_bank: InstanceBankState,
    /// Map instance bank.
    pub map_bank: InstanceBankState,
    /// Motion instance memory queue (stage 2), `None` at the start of a group.
    #[serde(default)]
    pub motion_queue: Option<MotionQueueState>,
    /// Plan memory (stage 2).
    #[serde(default)]
    pub plan: PlanMemory,
}

impl SlotState {
    /// The state at the start of a sequence group.
    pub fn new_group() -> Self {
        Self::default()
    }
}
