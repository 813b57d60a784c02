//! The per-keyframe sample every consumer (model batches, metrics, MCAP shards) works from: plain
//! data in the conventions of `docs/frames.md`, independent of where it was read from.

use glam::DAffine3;
use serde::{Deserialize, Serialize};

use crate::classes::{Command, DetClass, MapClass};

/// Number of future steps stored for the ego and the agents (6 s at 2 Hz).
pub const FUTURE_STEPS: usize = 12;
/// Seconds between two keyframes / future steps.
pub const STEP_SECONDS: f64 = 0.5;

/// A per-step trajectory with a validity mask: `offsets[k]` is the displacement from step `k − 1`
/// (from the current position for `k = 0`) in the current lidar frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// Per-step `[x, y]` offsets (m), lidar frame.
    pub offsets: Vec<[f32; 2]>,
    /// `true` where the step exists (inside the scene / annotation chain).
    pub mask: Vec<bool>,
}

impl Trajectory {
    /// An all-invalid trajectory of `n` steps.
    pub fn empty(n: usize) -> Self {
        Self {
            offsets: vec![[0.0; 2]; n],
            mask: vec![false; n],
        }
    }

    /// Cumulative positions (`Σ offsets[..=k]`).
    pub fn positions(&self) -> Vec<[f32; 2]> {
        let mut acc = [0.0f32; 2];
        self.offsets
            .iter()
            .map(|o| {
                acc[0] += o[0];
                acc[1] += o[1];
                acc
            })
            .collect()
    }

    /// Number of leading valid steps.
    pub fn valid_prefix(&self) -> usize {
        self.mask.iter().take_while(|m| **m).count()
    }
}

/// One camera of a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Channel name (`CAM_FRONT`, …).
    pub channel: String,
    /// The keyframe `sample_data` token.
    pub sample_data_token: String,
    /// JPEG path relative to the dataroot.
    pub filename: String,
    /// Capture time (µs).
    pub timestamp_us: i64,
    /// Image width in pixels, as recorded in `sample_data`.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Row-major 3×3 intrinsics.
    pub intrinsic: [[f64; 3]; 3],
    /// Camera → ego (calibrated sensor).
    pub cam2ego: DAffine3,
    /// Ego → global at the camera's own timestamp.
    pub ego2global: DAffine3,
    /// Lidar (keyframe) → camera, through the global frame with both ego poses.
    pub lidar2cam: DAffine3,
    /// `[K 0; 0 1] · lidar2cam`, row-major, before any image augmentation.
    pub lidar2img: [[f32; 4]; 4],
}

/// A ground-truth box as nuScenes stores it, for the detection evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GlobalBox {
    /// Centre in the global frame (m).
    pub translation: [f64; 3],
    /// nuScenes `[w, l, h]` (m).
    pub size_wlh: [f64; 3],
    /// Box → global rotation `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
    /// `box_velocity` in the global frame; `None` where the devkit returns NaN.
    pub velocity_xy: Option<[f64; 2]>,
    /// Attribute name, or `None` when the annotation has no attribute.
    pub attribute: Option<String>,
}

/// One annotated object of a keyframe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtBox {
    /// nuScenes instance token (stable across the scene).
    pub instance_token: String,
    /// Annotation token.
    pub annotation_token: String,
    /// nuScenes category name (`vehicle.car`, …).
    pub category: String,
    /// Detection class, `None` for categories outside the detection taxonomy.
    pub label: Option<DetClass>,
    /// Centre in the lidar frame (m).
    pub center: [f64; 3],
    /// `[l, w, h]` (m).
    pub size_lwh: [f32; 3],
    /// Heading in the lidar frame (rad).
    pub yaw: f32,
    /// `[vx, vy]` in the lidar frame (m/s); `None` where the devkit's `box_velocity` is NaN.
    pub velocity: Option<[f32; 2]>,
    /// Lidar points inside the box.
    pub num_lidar_pts: u32,
    /// Radar points inside the box.
    pub num_radar_pts: u32,
    /// Future box centres (12 steps), lidar frame.
    pub future: Trajectory,
    /// The same box in the global frame.
    pub global: GlobalBox,
}

/// A vectorised map element in the lidar frame, clipped to the ROI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapElement {
    /// Class.
    pub class: MapClass,
    /// Raw clipped polyline `[x, y]` (m), lidar frame, at least 2 points.
    pub points: Vec<[f32; 2]>,
    /// Whether the polyline is a closed ring (first point repeated at the end).
    pub closed: bool,
}

/// Index of the forward speed (`vel[0]`, ego frame x) in [`Sample::ego_status`]; the model's
/// predicted ego status has the same layout.
pub const EGO_STATUS_FORWARD_SPEED: usize = 6;

/// One annotated keyframe, assembled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Sample token.
    pub token: String,
    /// Scene token.
    pub scene_token: String,
    /// Scene name (`scene-0001`).
    pub scene_name: String,
    /// Map location of the scene's log.
    pub location: String,
    /// Keyframe time (µs).
    pub timestamp_us: i64,
    /// Index of this keyframe within its scene.
    pub frame_index: usize,
    /// Number of keyframes in the scene.
    pub scene_len: usize,
    /// The LIDAR_TOP keyframe `sample_data` token.
    pub lidar_token: String,
    /// The LIDAR_TOP keyframe point cloud (`.pcd.bin`), relative to the dataroot (depth
    /// supervision projects it into the cameras; MCAP shards carry it).
    pub lidar_filename: String,
    /// Lidar → ego (calibrated sensor).
    pub lidar2ego: DAffine3,
    /// Ego → global at the lidar keyframe time.
    pub ego2global: DAffine3,
    /// The 6 cameras in [`crate::classes::CAMERAS`] order.
    pub cameras: Vec<CameraInfo>,
    /// All annotations with at least one lidar or radar point (every category).
    pub boxes: Vec<GtBox>,
    /// Ego future (12 steps), lidar frame.
    pub ego_future: Trajectory,
    /// Driving command from the 3 s future.
    pub command: Command,
    /// Driving command from the 6 s future.
    pub command_6s: Command,
    /// `accel[3], rotation_rate[3], vel[3], steering` (ego frame); the forward speed is at
    /// [`EGO_STATUS_FORWARD_SPEED`].
    pub ego_status: [f32; 10],
    /// Vectorised map elements in the ROI.
    pub map: Vec<MapElement>,
}

impl Sample {
    /// Lidar → global at the keyframe.
    pub fn lidar2global(&self) -> DAffine3 {
        self.ego2global * self.lidar2ego
    }

    /// Boxes with a detection class.
    pub fn detection_boxes(&self) -> impl Iterator<Item = &GtBox> {
        self.boxes.iter().filter(|b| b.label.is_some())
    }
}
