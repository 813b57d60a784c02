//! Hand-built [`Sample`]s for unit tests of the planning yardsticks and diagnostics (also the
//! trainer's, through the `testkit` feature).

use glam::{DAffine3, DQuat, DVec3};
use momad_dataloader::classes::Command;
use momad_dataloader::sample::{Sample, Trajectory};

/// A sample of `scene` at `frame` with the given per-step ego offsets (all valid), command (3 s
/// and 6 s alike) and forward speed (`ego_status[6]`); the nuScenes lidar → ego rotation, no boxes.
pub fn sample(
    scene: &str,
    frame: usize,
    offsets: &[[f32; 2]],
    command: Command,
    forward_speed: f32,
) -> Sample {
    let mut ego_status = [0.0f32; 10];
    ego_status[6] = forward_speed;
    Sample {
        token: format!("{scene}-{frame}"),
        scene_token: scene.into(),
        scene_name: scene.into(),
        location: "boston-seaport".into(),
        timestamp_us: 500_000 * frame as i64,
        frame_index: frame,
        scene_len: frame + 1,
        lidar_token: String::new(),
        lidar_filename: String::new(),
        lidar2ego: DAffine3::from_rotation_translation(
            DQuat::from_rotation_z(-std::f64::consts::FRAC_PI_2),
            DVec3::new(0.94, 0.0, 1.84),
        ),
        ego2global: DAffine3::IDENTITY,
        cameras: vec![],
        boxes: vec![],
        ego_future: Trajectory {
            offsets: offsets.to_vec(),
            mask: vec![true; offsets.len()],
        },
        command,
        command_6s: command,
        ego_status,
        map: vec![],
    }
}
