//! The Foxglove messages of one sample that both MCAP writers send, `momad data pack` (scene
//! shards) and `momad eval --mcap` (predictions): the frame transforms, the ego pose, and each
//! camera's image and calibration.

use base64::Engine as _;

use crate::foxglove::{
    CameraCalibration, CompressedImage, FrameTransform, Pose, PoseInFrame, Time,
};
use crate::sample::{CameraInfo, Sample};

/// Frame id of the lidar (the frame the annotations and predictions are drawn in).
pub const LIDAR_FRAME: &str = "LIDAR_TOP";

/// The sample's transforms at its timestamp: with `sensors` (a scene's first frame) the static
/// lidar and camera frames under `base_link` first, then `base_link` under `map`.
pub fn transforms(s: &Sample, sensors: bool) -> Vec<FrameTransform> {
    let timestamp = Time::from_us(s.timestamp_us);
    let tf = |parent: &str, child: String, a: &glam::DAffine3| {
        let p = Pose::from_affine(a);
        FrameTransform {
            timestamp,
            parent_frame_id: parent.into(),
            child_frame_id: child,
            translation: p.position,
            rotation: p.orientation,
        }
    };
    let mut out = Vec::new();
    if sensors {
        out.push(tf("base_link", LIDAR_FRAME.to_string(), &s.lidar2ego));
        out.extend(
            s.cameras
                .iter()
                .map(|c| tf("base_link", c.channel.clone(), &c.cam2ego)),
        );
    }
    out.push(tf("map", "base_link".into(), &s.ego2global));
    out
}

/// The ego pose in the `map` frame.
pub fn ego_pose(s: &Sample) -> PoseInFrame {
    PoseInFrame {
        timestamp: Time::from_us(s.timestamp_us),
        frame_id: "map".into(),
        pose: Pose::from_affine(&s.ego2global),
    }
}

/// The camera's JPEG as a `foxglove.CompressedImage` at the camera's own timestamp.
pub fn camera_image(cam: &CameraInfo, jpeg: &[u8]) -> CompressedImage {
    CompressedImage {
        timestamp: Time::from_us(cam.timestamp_us),
        frame_id: cam.channel.clone(),
        data: base64::engine::general_purpose::STANDARD.encode(jpeg),
        format: "jpeg".into(),
    }
}

/// The camera's rectified pinhole calibration: `K`, identity `R`, `P = [K | 0]`.
pub fn camera_calibration(cam: &CameraInfo) -> CameraCalibration {
    let k = cam.intrinsic;
    CameraCalibration {
        timestamp: Time::from_us(cam.timestamp_us),
        frame_id: cam.channel.clone(),
        width: cam.width,
        height: cam.height,
        distortion_model: String::new(),
        D: Vec::new(),
        K: [
            k[0][0], k[0][1], k[0][2], k[1][0], k[1][1], k[1][2], k[2][0], k[2][1], k[2][2],
        ],
        R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P: [
            k[0][0], k[0][1], k[0][2], 0.0, k[1][0], k[1][1], k[1][2], 0.0, k[2][0], k[2][1],
            k[2][2], 0.0,
        ],
    }
}
