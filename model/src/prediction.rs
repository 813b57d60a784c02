//! What [`crate::MomadModel`] predicts for one frame, as plain data in the lidar frame of that
//! frame (docs/frames.md): detected boxes with their motion forecasts, map polylines, and the plan.

use serde::{Deserialize, Serialize};

/// A detected box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectedBox {
    /// Centre `[x, y, z]` (m).
    pub center: [f32; 3],
    /// `[l, w, h]` (m).
    pub size_lwh: [f32; 3],
    /// Heading (rad).
    pub yaw: f32,
    /// `[vx, vy]` (m/s).
    pub velocity: [f32; 2],
    /// Detection class (label id of `DetClass`).
    pub label: usize,
    /// Score (class probability × centerness).
    pub score: f32,
    /// Track id from the instance bank.
    pub instance_id: u64,
    /// Motion forecast (stage 2).
    pub motion: Option<MotionForecast>,
}

/// Multi-modal motion forecast of one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionForecast {
    /// Modes × steps cumulative positions, absolute (box centre included), lidar frame.
    pub modes: Vec<Vec<[f32; 2]>>,
    /// Mode scores.
    pub scores: Vec<f32>,
}

/// A predicted map element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapPolyline {
    /// Map class (label id of `MapClass`).
    pub label: usize,
    /// Score.
    pub score: f32,
    /// Points `[x, y]` (m).
    pub points: Vec<[f32; 2]>,
}

/// The plan of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanPrediction {
    /// Driving command the plan was selected for (`Command::index`).
    pub command: usize,
    /// All candidates (commands × modes, command-major), cumulative positions.
    pub candidates: Vec<Vec<[f32; 2]>>,
    /// Candidate scores.
    pub scores: Vec<f32>,
    /// Index of the reported candidate.
    pub selected_mode: usize,
    /// The reported plan (cumulative positions).
    pub trajectory: Vec<[f32; 2]>,
    /// Candidate chosen by Topological Trajectory Matching, when it ran.
    pub ttm_index: Option<usize>,
    /// Predicted ego status.
    pub ego_status: Vec<f32>,
}

/// Everything predicted for one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FramePrediction {
    /// Detected boxes, by descending score.
    pub boxes: Vec<DetectedBox>,
    /// Map polylines, by descending score.
    pub map: Vec<MapPolyline>,
    /// Plan (stage 2 models).
    pub plan: Option<PlanPrediction>,
}
