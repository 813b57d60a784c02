//! The per-slot state of the motion–planning head's instance memory queue (spec §1.6 step 3):
//! for every final detection instance and the ego, the last `H = queue_length − 1` frames of
//! (detached) features and anchors, tracked by instance id, plus the period counters.

use serde::{Deserialize, Serialize};

use crate::frame_meta::FrameMeta;

/// The instance memory queue of one slot after a frame. Agent rows are the `A` final detection
/// instances of that frame, row `A` is the ego.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionQueueState {
    /// The frame whose lidar frame the anchors are expressed in.
    pub frame: FrameMeta,
    /// Detection instances A (rows `0..A`; the ego is row `A`).
    pub num_agents: usize,
    /// Feature width D.
    pub feature_dims: usize,
    /// Stored history frames H (`queue_length − 1`).
    pub history: usize,
    /// Track id of every agent row.
    pub instance_ids: Vec<i64>,
    /// Max-class confidence of every agent row (only rows above the tracking threshold carry
    /// their queue to the next frame).
    pub confidence: Vec<f32>,
    /// Consecutive tracked frames of every row (agents, then the ego), current frame included.
    pub period: Vec<u32>,
    /// Row-major `[A + 1, H, D]` features, oldest first per row.
    pub features: Vec<f32>,
    /// Row-major `[A + 1, H, 11]` box states, oldest first per row.
    pub anchors: Vec<f32>,
}
