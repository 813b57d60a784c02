//! The product path learns: `momad train` + `momad eval` fit one synthetic scene.
//!
//! Stage 1 (perception) is trained on every frame of a one-scene world and evaluated on those
//! same frames; detection and map AP must clear floors that a broken projection, target, decode
//! or metric cannot reach (an untrained or input-blind model scores ≈ 0). Stage 2 then trains
//! from that checkpoint on the same scene and must fit the ego future (selected-plan L2 well
//! below constant velocity, which reads the GT speed the model never sees), predict the ego
//! speed, and choose plans that depend on the input: across frames of one command the selected
//! mode or the candidate scores vary (the regression guard against an input-blind selector).
//!
//! Floors are set from measured runs with a margin (the closing note of the learning issue and
//! the README give the measured values).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use crate::util::*;

/// Frames of the one-scene world.
const FRAMES: usize = 20;
/// Training steps of each stage (world size 2, batch 1 per worker: 2 frames a step).
const STAGE1_STEPS: usize = 600;
const STAGE2_STEPS: usize = 500;

fn sets(data: &Path, steps: usize) -> Vec<String> {
    [
        format!("data.root={}", data.display()),
        "data.synth.generate_if_missing=false".into(),
        "data.train_split=synth_all".into(),
        "data.val_split=synth_all".into(),
        "data.sequences_per_scene=2".into(),
        format!("train.steps={steps}"),
        format!("train.checkpoint_every={steps}"),
        "comm.heartbeat_timeout_s=10".into(),
    ]
    .into_iter()
    .flat_map(|s| ["--set".to_string(), s])
    .collect()
}

fn train_stage(config: &str, run_dir: &Path, extra: Vec<String>) {
    let mut args = vec![
        "train".to_string(),
        "--config".into(),
        config.into(),
        "--run-dir".into(),
        run_dir.display().to_string(),
        "--no-progress".into(),
    ];
    args.extend(extra);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    assert_success(&run(&refs), config);
}

fn eval(run_dir: &Path) -> serde_json::Value {
    let dir = run_dir.display().to_string();
    let out = run(&["eval", &dir, "--split", "val", "--no-progress"]);
    assert_success(&out, "momad eval");
    let text = std::fs::read_to_string(run_dir.join("eval/results.json")).unwrap();
    let results: serde_json::Value = serde_json::from_str(&text).unwrap();
    results["splits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["split"] == "val")
        .cloned()
        .unwrap_or_else(|| panic!("no val split in {text}"))
}

fn class_ap(split: &serde_json::Value, name: &str) -> f64 {
    split["detection"]["classes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["class"] == name)
        .and_then(|c| c["mean_ap"].as_f64())
        .unwrap_or_else(|| panic!("no AP of {name}: {}", split["detection"]))
}

fn num(v: &serde_json::Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

/// Per frame of the evaluation: `(command, selected mode, scores of the command's modes)`.
fn selections(run_dir: &Path) -> Vec<(u64, u64, Vec<f64>)> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(run_dir.join("eval")).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if !(name.starts_with("predictions-rank") && name.ends_with(".jsonl")) {
            continue;
        }
        for line in std::fs::read_to_string(&p).unwrap().lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let plan = &v["prediction"]["plan"];
            let command = plan["command"].as_u64().unwrap();
            let scores: Vec<f64> = plan["scores"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s.as_f64().unwrap())
                .collect();
            let modes = scores.len() / 3;
            let c = command as usize;
            out.push((
                command,
                plan["selected_mode"].as_u64().unwrap(),
                scores[c * modes..(c + 1) * modes].to_vec(),
            ));
        }
    }
    out
}

#[test]
fn one_scene_is_fitted_by_both_stages() {
    let _g = heavy();
    let data = synth_data("one-scene", 1, FRAMES);
    let root_dir = tmp_dir("learning");

    // stage 1: perception fits its frames
    let stage1 = root_dir.join("stage1");
    train_stage(
        "configs/synth-tiny/stage1.toml",
        &stage1,
        sets(&data, STAGE1_STEPS),
    );
    let s1 = eval(&stage1);
    let det = &s1["detection"];
    let map_ap = num(&s1["map"]["mean_ap"], "map mAP");
    let present = num(&det["mean_ap_present"], "mAP over present classes");
    let car = class_ap(&s1, "car");
    eprintln!(
        "stage 1 on its own frames: det mAP {:.3} (present classes {present:.3}), car AP {car:.3}, map mAP {map_ap:.3}",
        num(&det["mean_ap"], "det mAP")
    );
    assert!(present >= 0.07, "mAP over present classes {present:.3}");
    assert!(car >= 0.07, "car AP {car:.3}");
    assert!(map_ap >= 0.3, "map mAP {map_ap:.3}");

    // stage 2 from it: the plan fits and depends on the input
    let stage2 = root_dir.join("stage2");
    let mut extra = sets(&data, STAGE2_STEPS);
    extra.extend([
        "--set".to_string(),
        format!("train.init_from={}", stage1.display()),
    ]);
    train_stage("configs/synth-tiny/stage2.toml", &stage2, extra);
    let s2 = eval(&stage2);
    let l2_avg = |v: &serde_json::Value, what: &str| num(&v["l2"]["running_mean_avg"], what);
    let l2 = l2_avg(&s2["planning"], "planning L2 avg");
    let cv = l2_avg(&s2["constant_velocity"], "constant-velocity L2 avg");
    let blind = l2_avg(&s2["input_blind"], "input-blind (per-command mean) L2 avg");
    let r2 = num(&s2["plan_diagnostics"]["speed_r2"], "ego-speed R²");
    eprintln!(
        "stage 2 on its own frames: L2 avg {l2:.3} m (input-blind {blind:.3}, constant velocity {cv:.3}), speed R² {r2:.3}"
    );
    // Here the input-blind per-command mean is fitted on the very frames it is scored on, so it
    // is no floor (measured: planner 0.22 m, input-blind 0.23 m); constant velocity is
    // (0.56 m): the planner must beat holding the GT speed, which it cannot read.
    assert!(
        l2.is_finite() && blind.is_finite(),
        "L2 {l2} input-blind {blind}"
    );
    assert!(l2 <= 0.7 * cv, "L2 {l2:.3} vs constant velocity {cv:.3}");
    assert!(r2 >= 0.2, "ego-speed R² {r2:.3}");

    // the selector reads its input: within one command the choice or the scores vary
    let sel = selections(&stage2);
    assert_eq!(sel.len(), FRAMES, "one prediction per frame");
    let mut by_command: BTreeMap<u64, Vec<(u64, Vec<f64>)>> = BTreeMap::new();
    for (c, m, s) in sel {
        by_command.entry(c).or_default().push((m, s));
    }
    let (command, frames) = by_command
        .iter()
        .max_by_key(|(_, v)| v.len())
        .expect("some command");
    assert!(frames.len() >= 3, "{by_command:?}");
    let modes: BTreeSet<u64> = frames.iter().map(|f| f.0).collect();
    let spread = (0..frames[0].1.len())
        .map(|j| {
            let col: Vec<f64> = frames.iter().map(|f| f.1[j]).collect();
            let max = col.iter().cloned().fold(f64::MIN, f64::max);
            let min = col.iter().cloned().fold(f64::MAX, f64::min);
            max - min
        })
        .fold(0.0, f64::max);
    eprintln!(
        "command {command}: {} frames, selected modes {modes:?}, largest score spread {spread:.3}",
        frames.len()
    );
    assert!(
        modes.len() >= 2 || spread >= 0.05,
        "command {command}: every frame selects mode {modes:?} with scores varying by at most {spread:.4}"
    );
}
