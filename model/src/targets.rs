//! Stage-1 training targets of one batch: plain host data built by the worker from samples.

use serde::{Deserialize, Serialize};

use crate::config::BOX_TARGET_DIMS;

/// Detection targets of one sample (boxes of the 10 classes within the GT radius).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DetTargets {
    /// `[x, y, z, ln l, ln w, ln h, sin ψ, cos ψ, vx, vy]` per box (lidar frame; velocity 0 when
    /// unknown).
    pub boxes: Vec<[f32; BOX_TARGET_DIMS]>,
    /// Class id per box (`DetClass::index`).
    pub labels: Vec<usize>,
    /// nuScenes instance token per box (track identity, for stage 2 and tracking eval).
    pub instance_tokens: Vec<String>,
}

/// Map targets of one sample.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapTargets {
    /// Polylines resampled to the model's point count (m, lidar frame); closed shapes have their
    /// first point repeated as the last.
    pub polylines: Vec<Vec<[f32; 2]>>,
    /// Class id per polyline (`MapClass::index`).
    pub labels: Vec<usize>,
    /// Whether each polyline is a closed ring.
    pub closed: Vec<bool>,
}

/// Dense depth targets of one slot: lidar points projected into every camera, per supervised
/// FPN level, the nearest depth (m) per cell, `-1` where no point lands.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DepthTargets {
    /// Per level, row-major `[N, H_l, W_l]`.
    pub levels: Vec<Vec<f32>>,
}

/// Centre heatmap targets of one slot (`model.center`): the GT boxes' centres projected into
/// every camera, per supervised FPN level a Gaussian per class around each centre's cell (1 at
/// the cell, overlapping Gaussians merged by maximum).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CenterTargets {
    /// Per level, row-major `[N, C, H_l, W_l]`.
    pub levels: Vec<Vec<f32>>,
    /// Per level, the centres that landed in a camera (the loss normaliser).
    pub centres: Vec<usize>,
}

/// Targets of a batch, one entry per slot.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StageOneTargets {
    /// Detection targets per slot.
    pub det: Vec<DetTargets>,
    /// Map targets per slot.
    pub map: Vec<MapTargets>,
    /// Dense depth targets per slot (empty, or `None` for a slot, when its source has no lidar:
    /// that slot adds no depth loss).
    #[serde(default)]
    pub depth: Vec<Option<DepthTargets>>,
    /// Centre heatmap targets per slot (empty when `model.center` is off).
    #[serde(default)]
    pub center: Vec<CenterTargets>,
}

/// Positive counts used to normalise the losses (summed over all ranks for data parallelism).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NumPositives {
    /// Matched detection predictions per decoder layer.
    pub det: f64,
    /// Matched map predictions per decoder layer.
    pub map: f64,
    /// Samples of the (global) batch: the dense depth loss is a per-sample mean over them.
    #[serde(default)]
    pub samples: f64,
}

impl StageOneTargets {
    /// Matched predictions per layer of this batch: every GT is matched unless it outnumbers the
    /// anchors. A data-parallel caller sums these over ranks and passes the total to the loss.
    pub fn num_positives(&self, det_anchors: usize, map_anchors: usize) -> NumPositives {
        NumPositives {
            det: self
                .det
                .iter()
                .map(|t| t.labels.len().min(det_anchors))
                .sum::<usize>() as f64,
            map: self
                .map
                .iter()
                .map(|t| t.labels.len().min(map_anchors))
                .sum::<usize>() as f64,
            samples: self.det.len() as f64,
        }
    }
}
