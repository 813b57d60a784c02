//! Temporal propagation: instance banks and the per-slot state value.

pub mod instance_bank;
pub mod instance_bank_state;
pub mod slot_state;

pub use instance_bank::{AnchorKind, InstanceBank, InstanceBankConfig, TemporalInstances};
pub use instance_bank_state::{CachedInstances, InstanceBankState};
pub use slot_state::SlotState;
