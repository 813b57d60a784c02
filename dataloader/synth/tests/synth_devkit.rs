//! Oracle test: the synthetic nuScenes world (`momad_synth`) loaded by the official
//! nuscenes-devkit 1.2.0 (`tests/oracles/devkit_synth_check.py`).
//!
//! Generates 4 scenes × 12 keyframes in 2 locations (one lidar sweep between keyframes) and lets
//! the devkit check tables, every camera and lidar sample, box velocities, `num_lidar_pts` against
//! `points_in_box`, the four map expansions, the CAN bus, a perfect-prediction `DetectionEval`
//! and the left/right command share. The figures the devkit computes must equal the generator's
//! own summary.
//!
//! Needs the oracle Python (`MOMAD_ORACLE_PYTHON`, else `<workspace>/target/oracle-venv/bin/python`)
//! and fails with a clear message when neither exists.

use std::process::Command as Process;

use momad_testkit::oracles;
use oracles::{oracle_python, workspace};

use momad_synth::{SynthConfig, generate};
use serde_json::Value;

#[test]
fn devkit_accepts_the_synthetic_world() {
    let python = oracle_python();
    let root = std::env::temp_dir().join(format!("momad_synth_devkit_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let cfg = SynthConfig {
        scenes: 4,
        frames_per_scene: 12,
        locations: 2,
        lidar_sweeps: 1,
        seed: 7,
        ..Default::default()
    };
    let started = std::time::Instant::now();
    let mut stages = Vec::new();
    let summary = generate(&cfg, &root, &mut |p| stages.push(p.stage)).expect("generate");
    eprintln!(
        "generated {} scenes, {} samples, {} files, {:.1} MB in {:.2} s",
        summary.scenes,
        summary.samples,
        summary.files,
        summary.bytes as f64 / 1e6,
        started.elapsed().as_secs_f64()
    );
    assert!(stages.contains(&"sensors") && stages.last() == Some(&"done"));
    assert!(
        summary.turning_share >= 0.2,
        "left/right share {}",
        summary.turning_share
    );

    let out = Process::new(&python)
        .arg(workspace().join("tests/oracles/devkit_synth_check.py"))
        .arg(&root)
        .arg(&cfg.version)
        .output()
        .expect("run the oracle");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && stdout.contains("ORACLE OK"),
        "devkit check failed:\n{stdout}\n{stderr}"
    );
    let result: Value = stdout
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .and_then(|l| serde_json::from_str(l).ok())
        .expect("RESULT line");
    eprintln!("devkit: {result}");

    // The devkit's figures are the generator's.
    assert_eq!(result["samples"], summary.samples);
    assert_eq!(result["annotations"], summary.annotations);
    assert_eq!(result["num_lidar_pts_mismatch"], 0);
    assert_eq!(result["future_keyframes"], summary.future_keyframes);
    let share = result["turning_share"].as_f64().expect("share");
    assert!(
        (share - summary.turning_share).abs() < 1e-12,
        "devkit share {share} vs {}",
        summary.turning_share
    );
    for (name, n) in &summary.command_histogram {
        assert_eq!(
            result["command_histogram"][name].as_u64(),
            Some(*n as u64),
            "command {name}"
        );
    }
    for (name, n) in &summary.class_histogram {
        assert_eq!(
            result["class_histogram"][name].as_u64(),
            Some(*n as u64),
            "class {name}"
        );
    }
    assert!(result["camera_visible_boxes"].as_u64().unwrap_or(0) > 0);
    let _ = std::fs::remove_dir_all(&root);
}
