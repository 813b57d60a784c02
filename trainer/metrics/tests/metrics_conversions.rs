//! The adapters from assembled samples to metric inputs: lidar-frame predictions to the devkit's
//! global result fields, and the GT sides of the detection, motion and map evaluations.

use std::f64::consts::FRAC_PI_2;

use glam::{DAffine3, DQuat, DVec3};
use momad_dataloader::classes::{Command, DetClass, MapClass};
use momad_dataloader::geometry::wxyz_from_yaw;
use momad_dataloader::sample::{GlobalBox, GtBox, MapElement, Sample, Trajectory};
use momad_metrics::greedy_matching::quaternion_yaw;
use momad_metrics::{DetectionPrediction, DetectionSample, MapLine, MotionGt, MotionSample};

fn sample_with(boxes: Vec<GtBox>, map: Vec<MapElement>) -> Sample {
    Sample {
        token: "tok".into(),
        scene_token: "scene".into(),
        scene_name: "scene-0001".into(),
        location: "boston-seaport".into(),
        timestamp_us: 0,
        frame_index: 0,
        scene_len: 1,
        lidar_token: String::new(),
        lidar_filename: String::new(),
        lidar2ego: DAffine3::from_rotation_translation(
            DQuat::from_rotation_z(-FRAC_PI_2),
            DVec3::new(0.94, 0.0, 1.84),
        ),
        ego2global: DAffine3::from_rotation_translation(
            DQuat::from_rotation_z(0.4),
            DVec3::new(410.0, 1170.0, 0.0),
        ),
        cameras: vec![],
        boxes,
        ego_future: Trajectory::empty(12),
        command: Command::Straight,
        command_6s: Command::Straight,
        ego_status: [0.0; 10],
        map,
    }
}

fn gt_box(category: &str, center: [f64; 3], future: Trajectory) -> GtBox {
    GtBox {
        instance_token: "i".into(),
        annotation_token: "a".into(),
        category: category.into(),
        label: DetClass::from_category(category),
        center,
        size_lwh: [4.5, 1.9, 1.6],
        yaw: 0.2,
        velocity: None,
        num_lidar_pts: 3,
        num_radar_pts: 1,
        future,
        global: GlobalBox {
            translation: [400.0, 1180.0, 1.0],
            size_wlh: [1.9, 4.5, 1.6],
            rotation_wxyz: wxyz_from_yaw(1.0),
            velocity_xy: Some([1.0, 2.0]),
            attribute: Some("vehicle.moving".into()),
        },
    }
}

#[test]
fn lidar_box_becomes_the_global_result_box() {
    let s = sample_with(vec![], vec![]);
    let l2g = s.lidar2global();
    let g2l = l2g.inverse();
    let global_center = DVec3::new(425.5, 1190.25, 1.2);
    let center = g2l.transform_point3(global_center).to_array();
    let lidar_yaw_offset = (l2g.matrix3.x_axis.y).atan2(l2g.matrix3.x_axis.x);
    // Global heading 1.1 rad, speed 3 m/s along it.
    let yaw_lidar = 1.1 - lidar_yaw_offset;
    let v_lidar = g2l.matrix3 * DVec3::new(3.0 * 1.1f64.cos(), 3.0 * 1.1f64.sin(), 0.0);
    let p = DetectionPrediction::from_lidar_box(
        &s,
        DetClass::Car,
        center,
        [4.5, 1.9, 1.6],
        yaw_lidar,
        [v_lidar.x, v_lidar.y],
        0.7,
    );
    for (a, b) in p.translation.iter().zip(global_center.to_array()) {
        assert!((a - b).abs() < 1e-9);
    }
    assert_eq!(p.size_wlh, [1.9, 4.5, 1.6]);
    assert!((quaternion_yaw(&p.rotation_wxyz) - 1.1).abs() < 1e-9);
    assert!((p.velocity_xy[0] - 3.0 * 1.1f64.cos()).abs() < 1e-9);
    assert!((p.velocity_xy[1] - 3.0 * 1.1f64.sin()).abs() < 1e-9);
    assert_eq!(p.attribute, "vehicle.moving");
    assert_eq!(p.score, 0.7);
}

#[test]
fn gt_sides_from_a_sample() {
    let mut future = Trajectory::empty(12);
    for k in 0..3 {
        future.offsets[k] = [0.5, 2.0];
        future.mask[k] = true;
    }
    // A valid step after an invalid one is not part of the leading valid prefix.
    future.offsets[4] = [9.0, 9.0];
    future.mask[4] = true;
    let boxes = vec![
        gt_box("vehicle.car", [1.0, 10.0, 0.5], future),
        gt_box(
            "static_object.bicycle_rack",
            [3.0, 3.0, 0.5],
            Trajectory::empty(12),
        ),
        gt_box("animal", [5.0, 5.0, 0.5], Trajectory::empty(12)),
    ];
    let map = vec![MapElement {
        class: MapClass::Divider,
        points: vec![[0.0, 0.0], [0.0, 10.5]],
        closed: false,
    }];
    let s = sample_with(boxes, map);

    let det = DetectionSample::from_sample(&s, vec![]);
    assert_eq!(det.token, "tok");
    assert_eq!(det.ego_translation, [410.0, 1170.0, 0.0]);
    assert_eq!(det.gt.len(), 1, "only detection classes");
    assert_eq!(det.gt[0].num_pts, 4);
    assert_eq!(det.gt[0].attribute.as_deref(), Some("vehicle.moving"));
    assert_eq!(det.bicycle_racks.len(), 1);

    let motion = MotionSample::from_sample(&s, vec![]);
    assert_eq!(motion.gt.len(), 1);
    let m: &MotionGt = &motion.gt[0];
    assert_eq!(m.future, vec![[1.5, 12.0], [2.0, 14.0], [2.5, 16.0]]);
    assert_eq!(m.translation, [400.0, 1180.0, 1.0]);

    let line = MapLine::from_element(&s.map[0]);
    assert_eq!(line.class, MapClass::Divider);
    assert_eq!(line.points, vec![[0.0, 0.0], [0.0, 10.5]]);
}
