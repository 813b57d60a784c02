//! The constant-velocity reference planner: the ego's current velocity (`Sample::ego_status`, from
//! the CAN bus or the poses) held for the whole horizon, in the lidar frame. It sees no image; a
//! learned planner that does not beat it has not learned more than the ego status. Reports print it
//! under every planning table as a yardstick.

use glam::{DAffine3, DVec3};
use momad_dataloader::sample::Sample;

/// Plans of `steps` 0.5 s steps per sample (see [`constant_velocity_plan`]).
pub fn constant_velocity_plans(samples: &[Sample], steps: usize) -> Vec<Vec<[f64; 2]>> {
    samples
        .iter()
        .map(|s| constant_velocity_plan(&s.lidar2ego, &s.ego_status, steps))
        .collect()
}

/// `p_k = k · 0.5 s · v` for `k = 1..=steps`, with `v` the ego-frame velocity of `ego_status`
/// (`[6..9]`) rotated into the lidar frame.
pub fn constant_velocity_plan(
    lidar2ego: &DAffine3,
    ego_status: &[f32; 10],
    steps: usize,
) -> Vec<[f64; 2]> {
    let v_ego = DVec3::new(
        f64::from(ego_status[6]),
        f64::from(ego_status[7]),
        f64::from(ego_status[8]),
    );
    let v = lidar2ego.inverse().transform_vector3(v_ego);
    (1..=steps)
        .map(|k| {
            let t = 0.5 * k as f64;
            [v.x * t, v.y * t]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn forward_speed_goes_along_lidar_y() {
        // nuScenes rig: lidar x right, y forward = ego (x forward, y left) turned by −90° about z
        let lidar2ego = DAffine3::from_rotation_translation(
            DQuat::from_rotation_z(-std::f64::consts::FRAC_PI_2),
            DVec3::new(0.9, 0.0, 1.8),
        );
        let mut status = [0.0f32; 10];
        status[6] = 4.0;
        let p = [constant_velocity_plan(&lidar2ego, &status, 6)];
        assert_eq!(p[0].len(), 6);
        assert!(
            p[0][0][0].abs() < 1e-12 && (p[0][0][1] - 2.0).abs() < 1e-12,
            "{:?}",
            p[0][0]
        );
        assert!((p[0][5][1] - 12.0).abs() < 1e-12);
    }
}
