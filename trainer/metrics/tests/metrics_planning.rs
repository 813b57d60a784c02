//! Planning metrics from assembled samples: a turning scene in the nuScenes conventions (LIDAR_TOP
//! at −90° yaw, ego futures as per-step offsets of the future lidar origins), with hand-placed
//! GT boxes; checks L2, the collision GT transform chain and both TPC variants end to end.

use std::f64::consts::FRAC_PI_2;

use glam::{DAffine3, DQuat, DVec3};
use momad_dataloader::classes::{Command, DetClass};
use momad_dataloader::sample::{GlobalBox, GtBox, Sample, Trajectory};
use momad_metrics::{
    Protocol, collision_gt_from_samples, evaluate_planning_samples, planning_frames,
    planning_outcomes,
};

/// Heading of keyframe `f`: a turn that tightens over time (non-stationary, so plans expressed in
/// their own frames change from keyframe to keyframe).
fn heading(f: usize) -> f64 {
    0.004 * (f * f) as f64
}

/// 2.5 m per keyframe along the heading.
fn ego2global(f: usize) -> DAffine3 {
    let mut p = DVec3::ZERO;
    for i in 0..f {
        p += 2.5 * DVec3::new(heading(i).cos(), heading(i).sin(), 0.0);
    }
    DAffine3::from_rotation_translation(DQuat::from_rotation_z(heading(f)), p)
}

fn lidar2ego() -> DAffine3 {
    DAffine3::from_rotation_translation(
        DQuat::from_rotation_z(-FRAC_PI_2),
        DVec3::new(0.94, 0.0, 1.84),
    )
}

fn lidar2global(f: usize) -> DAffine3 {
    ego2global(f) * lidar2ego()
}

fn car(
    token: &str,
    center_lidar: DVec3,
    yaw: f64,
    num_lidar_pts: u32,
    num_radar_pts: u32,
) -> GtBox {
    GtBox {
        instance_token: format!("inst-{token}"),
        annotation_token: format!("ann-{token}"),
        category: "vehicle.car".into(),
        label: Some(DetClass::Car),
        center: center_lidar.to_array(),
        size_lwh: [1.0, 1.0, 1.5],
        yaw: yaw as f32,
        velocity: None,
        num_lidar_pts,
        num_radar_pts,
        future: Trajectory::empty(12),
        global: GlobalBox {
            translation: [0.0; 3],
            size_wlh: [1.0, 1.0, 1.5],
            rotation_wxyz: [1.0, 0.0, 0.0, 0.0],
            velocity_xy: None,
            attribute: None,
        },
    }
}

/// A scene of `n` keyframes turning left ever more sharply.
fn scene(name: &str, n: usize) -> Vec<Sample> {
    (0..n)
        .map(|f| {
            let inv = lidar2global(f).inverse();
            let mut offsets = Vec::new();
            let mut mask = Vec::new();
            let mut last = [0.0f64; 2];
            for k in 0..12 {
                if f + k + 1 < n {
                    let p = (inv * lidar2global(f + k + 1)).translation;
                    offsets.push([(p.x - last[0]) as f32, (p.y - last[1]) as f32]);
                    last = [p.x, p.y];
                    mask.push(true);
                } else {
                    offsets.push([0.0, 0.0]);
                    mask.push(false);
                }
            }
            Sample {
                token: format!("{name}-{f}"),
                scene_token: format!("{name}-token"),
                scene_name: name.to_string(),
                location: "singapore-onenorth".into(),
                timestamp_us: 1_000_000 + 500_000 * f as i64,
                frame_index: f,
                scene_len: n,
                lidar_token: String::new(),
                lidar_filename: String::new(),
                lidar2ego: lidar2ego(),
                ego2global: ego2global(f),
                cameras: vec![],
                boxes: vec![],
                ego_future: Trajectory { offsets, mask },
                command: Command::Left,
                command_6s: Command::Left,
                ego_status: [0.0; 10],
                map: vec![],
            }
        })
        .collect()
}

fn gt_plan(s: &Sample, steps: usize) -> Vec<[f64; 2]> {
    s.ego_future
        .positions()
        .iter()
        .take(steps)
        .map(|p| [f64::from(p[0]), f64::from(p[1])])
        .collect()
}

#[test]
fn offset_plan_has_l2_one_and_gt_plans_are_consistent() {
    let samples = scene("s", 20);
    for steps in [6, 12] {
        let plans: Vec<Vec<[f64; 2]>> = samples
            .iter()
            .map(|s| {
                gt_plan(s, steps)
                    .into_iter()
                    .map(|p| [p[0] + 1.0, p[1]])
                    .collect()
            })
            .collect();
        let m = evaluate_planning_samples(&samples, &plans, steps).expect("valid samples");
        assert_eq!(m.n_samples, 20 - steps);
        for protocol in Protocol::ALL {
            for h in 1..=steps / 2 {
                assert!(
                    (m.l2.value(protocol, h).unwrap_or(f64::NAN) - 1.0).abs() < 1e-5,
                    "{protocol:?} {h}s"
                );
            }
            assert!((m.l2.avg(protocol).unwrap_or(f64::NAN) - 1.0).abs() < 1e-5);
        }
    }
    // Plans equal to the true future: consistent across frames under the turning ego motion, so
    // the paper TPC vanishes; index-aligned and untransformed (released) they differ.
    let plans: Vec<Vec<[f64; 2]>> = samples.iter().map(|s| gt_plan(s, 6)).collect();
    let m = evaluate_planning_samples(&samples, &plans, 6).expect("valid samples");
    assert_eq!(m.n_tpc_pairs, 13);
    for h in 1..=3 {
        assert!(m.tpc.value(Protocol::RunningMean, h).unwrap_or(f64::NAN) < 1e-4);
    }
    // Away from the first sample (compared with a zero plan), the released variant still sees the
    // change of the plans in their own frames.
    let out = planning_outcomes(
        &planning_frames(&samples, &plans, 6).expect("one plan per sample"),
        6,
    )
    .expect("valid frames");
    assert!(out[5].tpc_released[5] > 0.1, "{:?}", out[5].tpc_released);
    assert!(
        out[5]
            .tpc
            .iter()
            .take(5)
            .all(|d| d.unwrap_or(f64::NAN) < 1e-4)
    );
    assert_eq!(m.collision.value(Protocol::RunningMean, 3), Some(0.0));
}

#[test]
fn box_on_the_predicted_path_collides_once() {
    let mut samples = scene("s", 12);
    let n = 2;
    let steps = 6;
    let plans: Vec<Vec<[f64; 2]>> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            gt_plan(s, steps)
                .into_iter()
                .map(|p| if i == n { [p[0] + 3.0, p[1]] } else { p })
                .collect()
        })
        .collect();
    // A box on sample n's plan at step 3, annotated in keyframe n + 4 (its own lidar frame).
    let target = plans[n][3];
    let global = lidar2global(n).transform_point3(DVec3::new(target[0], target[1], 0.0));
    let local = lidar2global(n + 4).inverse().transform_point3(global);
    samples[n + 4].boxes.push(car("hit", local, 0.3, 4, 0));
    // A box on the GT path without lidar points: not part of the collision GT.
    let on_gt =
        lidar2global(n).transform_point3(DVec3::new(plans[n + 1][2][0], plans[n + 1][2][1], 0.0));
    let on_gt_local = lidar2global(n + 4).inverse().transform_point3(on_gt);
    samples[n + 4]
        .boxes
        .push(car("radar-only", on_gt_local, 0.0, 0, 3));

    // The collision GT puts the box back where it was placed, in sample n's frame, at step 3.
    let cgt = collision_gt_from_samples(&samples, steps);
    assert_eq!(cgt[n].steps[3].len(), 1);
    let b = cgt[n].steps[3][0];
    assert!((b.center[0] - target[0]).abs() < 1e-9 && (b.center[1] - target[1]).abs() < 1e-9);
    assert!((b.yaw - (0.3f32 as f64 + heading(n + 4) - heading(n))).abs() < 1e-6);
    assert!(
        cgt[n]
            .steps
            .iter()
            .enumerate()
            .all(|(k, s)| k == 3 || s.is_empty())
    );

    let frames = planning_frames(&samples, &plans, steps).expect("one plan per sample");
    let out = planning_outcomes(&frames, steps).expect("valid frames");
    assert_eq!(
        out[n].collision,
        vec![false, false, false, true, false, false]
    );
    for (i, o) in out.iter().enumerate() {
        assert!(
            o.gt_collision.iter().all(|c| !c),
            "sample {i}: the GT never collides"
        );
        if i != n {
            assert!(o.collision.iter().all(|c| !c), "sample {i}");
        }
    }
    let m = evaluate_planning_samples(&samples, &plans, steps).expect("valid samples");
    assert_eq!(m.n_samples, 6);
    assert_eq!(m.collision.value(Protocol::AtHorizon, 2), Some(1.0 / 6.0));
    assert_eq!(m.collision.value(Protocol::AtHorizon, 1), Some(0.0));
    assert_eq!(m.collision.value(Protocol::AtHorizon, 3), Some(0.0));
}

#[test]
fn tpc_pairs_stay_inside_scenes() {
    let mut samples = scene("a", 8);
    samples.extend(scene("b", 8));
    let plans: Vec<Vec<[f64; 2]>> = samples.iter().map(|s| gt_plan(s, 6)).collect();
    let frames = planning_frames(&samples, &plans, 6).expect("one plan per sample");
    let out = planning_outcomes(&frames, 6).expect("valid frames");
    // b-0 follows a-7 in the list but has no paper-TPC predecessor; the released variant compares
    // it with the last evaluated sample of scene a (a-1) anyway.
    let b0 = samples
        .iter()
        .position(|s| s.token == "b-0")
        .unwrap_or(usize::MAX);
    assert!(out[b0].tpc.iter().all(Option::is_none));
    let a1 = samples
        .iter()
        .position(|s| s.token == "a-1")
        .unwrap_or(usize::MAX);
    let d: f64 = ((plans[b0][0][0] - plans[a1][0][0]).powi(2)
        + (plans[b0][0][1] - plans[a1][0][1]).powi(2))
    .sqrt();
    assert!((out[b0].tpc_released[0] - d).abs() < 1e-12);
}
