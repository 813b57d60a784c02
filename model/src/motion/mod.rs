//! Motion prediction and the motion–planning head (spec §1.6): ego instance, instance memory
//! queue, mode queries, the decoder layers and the refinement; the head also runs MomAD's TTM
//! and MPI ([`crate::planner`]).

pub mod ego_encoder;
pub mod instance_queue;
pub mod mode_query_encoder;
pub mod motion_planning_head;
pub mod motion_planning_layer;
pub mod motion_refinement;
pub mod regression_branch;
pub mod sine_embedding;

pub use ego_encoder::{EgoFeatureEncoder, EgoFeatureEncoderConfig};
pub use mode_query_encoder::{ModeQueryEncoder, ModeQueryEncoderConfig};
pub use motion_planning_head::{
    MotionPlanningHead, MotionPlanningHeadConfig, MotionPlanningInput, MotionPlanningOutput,
};
pub use motion_planning_layer::{MotionPlanningLayer, MotionPlanningLayerConfig};
pub use motion_refinement::{MotionPrediction, MotionRefinement, MotionRefinementConfig};
pub use regression_branch::{RegressionBranch, RegressionBranchConfig};
