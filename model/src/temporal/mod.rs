//! Temporal propagation: instance banks, the motion instance queue, the plan memory and the
//! per-slot state value.

pub mod instance_bank;
pub mod instance_bank_state;
pub mod motion_queue_state;
pub mod plan_memory;
pub mod slot_state;

pub use instance_bank::{AnchorKind, InstanceBank, InstanceBankConfig, TemporalInstances};
pub use instance_bank_state::{CachedInstances, InstanceBankState};
pub use motion_queue_state::MotionQueueState;
pub use plan_memory::{PlanMemory, PlanQueries, PreviousPlan};
pub use slot_state::SlotState;
