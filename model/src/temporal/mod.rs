//! Temporal propagation: instance banks, the motion instance queue and the per-slot state value
//! (whose plan memory, [`crate::planner::PlanMemory`], belongs to the planner).

pub mod instance_bank;
pub mod instance_bank_state;
pub mod motion_queue_state;
pub mod slot_state;

pub use instance_bank::{AnchorKind, InstanceBank, InstanceBankConfig, TemporalInstances};
pub use instance_bank_state::{CachedInstances, InstanceBankState};
pub use motion_queue_state::MotionQueueState;
pub use slot_state::SlotState;
