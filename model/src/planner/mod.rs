//! MomAD's momentum-aware planning (paper §3): the `[planner]` config, Topological Trajectory
//! Matching, the Momentum Planning Interactor, the plan heads and SparseDrive's collision-aware
//! selection, and the per-slot plan memory they carry from frame to frame.

pub mod collision_rescore;
pub mod mpi;
pub mod plan_head;
pub mod plan_memory;
pub mod planner_config;
pub mod ttm;

pub use mpi::{MomentumPlanningInteractor, MomentumPlanningInteractorConfig, PlanHistory};
pub use plan_head::{EGO_STATUS_DIMS, PlanHead, PlanHeadConfig, PlanHeadOutput};
pub use plan_memory::{
    PackedPlanHistory, PlanMemory, PlanQueries, PreviousPlan, pack_plan_history,
};
pub use planner_config::{
    EgoVelocity, MpiFusion, PlanAnchoring, PlannerConfig, PlannerLossSection, PlannerVariant,
    QueueValues, TtmDistance,
};
