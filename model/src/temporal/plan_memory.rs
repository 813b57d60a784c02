//! The per-slot plan memory of MomAD: the previous frames' plan queries and scores (what the
//! Momentum Planning Interactor reads) and the previous selected plan (what Topological
//! Trajectory Matching compares against), with the predicted ego status.

use serde::{Deserialize, Serialize};

use crate::frame_meta::FrameMeta;

/// The K plan queries and scores of one past frame (the base plan head's, detached).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanQueries {
    /// Row-major `[K, D]` plan queries.
    pub queries: Vec<f32>,
    /// `[K]` classification logits.
    pub scores: Vec<f32>,
}

/// The plan reported in a slot's previous frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreviousPlan {
    /// The frame the plan was made in (its lidar frame holds the trajectory).
    pub frame: FrameMeta,
    /// The selected trajectory, cumulative positions `[T][x, y]`.
    pub trajectory: Vec<[f32; 2]>,
    /// The predicted ego status (10 values; index 6 is the forward speed).
    pub ego_status: Vec<f32>,
}

/// Plan memory of one slot. `Default` is the state at the start of a sequence group.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanMemory {
    /// Up to `history_frames − 1` previous frames of plan queries and scores, oldest first.
    pub frames: Vec<PlanQueries>,
    /// The previous frame's selected plan, `None` at the start of a group.
    pub previous: Option<PreviousPlan>,
}
