//! Oracle test: our sample assembly against nuscenes-devkit 1.2.0 and a restatement of
//! SparseDrive's converter (`tests/oracles/devkit_reader_check.py`) on the same tree.
//!
//! The tree is written by the shared test fixture (`momad_testkit::fixture`): three scenes with
//! moving boxes, camera time offsets, a tilted LIDAR_TOP, lidar sweeps, CAN bus for two scenes,
//! map expansions with roads and crossings, and one instance with a 2 s gap in its annotation
//! chain. The oracle recomputes every field with the devkit and asserts agreement to ~1e-5.
//!
//! Needs the oracle Python (`MOMAD_ORACLE_PYTHON`, else `<workspace>/target/oracle-venv/bin/python`)
//! and fails with a clear message when neither exists.

use momad_testkit::fixture;

use std::path::Path;
use std::process::Command as Process;

use momad_testkit::oracles;
use oracles::{oracle_python, workspace};

use glam::{DAffine3, DMat4};
use momad_dataloader::assemble::{AssembleConfig, EgoStatusFallback, SampleAssembler};
use momad_dataloader::nuscenes::Database;
use momad_dataloader::sample::Sample;
use serde_json::{Value, json};

fn rows(a: &DAffine3) -> Vec<Vec<f64>> {
    let m = DMat4::from(*a);
    (0..4)
        .map(|r| (0..4).map(|c| m.col(c)[r]).collect())
        .collect()
}

fn sample_json(s: &Sample) -> Value {
    json!({
        "token": s.token,
        "scene_name": s.scene_name,
        "frame_index": s.frame_index,
        "scene_len": s.scene_len,
        "lidar_token": s.lidar_token,
        "lidar_filename": s.lidar_filename,
        "lidar2ego": rows(&s.lidar2ego),
        "ego2global": rows(&s.ego2global),
        "cameras": s.cameras.iter().map(|c| json!({
            "channel": c.channel,
            "token": c.sample_data_token,
            "filename": c.filename,
            "width": c.width,
            "height": c.height,
            "intrinsic": c.intrinsic,
            "lidar2cam": rows(&c.lidar2cam),
            "ego2global": rows(&c.ego2global),
            "lidar2img": c.lidar2img,
        })).collect::<Vec<_>>(),
        "boxes": s.boxes.iter().map(|b| json!({
            "annotation_token": b.annotation_token,
            "instance_token": b.instance_token,
            "category": b.category,
            "label": b.label.map(|l| l.name()),
            "center": b.center,
            "size_lwh": b.size_lwh,
            "yaw": b.yaw,
            "velocity": b.velocity,
            "global_velocity": b.global.velocity_xy,
            "attribute": b.global.attribute,
            "future": b.future.offsets,
            "future_mask": b.future.mask,
        })).collect::<Vec<_>>(),
        "ego_future": s.ego_future.offsets,
        "ego_future_mask": s.ego_future.mask,
        "command": s.command.name(),
        "command_6s": s.command_6s.name(),
        "ego_status": s.ego_status,
        "map": s.map.iter().map(|e| json!({"class": e.class.name(), "points": e.points, "closed": e.closed})).collect::<Vec<_>>(),
    })
}

/// The oracle tree: the reference two scenes plus a third, sharply turning scene without CAN bus
/// whose truck is unseen for 2 s (annotations 1–3 removed).
fn write_tree(root: &Path) {
    let mut spec = fixture::TreeSpec::two_scenes();
    let mut s3 = fixture::SceneSpec::new("scene-0553", "singapore-onenorth", 8, 6.0, -0.3);
    s3.t0_us = 1_532_402_950_000_000;
    s3.start = [90.0, 40.0];
    s3.yaw0 = -0.4;
    s3.road = true;
    s3.objects = vec![
        fixture::ObjSpec {
            wlh: [2.5, 7.0, 3.0],
            ..fixture::ObjSpec::new("truck", "vehicle.truck", [12.0, 3.5], 0.2, 3.0)
        },
        fixture::ObjSpec::new("car", "vehicle.car", [-10.0, -3.0], -0.1, 7.0),
    ];
    spec.scenes.push(s3);
    spec.write(root).expect("write the fixture tree");

    let path = root.join("v1.0-mini/sample_annotation.json");
    let mut anns: Vec<Value> = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let tok = |k: usize| format!("ann-scene-0553-truck-{k}");
    anns.retain(|a| ![tok(1), tok(2), tok(3)].contains(&a["token"].as_str().unwrap().to_owned()));
    for a in anns.iter_mut() {
        if a["token"] == tok(0).as_str() {
            a["next"] = tok(4).into();
        }
        if a["token"] == tok(4).as_str() {
            a["prev"] = tok(0).into();
        }
    }
    std::fs::write(&path, serde_json::to_vec(&anns).unwrap()).unwrap();
    let path = root.join("v1.0-mini/instance.json");
    let mut inst: Vec<Value> = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    for i in inst
        .iter_mut()
        .filter(|i| i["token"] == "inst-scene-0553-truck")
    {
        i["nbr_annotations"] = 5.into();
    }
    std::fs::write(&path, serde_json::to_vec(&inst).unwrap()).unwrap();
}

#[test]
fn assembly_matches_the_devkit_and_sparsedrive_converter() {
    let python = oracle_python();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("nuscenes");
    write_tree(&root);

    let db = Database::load(&root, "v1.0-mini").expect("load the fixture tree");
    // SparseDrive writes zeros when a scene has no CAN bus; compare like for like.
    let config = AssembleConfig {
        ego_status_fallback: EgoStatusFallback::Zeros,
        ..AssembleConfig::default()
    };
    let samples = SampleAssembler::new(&db, config)
        .unwrap()
        .assemble_all()
        .unwrap();
    assert_eq!(samples.len(), 18);
    // the gap: the truck's first annotation has no velocity (2 s one-sided > 1.5 s)
    let first = samples
        .iter()
        .find(|s| s.token == "scene-0553-sample-0")
        .unwrap();
    let truck = first
        .boxes
        .iter()
        .find(|b| b.instance_token == "inst-scene-0553-truck")
        .unwrap();
    assert_eq!(truck.velocity, None);

    let ours: serde_json::Map<String, Value> = samples
        .iter()
        .map(|s| (s.token.clone(), sample_json(s)))
        .collect();
    let ours_path = dir.path().join("ours.json");
    std::fs::write(
        &ours_path,
        serde_json::to_vec(&Value::Object(ours)).unwrap(),
    )
    .unwrap();

    let script = workspace().join("tests/oracles/devkit_reader_check.py");
    let out = Process::new(&python)
        .arg(&script)
        .arg(&root)
        .arg("v1.0-mini")
        .arg(&ours_path)
        .env("MPLBACKEND", "Agg")
        .output()
        .unwrap_or_else(|e| panic!("running {} {}: {e}", python.display(), script.display()));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "devkit oracle failed ({}):\n{stdout}\n{stderr}",
        out.status
    );
    assert!(
        stdout.contains("ORACLE OK"),
        "oracle did not confirm:\n{stdout}\n{stderr}"
    );
    println!("{stdout}{stderr}");
}
