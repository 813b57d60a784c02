//! Matching and losses.

pub mod center_loss;
pub mod depth_loss;
pub mod det_loss;
pub mod focal;
pub mod hungarian;
pub mod map_loss;
pub mod motion_loss;
pub mod planning_loss;
pub mod stage_one_loss;
pub mod stage_two_loss;

pub use hungarian::assign_min_cost;
pub use stage_one_loss::{LossTerm, StageOneLossOutput, stage_one_loss};
pub use stage_two_loss::{StageTwoLossOutput, stage_two_loss};
