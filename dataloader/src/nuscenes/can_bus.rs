//! Reader of the CAN bus expansion messages the planners use: `can_bus/<scene>_pose.json` (50 Hz
//! vehicle state) and `can_bus/<scene>_steeranglefeedback.json` (100 Hz steering angle).
//!
//! Only the keys SparseDrive's `get_ego_status` reads are typed (`utime`, `accel`,
//! `rotation_rate`, `vel`, `pos`, `orientation`; `utime`, `value`); other keys are ignored.
//! Message lookup is SparseDrive's `locate_message`: the message nearest in time, ties to the later.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// One `pose` message (ego frame quantities, global position).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct PoseMessage {
    /// Unix time (µs).
    pub utime: i64,
    /// Acceleration in the ego frame (m/s²).
    pub accel: [f64; 3],
    /// Angular velocity in the ego frame (rad/s).
    pub rotation_rate: [f64; 3],
    /// Velocity in the ego frame (m/s).
    pub vel: [f64; 3],
    /// Position in the global frame (m).
    pub pos: [f64; 3],
    /// Ego → global rotation `[w, x, y, z]`.
    pub orientation: [f64; 4],
}

/// One `steeranglefeedback` message.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SteerMessage {
    /// Unix time (µs).
    pub utime: i64,
    /// Steering angle (rad, positive = left).
    pub value: f64,
}

/// Failure to read a CAN bus file.
#[derive(Debug, thiserror::Error)]
pub enum CanBusError {
    /// The file exists but could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a JSON list of messages with the expected keys.
    #[error("{}: {message}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message, with line and column.
        message: String,
    },
}

/// The pose and steering messages of one scene.
#[derive(Debug, Clone, PartialEq)]
pub struct CanBusScene {
    /// `pose` messages in file (time) order.
    pub pose: Vec<PoseMessage>,
    /// `steeranglefeedback` messages in file (time) order.
    pub steer: Vec<SteerMessage>,
}

/// Scene numbers the devkit's `NuScenesCanBus.can_blacklist` marks as having no CAN bus data.
pub const CAN_BLACKLIST: [u32; 21] = [
    161, 162, 163, 164, 165, 166, 167, 168, 170, 171, 172, 173, 174, 175, 176, 309, 310, 311, 312,
    313, 314,
];

/// Whether `scene_name` is `scene-NNNN` with `NNNN` in [`CAN_BLACKLIST`].
pub fn is_blacklisted(scene_name: &str) -> bool {
    scene_name
        .strip_prefix("scene-")
        .filter(|d| d.len() == 4 && d.bytes().all(|b| b.is_ascii_digit()))
        .and_then(|d| d.parse::<u32>().ok())
        .is_some_and(|n| CAN_BLACKLIST.contains(&n))
}

/// Path of `can_bus/<scene>_<message>.json`.
pub fn message_path(root: &Path, scene_name: &str, message: &str) -> PathBuf {
    root.join("can_bus")
        .join(format!("{scene_name}_{message}.json"))
}

fn read_messages<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>, CanBusError> {
    let file = File::open(path).map_err(|source| CanBusError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_reader(BufReader::new(file)).map_err(|e| CanBusError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

impl CanBusScene {
    /// Reads the pose and steering messages of `scene_name`. `Ok(None)` when either file is absent
    /// or holds no message, or when the devkit lists the scene as having no CAN bus data
    /// ([`CAN_BLACKLIST`]: `NuScenesCanBus` raises there and SparseDrive falls back); an error when
    /// a file exists but is malformed.
    pub fn load(root: &Path, scene_name: &str) -> Result<Option<Self>, CanBusError> {
        if is_blacklisted(scene_name) {
            return Ok(None);
        }
        let pose_path = message_path(root, scene_name, "pose");
        let steer_path = message_path(root, scene_name, "steeranglefeedback");
        if !pose_path.is_file() || !steer_path.is_file() {
            return Ok(None);
        }
        let pose: Vec<PoseMessage> = read_messages(&pose_path)?;
        let steer: Vec<SteerMessage> = read_messages(&steer_path)?;
        if pose.is_empty() || steer.is_empty() {
            return Ok(None);
        }
        Ok(Some(Self { pose, steer }))
    }

    /// The pose message nearest to `utime`.
    pub fn pose_at(&self, utime: i64) -> &PoseMessage {
        &self.pose[locate_by(&self.pose, |m| m.utime, utime)]
    }

    /// The steering message nearest to `utime`.
    pub fn steer_at(&self, utime: i64) -> &SteerMessage {
        &self.steer[locate_by(&self.steer, |m| m.utime, utime)]
    }

    /// SparseDrive's 10-value ego status at `utime`: `accel[3], rotation_rate[3], vel[3]` of the
    /// nearest pose message and the `value` of the nearest steering message.
    pub fn ego_status(&self, utime: i64) -> [f32; 10] {
        let p = self.pose_at(utime);
        let s = self.steer_at(utime);
        let mut out = [0.0f32; 10];
        for i in 0..3 {
            out[i] = p.accel[i] as f32;
            out[3 + i] = p.rotation_rate[i] as f32;
            out[6 + i] = p.vel[i] as f32;
        }
        out[9] = s.value as f32;
        out
    }
}

/// SparseDrive's `locate_message`: index of the time in `utimes` (sorted, non-empty) nearest to
/// `utime`; on a tie the later one. Returns 0 for an empty slice.
pub fn locate_message(utimes: &[i64], utime: i64) -> usize {
    locate_by(utimes, |t| *t, utime)
}

fn locate_by<T>(msgs: &[T], time: impl Fn(&T) -> i64, utime: i64) -> usize {
    if msgs.is_empty() {
        return 0;
    }
    let mut i = msgs.partition_point(|m| time(m) < utime); // numpy searchsorted, side='left'
    if i == msgs.len() || (i > 0 && utime - time(&msgs[i - 1]) < time(&msgs[i]) - utime) {
        i -= 1;
    }
    i
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locate_message_matches_sparsedrive() {
        let t = [10, 20, 30];
        assert_eq!(locate_message(&t, 0), 0);
        assert_eq!(locate_message(&t, 14), 0);
        assert_eq!(locate_message(&t, 15), 1, "a tie goes to the later message");
        assert_eq!(locate_message(&t, 16), 1);
        assert_eq!(locate_message(&t, 20), 1);
        assert_eq!(locate_message(&t, 29), 2);
        assert_eq!(locate_message(&t, 99), 2);
    }

    #[test]
    fn reads_messages_and_builds_ego_status() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("can_bus")).unwrap();
        let pose = r#"[
          {"accel":[0.1,0.2,9.8],"orientation":[1,0,0,0],"pos":[0,0,0],"rotation_rate":[0,0,0.05],"utime":100,"vel":[5,0,0]},
          {"accel":[0.3,0.4,9.8],"orientation":[1,0,0,0],"pos":[1,0,0],"rotation_rate":[0,0,0.07],"utime":200,"vel":[6,0.5,0],"extra":1}]"#;
        std::fs::write(message_path(dir.path(), "scene-0001", "pose"), pose).unwrap();
        std::fs::write(
            message_path(dir.path(), "scene-0001", "steeranglefeedback"),
            r#"[{"utime":90,"value":0.5},{"utime":190,"value":-0.25}]"#,
        )
        .unwrap();
        let can = CanBusScene::load(dir.path(), "scene-0001")
            .unwrap()
            .unwrap();
        let s = can.ego_status(180);
        assert_eq!(s, [0.3, 0.4, 9.8, 0.0, 0.0, 0.07, 6.0, 0.5, 0.0, -0.25]);
        assert!(
            CanBusScene::load(dir.path(), "scene-0002")
                .unwrap()
                .is_none()
        );
        for f in ["pose", "steeranglefeedback"] {
            std::fs::copy(
                message_path(dir.path(), "scene-0001", f),
                message_path(dir.path(), "scene-0161", f),
            )
            .unwrap();
        }
        assert!(
            CanBusScene::load(dir.path(), "scene-0161")
                .unwrap()
                .is_none(),
            "blacklisted like the devkit"
        );
        assert!(
            !is_blacklisted("scene-0169")
                && is_blacklisted("scene-0314")
                && !is_blacklisted("scene-314")
        );
    }

    #[test]
    fn malformed_file_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("can_bus")).unwrap();
        std::fs::write(
            message_path(dir.path(), "scene-0001", "pose"),
            r#"[{"utime":1}]"#,
        )
        .unwrap();
        std::fs::write(
            message_path(dir.path(), "scene-0001", "steeranglefeedback"),
            "[]",
        )
        .unwrap();
        let err = CanBusScene::load(dir.path(), "scene-0001").unwrap_err();
        let text = err.to_string();
        assert!(
            text.contains("scene-0001_pose.json") && text.contains("accel"),
            "{text}"
        );
    }
}
