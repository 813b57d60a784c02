//! The temporal state of one batch slot, carried from one frame of its sequence group to the
//! next (detached), checkpointed by the worker and reset at a new group.

use serde::{Deserialize, Serialize};

use super::instance_bank_state::InstanceBankState;

/// Everything the model carries between consecutive frames of one slot. Stage 2 (motion and
/// planning) extends this struct with its instance queue and previous plan queries, scores and
/// plan; `Default` is always the state at the start of a sequence group.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SlotState {
    /// Detection instance bank.
    pub det_bank: InstanceBankState,
    /// Map instance bank.
    pub map_bank: InstanceBankState,
}

impl SlotState {
    /// The state at the start of a sequence group.
    pub fn new_group() -> Self {
        Self::default()
    }
}
