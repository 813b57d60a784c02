//! The per-slot state of an instance bank: plain, detached host data that the worker keeps for
//! each batch slot, checkpoints, and resets when the slot starts a new sequence group.

use serde::{Deserialize, Serialize};

use crate::frame_meta::FrameMeta;

/// Instances cached from a slot's previous frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CachedInstances {
    /// Row-major `[num, feature_dims]` instance features.
    pub features: Vec<f32>,
    /// Row-major `[num, anchor_dims]` anchors, in the previous frame's lidar frame.
    pub anchors: Vec<f32>,
    /// Fused confidence per cached instance.
    pub confidence: Vec<f32>,
    /// Track id per cached instance (det bank; map instances carry ids too but nothing uses them).
    pub instance_ids: Vec<i64>,
    /// Number of cached instances (the bank's `num_temporal`).
    pub num: usize,
    /// Feature width D.
    pub feature_dims: usize,
    /// Anchor width (11 for boxes, 2·points for polylines).
    pub anchor_dims: usize,
    /// Time and pose of the frame the cache was taken in.
    pub frame: FrameMeta,
}

/// State of one instance bank for one batch slot. `Default` is the state at the start of a
/// sequence group (empty cache, ids from 0).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct InstanceBankState {
    /// The cache of the previous frame, `None` at the start of a group.
    pub cache: Option<CachedInstances>,
    /// Next fresh instance id of this slot.
    pub next_instance_id: i64,
}

impl InstanceBankState {
    /// The empty state at the start of a sequence group.
    pub fn empty() -> Self {
        Self::default()
    }
}
