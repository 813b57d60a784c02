//! MomAD's momentum-aware planning (paper §3): the `[planner]` config, Topological Trajectory
//! Matching, the Momentum Planning Interactor, the plan heads and SparseDrive's collision-aware
//! selection.

pub mod collision_rescore;
pub mod mpi;
pub mod plan_head;
pub mod planner_config;
pub mod ttm;

pub use mpi::{MomentumPlanningInteractor, MomentumPlanningInteractorConfig, PlanHistory};
pub use plan_head::{EGO_STATUS_DIMS, PlanHead, PlanHeadConfig, PlanHeadOutput};
pub use planner_config::{
    EgoVelocity, MpiFusion, PlanAnchoring, PlannerConfig, PlannerLossSection, PlannerVariant,
    QueueValues, TtmDistance,
};
