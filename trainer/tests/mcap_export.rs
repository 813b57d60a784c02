//! Prediction MCAP export on the synthetic world: 2 scenes × 4 frames with fabricated but
//! plausible predictions (GT boxes jittered, with forecasts around the GT futures; the GT map; a
//! family of 18 plans around the GT ego future), validated by the independent Python `mcap`
//! reader against the official Foxglove JSON schemas, and byte-identical for identical input.
//!
//! Needs the oracle Python (`MOMAD_ORACLE_PYTHON`, else `<workspace>/target/oracle-venv/bin/python`)
//! and the Foxglove schemas (`MOMAD_FOXGLOVE_SCHEMAS`, else `<workspace>/target/foxglove-schemas`),
//! both installed by `.ci/run`; fails with a clear message when they are missing.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use momad_testkit::oracles;
use oracles::{foxglove_schemas, oracle_python, workspace};

use glam::{DAffine3, DQuat, DVec3};
use momad_dataloader::assemble::{AssembleConfig, SampleAssembler};
use momad_dataloader::classes::{CAMERAS, Command as DriveCommand};
use momad_dataloader::nuscenes::Database;
use momad_dataloader::sample::Sample;
use momad_dataloader::source::{FrameSource, TreeSource};
use momad_model::prediction::{
    DetectedBox, FramePrediction, MapPolyline, MotionForecast, PlanPrediction,
};
use momad_synth::{SynthConfig, generate};
use momad_trainer::eval::mcap_export::{ExportError, ExportSummary, export_mcap, topics};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SCENES: usize = 2;
const FRAMES: usize = 4;
const PLAN_STEPS: usize = 6;
const PLAN_MODES: usize = 6;
const MOTION_MODES: usize = 6;

/// Predictions that look like a decent model's: jittered GT boxes with forecasts fanned around
/// the GT futures, the GT map with scores, and 3 commands × 6 plan modes around the GT ego future
/// (scored by closeness to it, the best of the sample's command selected).
fn fabricate(samples: &[Sample], rng: &mut ChaCha8Rng) -> Vec<FramePrediction> {
    samples
        .iter()
        .map(|s| {
            let boxes = fabricate_boxes(s, rng);
            let map = fabricate_map(s, rng);
            FramePrediction {
                boxes,
                map,
                plan: Some(fabricate_plan(s)),
            }
        })
        .collect()
}

/// The sample's GT detection boxes, jittered and scored, each with `MOTION_MODES` forecasts
/// fanned laterally around its GT future.
fn fabricate_boxes(s: &Sample, rng: &mut ChaCha8Rng) -> Vec<DetectedBox> {
    s.detection_boxes()
        .enumerate()
        .map(|(i, b)| {
            let center = [
                b.center[0] as f32 + rng.random_range(-0.3..0.3),
                b.center[1] as f32 + rng.random_range(-0.3..0.3),
                b.center[2] as f32 + rng.random_range(-0.1..0.1),
            ];
            let future = b.future.positions();
            let modes = (0..MOTION_MODES)
                .map(|m| {
                    let spread = (m as f32 - 2.5) * 0.3;
                    let mut last = [0.0f32; 2];
                    (0..future.len())
                        .map(|k| {
                            if b.future.mask[k] {
                                last = future[k];
                            }
                            let t = (k + 1) as f32 / future.len() as f32;
                            [center[0] + last[0] + spread * t, center[1] + last[1]]
                        })
                        .collect()
                })
                .collect();
            DetectedBox {
                center,
                size_lwh: b.size_lwh,
                yaw: b.yaw + rng.random_range(-0.05..0.05),
                velocity: b.velocity.unwrap_or([0.0, 0.0]),
                label: b.label.map_or(0, |l| l.index()),
                score: rng.random_range(0.3..0.95),
                instance_id: i as u64 + 1,
                motion: Some(MotionForecast {
                    modes,
                    scores: (0..MOTION_MODES)
                        .map(|m| 1.0 / (1.0 + (m as f32 - 2.5).abs()))
                        .collect(),
                }),
            }
        })
        .collect()
}

/// The sample's GT map elements with random scores.
fn fabricate_map(s: &Sample, rng: &mut ChaCha8Rng) -> Vec<MapPolyline> {
    s.map
        .iter()
        .map(|m| MapPolyline {
            label: m.class.index(),
            score: rng.random_range(0.5..0.9),
            points: m.points.clone(),
        })
        .collect()
}

/// 3 commands × `PLAN_MODES` plans stretched and shifted around the GT ego future, scored by
/// closeness to it, the best of the sample's command selected.
fn fabricate_plan(s: &Sample) -> PlanPrediction {
    let gt = &s.ego_future.positions()[..PLAN_STEPS];
    let candidates: Vec<Vec<[f32; 2]>> = (0..DriveCommand::COUNT * PLAN_MODES)
        .map(|i| {
            let (c, m) = (i / PLAN_MODES, i % PLAN_MODES);
            let stretch = 0.8 + 0.08 * m as f32;
            let lateral = (c as f32 - 1.0) * 0.5;
            gt.iter()
                .enumerate()
                .map(|(k, p)| {
                    [
                        p[0] * stretch + lateral * (k + 1) as f32 / PLAN_STEPS as f32,
                        p[1] * stretch,
                    ]
                })
                .collect()
        })
        .collect();
    let scores: Vec<f32> = candidates
        .iter()
        .map(|c| {
            let d: f32 = c
                .iter()
                .zip(gt)
                .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
                .sum();
            (-d / PLAN_STEPS as f32).exp()
        })
        .collect();
    let command = s.command.index();
    let selected_mode = (command * PLAN_MODES..(command + 1) * PLAN_MODES)
        .max_by(|&a, &b| scores[a].total_cmp(&scores[b]))
        .unwrap_or(0);
    PlanPrediction {
        command,
        trajectory: candidates[selected_mode].clone(),
        candidates,
        scores,
        selected_mode,
        ttm_index: None,
        ego_status: vec![0.0; 10],
    }
}

/// Generates the synthetic world (`SCENES` × `FRAMES`) under `tree` and assembles its samples.
fn synthetic_world(tree: &Path) -> (Vec<Sample>, TreeSource) {
    let cfg = SynthConfig {
        scenes: SCENES,
        frames_per_scene: FRAMES,
        ..SynthConfig::default()
    };
    generate(&cfg, tree, &mut |_| {}).unwrap_or_else(|e| panic!("{e}"));
    let db = Database::load(tree, &cfg.version).unwrap_or_else(|e| panic!("{e}"));
    let samples = SampleAssembler::new(&db, AssembleConfig::default())
        .and_then(|a| a.assemble_all())
        .unwrap_or_else(|e| panic!("{e}"));
    let source = TreeSource::new(tree, samples);
    let samples = source.samples().to_vec();
    assert_eq!(samples.len(), SCENES * FRAMES);
    (samples, source)
}

/// A diverged prediction: left out and counted, never written as invalid JSON.
fn diverged_box() -> DetectedBox {
    DetectedBox {
        center: [f32::NAN, 0.0, 0.0],
        size_lwh: [4.0, 2.0, 1.5],
        yaw: 0.0,
        velocity: [0.0, 0.0],
        label: 0,
        score: 0.9,
        instance_id: 999,
        motion: None,
    }
}

/// The summary's counts: frames, scenes, the skipped box, the file size and one message per
/// frame on every per-frame topic.
fn check_summary_topics(summary: &ExportSummary, out: &Path) {
    assert_eq!(summary.frames, SCENES * FRAMES);
    assert_eq!(summary.scenes, SCENES);
    assert_eq!(summary.skipped_non_finite, 1);
    assert_eq!(
        summary.bytes,
        std::fs::metadata(out).map(|m| m.len()).unwrap_or(0)
    );
    let n = SCENES * FRAMES;
    for cam in CAMERAS {
        assert_eq!(summary.topics[&topics::image(cam)], n, "{cam}");
        assert_eq!(summary.topics[&topics::camera_info(cam)], n, "{cam}");
    }
    // map → base_link per frame, base_link → LIDAR_TOP + 6 cameras per scene.
    assert_eq!(summary.topics[topics::TF], n + SCENES * (1 + CAMERAS.len()));
    for t in [
        topics::POSE,
        topics::GT_BOXES,
        topics::DETECTIONS,
        topics::MOTION,
        topics::MAP_GT,
        topics::MAP_PRED,
        topics::CANDIDATES,
        topics::SELECTED,
        topics::GT_PLAN,
    ] {
        assert_eq!(summary.topics[t], n, "{t}");
    }
    assert_eq!(summary.messages, summary.topics.values().sum::<usize>());
}

/// The independent reader: CRCs, summary, every message against the official schemas.
fn validate_with_oracle(summary: &ExportSummary, out: &Path) {
    let python = oracle_python();
    let schemas = foxglove_schemas();
    let mut cmd = Command::new(python);
    cmd.arg(workspace().join("tests/oracles/mcap_validate.py"))
        .arg(&schemas)
        .arg(out);
    for t in summary.topics.keys() {
        cmd.arg("--expect-topic").arg(t);
    }
    let res = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run the oracle: {e}"));
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "mcap validation failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"));
    assert_eq!(report["messages"].as_u64(), Some(summary.messages as u64));
    assert_eq!(
        report["validated"], report["messages"],
        "every message is a Foxglove message and validates: {report}"
    );
    assert_eq!(report["compression"], serde_json::json!(["zstd"]));
    assert_eq!(report["metadata"], serde_json::json!(["momad-export"]));
    let topics_seen: BTreeMap<String, usize> =
        serde_json::from_value(report["topics"].clone()).unwrap_or_default();
    assert_eq!(topics_seen, summary.topics);
}

/// Content: per frame one cube per finite predicted box, 18 candidates, one selected plan of
/// origin + 6 poses, entities in the lidar frame with score/class metadata; frame 0's transforms
/// put its GT cubes where the global GT boxes are.
fn check_content(bytes: &[u8], samples: &[Sample], predictions: &[FramePrediction]) {
    let n = SCENES * FRAMES;
    let mut frame = 0;
    let mut candidates_seen = 0;
    let t0 = samples[0].timestamp_us as u64 * 1000;
    let mut tf0: BTreeMap<String, DAffine3> = BTreeMap::new();
    let mut gt0: Vec<serde_json::Value> = Vec::new();
    for m in mcap::MessageStream::new(bytes).unwrap_or_else(|e| panic!("{e}")) {
        let m = m.unwrap_or_else(|e| panic!("{e}"));
        let v: serde_json::Value =
            serde_json::from_slice(&m.data).unwrap_or_else(|e| panic!("{e}"));
        match m.channel.topic.as_str() {
            t if t == topics::TF && m.log_time == t0 => {
                let (edge, a) = parse_transform(&v);
                tf0.insert(edge, a);
            }
            t if t == topics::GT_BOXES && m.log_time == t0 => {
                gt0 = v["entities"].as_array().cloned().unwrap_or_default()
            }
            t if t == topics::DETECTIONS => {
                check_detections(&v, &predictions[frame], frame);
                frame += 1;
            }
            t if t == topics::CANDIDATES => {
                assert_eq!(
                    v["entities"].as_array().map(Vec::len),
                    Some(DriveCommand::COUNT * PLAN_MODES)
                );
                candidates_seen += 1;
            }
            t if t == topics::SELECTED => {
                assert_eq!(v["poses"].as_array().map(Vec::len), Some(PLAN_STEPS + 1));
            }
            _ => {}
        }
    }
    assert_eq!((frame, candidates_seen), (n, n));
    check_gt_in_map(&tf0, &gt0, &samples[0]);
}

/// A `FrameTransform` message as its `parent>child` edge and its affine transform.
fn parse_transform(v: &serde_json::Value) -> (String, DAffine3) {
    let f = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
    let (tr, q) = (&v["translation"], &v["rotation"]);
    let a = DAffine3::from_rotation_translation(
        DQuat::from_xyzw(f(&q["x"]), f(&q["y"]), f(&q["z"]), f(&q["w"])),
        DVec3::new(f(&tr["x"]), f(&tr["y"]), f(&tr["z"])),
    );
    (
        format!(
            "{}>{}",
            v["parent_frame_id"].as_str().unwrap_or(""),
            v["child_frame_id"].as_str().unwrap_or("")
        ),
        a,
    )
}

/// One detections update: a cube per finite predicted box of `prediction`, each in the lidar
/// frame with score/class metadata, replacing the previous frame's markers.
fn check_detections(v: &serde_json::Value, prediction: &FramePrediction, frame: usize) {
    let entities = v["entities"].as_array().cloned().unwrap_or_default();
    let expected = prediction
        .boxes
        .iter()
        .filter(|b| b.center.iter().all(|c| c.is_finite()))
        .count();
    assert_eq!(entities.len(), expected, "frame {frame}");
    for e in &entities {
        assert_eq!(e["frame_id"], "LIDAR_TOP");
        let keys: Vec<&str> = e["metadata"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|kv| kv["key"].as_str())
            .collect();
        assert!(
            keys.contains(&"score") && keys.contains(&"class"),
            "{keys:?}"
        );
    }
    assert_eq!(
        v["deletions"][0]["type"], 1,
        "each update replaces the previous frame's markers"
    );
}

/// The transform tree puts the lidar-frame GT cubes where the global GT boxes are.
fn check_gt_in_map(tf0: &BTreeMap<String, DAffine3>, gt0: &[serde_json::Value], sample: &Sample) {
    let lidar2map = tf0["map>base_link"] * tf0["base_link>LIDAR_TOP"];
    assert_eq!(gt0.len(), sample.boxes.len());
    assert!(!gt0.is_empty(), "frame 0 has GT boxes");
    for (e, b) in gt0.iter().zip(&sample.boxes) {
        let p = &e["cubes"][0]["pose"]["position"];
        let f = |x: &serde_json::Value| x.as_f64().unwrap_or(f64::NAN);
        let global = lidar2map.transform_point3(DVec3::new(f(&p["x"]), f(&p["y"]), f(&p["z"])));
        let want = DVec3::from_array(b.global.translation);
        assert!(
            (global - want).length() < 1e-6,
            "{} at {global} in map, GT at {want}",
            b.instance_token
        );
    }
}

/// Bad input fails before anything is written: predictions not parallel to the samples, and a
/// sample the source does not know.
fn check_bad_input(
    dir: &Path,
    samples: &[Sample],
    predictions: &[FramePrediction],
    source: &TreeSource,
) {
    let bad = dir.join("bad.mcap");
    let e = export_mcap(&bad, samples, &predictions[1..], source).err();
    assert!(
        matches!(
            e,
            Some(ExportError::Length {
                samples: 8,
                predictions: 7
            })
        ),
        "{e:?}"
    );
    let mut stranger = samples[..1].to_vec();
    stranger[0].token = "not-a-token".into();
    let e = export_mcap(&bad, &stranger, &predictions[..1], source)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("not-a-token"), "{e}");
    assert!(!bad.exists());
}

#[test]
fn export_validates_against_the_foxglove_schemas_and_is_deterministic() {
    let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let (samples, source) = synthetic_world(&tmp.path().join("tree"));
    let mut predictions = fabricate(&samples, &mut ChaCha8Rng::seed_from_u64(7));
    let boxes: usize = predictions.iter().map(|p| p.boxes.len()).sum();
    assert!(boxes > 0, "the synthetic world has agents");
    predictions[0].boxes.push(diverged_box());

    let out = tmp.path().join("export/predictions.mcap");
    let summary =
        export_mcap(&out, &samples, &predictions, &source).unwrap_or_else(|e| panic!("{e}"));
    check_summary_topics(&summary, &out);
    validate_with_oracle(&summary, &out);

    let bytes = std::fs::read(&out).unwrap_or_else(|e| panic!("{e}"));
    check_content(&bytes, &samples, &predictions);

    // Identical input, identical bytes.
    let again = tmp.path().join("again.mcap");
    export_mcap(&again, &samples, &predictions, &source).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        std::fs::read(&again).unwrap_or_default() == bytes,
        "export is not byte-identical"
    );

    check_bad_input(tmp.path(), &samples, &predictions, &source);
}
