//! Stage-2 training targets of one batch (plain host data built by the worker from samples):
//! the stage-1 targets plus every detection target's future and the ego's future, command and
//! status; and the global counts that normalise the stage-2 loss under data parallelism.

use serde::{Deserialize, Serialize};

use crate::targets::{NumPositives, StageOneTargets};

/// Future of every detection target of one slot (aligned with `DetTargets::boxes`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentFutures {
    /// Per box, `Tm` per-step offsets `[x, y]` (lidar frame; step 0 from the box centre).
    pub offsets: Vec<Vec<[f32; 2]>>,
    /// Per box, `Tm` validity flags.
    pub masks: Vec<Vec<bool>>,
}

/// The ego's target of one slot.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EgoTarget {
    /// `T` per-step offsets of the ego future (lidar frame).
    pub offsets: Vec<[f32; 2]>,
    /// `T` validity flags.
    pub mask: Vec<bool>,
    /// The driving command (`Command::index`) whose plan modes are supervised.
    pub command: usize,
    /// The ego status `accel[3], rotation_rate[3], vel[3], steering`.
    pub ego_status: Vec<f32>,
}

/// Stage-2 targets of a batch, one entry per slot.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTwoTargets {
    /// Detection and map targets.
    pub stage_one: StageOneTargets,
    /// Agent futures per slot.
    pub agents: Vec<AgentFutures>,
    /// Ego targets per slot.
    pub ego: Vec<EgoTarget>,
}

/// The normalisers of the stage-2 loss. A data-parallel caller computes them from the frames of
/// **all** global slots, so that summing the ranks' gradients equals one large batch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StageTwoCounts {
    /// Detection and map positives (stage-1 terms).
    pub positives: NumPositives,
    /// Agents matched to a GT box by the last detection layer (motion terms).
    pub motion_positives: f64,
    /// Samples in the batch (planning terms are means over the batch).
    pub samples: f64,
}

impl StageTwoTargets {
    /// The counts of this batch: every GT box is matched unless it outnumbers the anchors.
    pub fn counts(&self, det_anchors: usize, map_anchors: usize) -> StageTwoCounts {
        let positives = self.stage_one.num_positives(det_anchors, map_anchors);
        StageTwoCounts {
            positives,
            motion_positives: positives.det,
            samples: self.ego.len() as f64,
        }
    }
}
