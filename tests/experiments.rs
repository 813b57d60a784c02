//! Experiments end to end: `momad pipeline` (stage 1 → stage 2 `momad` and `sparsedrive` from it
//! → evaluation → reports → comparison), re-running it (nothing retrained), `momad eval` with
//! another world size (same predictions: temporal state is per scene) and an MCAP export,
//! `momad sweep` (every point its own run, summary, resumable), `momad report compare`, stage-2
//! data-parallel equivalence, an interrupted pipeline resumed bit-identically, and the stage-2
//! init errors.

use std::path::Path;

use crate::util::*;

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `--set` pairs for a 3-step run of every stage on the small dataset.
fn quick_sets() -> Vec<String> {
    let mut v = Vec::new();
    for s in small_sets().into_iter().chain(
        [
            "train.steps=3",
            "train.checkpoint_every=3",
            "train.warmup_steps=1",
        ]
        .map(String::from),
    ) {
        v.push("--set".to_string());
        v.push(s);
    }
    v
}

/// `momad train` of the tiny stage-2 config into `run_dir`, initialised from `init_from`, with
/// the quick settings and `extra` arguments.
fn train_stage2(run_dir: &Path, init_from: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "train".to_string(),
        "--config".into(),
        "configs/synth-tiny/stage2.toml".into(),
        "--run-dir".into(),
        run_dir.display().to_string(),
        "--no-progress".into(),
        "--set".into(),
        format!("train.init_from={}", init_from.display()),
    ];
    args.extend(extra.iter().map(|a| a.to_string()));
    args.extend(quick_sets());
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    run(&refs)
}

/// Every frame's prediction of the last evaluation in `eval_dir` (the `predictions-rank*.jsonl`
/// its `plan.json` lists), by sample token.
fn predictions(eval_dir: &Path) -> std::collections::BTreeMap<String, serde_json::Value> {
    let plan = json(&eval_dir.join("plan.json"));
    let mut out = std::collections::BTreeMap::new();
    for file in plan["outputs"]
        .as_array()
        .expect("plan.json lists its outputs")
    {
        let text = read(Path::new(file.as_str().unwrap()));
        for line in text.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let token = v["token"].as_str().unwrap().to_string();
            assert!(
                out.insert(token, v["prediction"].clone()).is_none(),
                "a frame twice"
            );
        }
    }
    out
}

/// Structural equality with numbers equal to 1e-4 (relative; the same float32 kernels run on a
/// different thread count may reassociate sums).
fn assert_json_close(a: &serde_json::Value, b: &serde_json::Value, at: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!((x - y).abs() <= 1e-4 * x.abs().max(1.0), "{at}: {x} vs {y}");
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}: lengths");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                assert_json_close(p, q, &format!("{at}[{i}]"));
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (k, p) in x {
                assert_json_close(p, &y[k], &format!("{at}.{k}"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

fn pipeline(root_dir: &Path) -> std::process::Output {
    let mut args = vec![
        "pipeline".to_string(),
        "--config".into(),
        "configs/synth-tiny/quickstart.toml".into(),
        "--root".into(),
        root_dir.display().to_string(),
        "--no-progress".into(),
    ];
    args.extend(quick_sets());
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    run(&refs)
}

fn planning_l2(results: &serde_json::Value, split: &str) -> Vec<f64> {
    let s = results["splits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["split"] == split)
        .unwrap_or_else(|| panic!("no split {split} in {results}"));
    let steps: Vec<Option<f64>> = serde_json::from_value(s["planning"]["l2"]["per_step"].clone())
        .unwrap_or_else(|e| panic!("planning.l2.per_step of {split}: {e}: {}", s["planning"]));
    steps
        .into_iter()
        .map(|v| v.unwrap_or_else(|| panic!("a step of {split} without samples")))
        .collect()
}

/// The first pipeline's outputs: every run's final checkpoint, stage 2 initialised from stage 1,
/// every stage-2 run evaluated and reported, and a comparison with a row per variant (returned).
fn check_pipeline_outputs(root_dir: &Path, out: &std::process::Output) -> String {
    let err = stderr(out);
    // stage 2 starts from the stage-1 checkpoint
    for name in ["stage1", "momad", "sparsedrive"] {
        assert!(
            root_dir
                .join(name)
                .join("checkpoints/step-000003/model.safetensors")
                .exists(),
            "{name} has its final checkpoint\n{err}"
        );
    }
    let log = read(&root_dir.join("momad/logs/rank-0.log"));
    assert!(
        log.contains("initialised from a checkpoint") && log.contains("stage1"),
        "stage 2 names its stage-1 weights:\n{log}"
    );
    let cfg = read(&root_dir.join("sparsedrive/config.toml"));
    assert!(cfg.contains("variant = \"sparsedrive\""), "{cfg}");
    // every stage-2 run is evaluated and reported; the comparison has a row per variant
    for name in ["momad", "sparsedrive"] {
        let dir = root_dir.join(name);
        let r = json(&dir.join("eval/results.json"));
        assert_eq!(r["stage"], 2);
        assert_eq!(r["variant"], name);
        assert_eq!(r["checkpoint_step"], 3);
        let l2 = planning_l2(&r, "val");
        assert_eq!(l2.len(), 6, "3 s model: 6 steps");
        assert!(l2.iter().all(|v| v.is_finite() && *v >= 0.0), "{l2:?}");
        let splits: Vec<&str> = r["splits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["split"].as_str().unwrap())
            .collect();
        assert_eq!(splits, ["val", "turning"]);
        let report = read(&dir.join("report.md"));
        assert!(
            report.contains("L2 (m) 1s") && report.contains("loss.png"),
            "{report}"
        );
        let png = std::fs::read(dir.join("loss.png")).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }
    let cmp = read(&root_dir.join("comparison.md"));
    assert!(
        cmp.contains("| momad |") && cmp.contains("| sparsedrive |") && cmp.contains("Split `val`"),
        "{cmp}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("| sparsedrive |"));
    cmp
}

/// Running the pipeline again retrains and re-evaluates nothing.
fn check_rerun_changes_nothing(root_dir: &Path, cmp: &str) {
    let weights = final_weights(&root_dir.join("momad"));
    let again = pipeline(root_dir);
    assert_success(&again, "momad pipeline (again)");
    let err = stderr(&again);
    assert_eq!(err.matches("already trained").count(), 3, "{err}");
    assert_eq!(err.matches("already evaluated").count(), 2, "{err}");
    assert_eq!(final_weights(&root_dir.join("momad")), weights);
    assert_eq!(read(&root_dir.join("comparison.md")), cmp);
}

/// `momad eval` with one worker instead of two: scenes are sharded whole and each slot's state
/// starts at its scene, so the predictions (and metrics) are the same; and the MCAP export.
fn check_eval_world_size_1_and_mcap(root_dir: &Path) {
    let momad_dir = root_dir.join("momad");
    let before = json(&momad_dir.join("eval/results.json"));
    let predictions_ws2 = predictions(&momad_dir.join("eval"));
    assert!(predictions_ws2.len() > 10, "{}", predictions_ws2.len());
    let mcap = root_dir.join("momad.mcap");
    let out = run(&[
        "eval",
        momad_dir.to_str().unwrap(),
        "--world-size",
        "1",
        "--split",
        "val",
        "--no-progress",
        "--json",
        "--mcap",
        mcap.to_str().unwrap(),
    ]);
    assert_success(&out, "momad eval --world-size 1");
    let after: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("--json prints the results");
    let (a, b) = (planning_l2(&before, "val"), planning_l2(&after, "val"));
    for (x, y) in a.iter().zip(&b) {
        assert!(
            (x - y).abs() <= 1e-4 * x.abs().max(1.0),
            "world size 2 {a:?} vs 1 {b:?}"
        );
    }
    // and the whole predictions agree frame by frame: every box, score, trajectory and plan
    let predictions_ws1 = predictions(&momad_dir.join("eval"));
    assert_eq!(
        predictions_ws1.keys().collect::<Vec<_>>(),
        predictions_ws2.keys().collect::<Vec<_>>(),
        "the two evaluations predicted different frames"
    );
    for (token, p) in &predictions_ws2 {
        assert_json_close(p, &predictions_ws1[token], token);
    }
    let bytes = std::fs::read(&mcap).unwrap();
    assert_eq!(&bytes[..8], b"\x89MCAP0\r\n", "an MCAP file");
}

/// `momad report compare` reads the stored results.
fn check_report_compare(root_dir: &Path) {
    let momad_dir = root_dir.join("momad");
    let out = run(&[
        "report",
        "compare",
        &format!("MomAD={}", momad_dir.display()),
        &format!("SD={}", root_dir.join("sparsedrive").display()),
    ]);
    assert_success(&out, "momad report compare");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("| MomAD |") && text.contains("| SD |") && text.contains("Δ SD − MomAD"),
        "{text}"
    );
}

/// A sweep over the history length from the same stage-1 run: every point its own run, a
/// summary, and a re-run that skips the finished points.
fn check_sweep(root_dir: &Path) {
    let sweep_file = root_dir.join("sweep.toml");
    std::fs::write(
        &sweep_file,
        format!(
            "name = \"hist\"\nbase = \"{}\"\n[set]\n\"train.steps\" = 2\n\"train.checkpoint_every\" = 2\n[grid]\n\"planner.history_frames\" = [1, 3]\n",
            root().join("configs/synth-tiny/stage2.toml").display()
        ),
    )
    .unwrap();
    let sweep_root = root_dir.join("sweep");
    let mut args = vec![
        "sweep".to_string(),
        sweep_file.display().to_string(),
        "--root".into(),
        sweep_root.display().to_string(),
        "--no-progress".into(),
        "--set".into(),
        format!("train.init_from={}", root_dir.join("stage1").display()),
    ];
    for s in small_sets() {
        args.push("--set".into());
        args.push(s);
    }
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run(&refs);
    assert_success(&out, "momad sweep");
    let csv = read(&sweep_root.join("summary.csv"));
    assert_eq!(
        csv.lines().count(),
        5,
        "header + 2 points × 2 splits:\n{csv}"
    );
    assert!(read(&sweep_root.join("summary.md")).contains("history_frames"));
    for id in ["history_frames=1", "history_frames=3"] {
        assert!(
            sweep_root.join(id).join("eval/results.json").exists(),
            "{id}"
        );
    }
    let again = run(&refs);
    assert_success(&again, "momad sweep (again)");
    assert_eq!(
        stderr(&again).matches("finished earlier; skipped").count(),
        2,
        "{}",
        stderr(&again)
    );
}

/// Stage 2 is data-parallel exact too (global normalisers for motion and planning, slot
/// state carried frame to frame): world size 2 × batch 1 against world size 1 × batch 2, from
/// the same stage-1 weights, every step's loss terms and gradient norm. The learning rate is
/// negligible so that each step's gradient is taken at the same parameters: with a real one,
/// AdamW's first step moves every parameter whose gradient is zero up to rounding by ±lr in a
/// direction set by that rounding, and the near-tied discrete choices of a barely trained
/// model (top-k agents for motion and planning, winner-take-all modes, matching) then go
/// differently: measured, the step-2 loss agreed to 2e-6 while the gradient norm differed by
/// 10 %; with the negligible one every term and the gradient norm agree to 2e-7 over all
/// steps. The optimizer side of the equivalence is the stage-1 check in `train.rs`.
fn check_stage2_data_parallel(root_dir: &Path) {
    let stage1 = root_dir.join("stage1");
    let stage2 = |dir: &Path, ws: &str, batch: &str| {
        let batch = format!("train.batch={batch}");
        let extra = [
            "--world-size",
            ws,
            "--set",
            &batch,
            "--set",
            "train.lr=1e-9",
        ];
        train_stage2(dir, &stage1, &extra)
    };
    let (a, b) = (tmp_dir("stage2-eq-ws2"), tmp_dir("stage2-eq-ws1"));
    assert_success(&stage2(&a.join("run"), "2", "1"), "stage 2 ws2 b1");
    assert_success(&stage2(&b.join("run"), "1", "2"), "stage 2 ws1 b2");
    assert!(metrics(&a.join("run"))[0]["planning_loss_reg_refined"].is_number());
    assert_same_steps(&a.join("run"), &b.join("run"), 3);
    // One step at the config's own learning rate: the gradients are taken at identical
    // parameters, so after AdamW every parameter but the zero-gradient ones agrees to 1e-5.
    let one_step = |dir: &Path, ws: &str, batch: &str| {
        let batch = format!("train.batch={batch}");
        let extra = ["--world-size", ws, "--set", &batch, "--stop-after", "1"];
        train_stage2(dir, &stage1, &extra)
    };
    let (a1, b1) = (tmp_dir("stage2-eq1-ws2"), tmp_dir("stage2-eq1-ws1"));
    assert_success(
        &one_step(&a1.join("run"), "2", "1"),
        "stage 2 ws2 b1, 1 step",
    );
    assert_success(
        &one_step(&b1.join("run"), "1", "2"),
        "stage 2 ws1 b2, 1 step",
    );
    assert!(metrics(&a1.join("run"))[0]["lr"].as_f64().unwrap() > 1e-5);
    assert_data_parallel_equivalent(&a1.join("run"), &b1.join("run"), 1);
}

/// An interrupted pipeline resumes: stage 1 stopped after 2 of its 3 steps, then the pipeline
/// continues it and runs the rest; every run ends bit-identical to the uninterrupted pipeline.
fn check_interrupted_pipeline_resumes(root_dir: &Path) {
    let root2 = tmp_dir("pipeline-resumed");
    let mut args = vec![
        "train".to_string(),
        "--config".into(),
        "configs/synth-tiny/stage1.toml".into(),
        "--run-dir".into(),
        root2.join("stage1").display().to_string(),
        "--no-progress".into(),
        "--stop-after".into(),
        "2".into(),
    ];
    args.extend(quick_sets());
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    assert_success(&run(&refs), "stage 1, stopped after 2 steps");
    let out = pipeline(&root2);
    assert_success(&out, "momad pipeline (resumed)");
    let err = stderr(&out);
    assert!(err.contains("stage1: resuming from step 2 of 3"), "{err}");
    for name in ["stage1", "momad", "sparsedrive"] {
        assert_eq!(
            final_weights(&root2.join(name)),
            final_weights(&root_dir.join(name)),
            "{name}: resumed pipeline ≡ uninterrupted pipeline"
        );
    }
}

/// Stage 2 without a usable stage-1 run fails before training, naming the key: a missing path
/// (caught before any worker starts) and a folder without weights (reported by the workers);
/// and from a stage-1 run of another shape, the error names the parameter and both shapes.
fn check_stage2_init_errors(root_dir: &Path) {
    let stage1 = root_dir.join("stage1");
    let bad = tmp_dir("stage2-no-init");
    std::fs::create_dir_all(bad.join("empty")).unwrap();
    for (init, expect) in [
        ("nothing-here", "no such file or directory"),
        ("empty", "not a weights file"),
    ] {
        let out = train_stage2(&bad.join(format!("run-{init}")), &bad.join(init), &[]);
        assert!(!out.status.success());
        let err = stderr(&out);
        assert!(
            err.contains("train.init_from") && err.contains(expect),
            "{err}"
        );
    }
    // a stage-1 run of another shape: the error names the parameter and both shapes
    let out = train_stage2(
        &bad.join("run-wider"),
        &stage1,
        &["--set", "model.resnet.width_multiplier=0.5"],
    );
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("parameter `perception.backbone.")
            && err.contains("in the checkpoint but [32,"),
        "{err}"
    );
}

#[test]
fn pipeline_eval_sweep_and_reports() {
    let _g = heavy();
    let root_dir = tmp_dir("pipeline");
    let out = pipeline(&root_dir);
    assert_success(&out, "momad pipeline");
    let cmp = check_pipeline_outputs(&root_dir, &out);
    check_rerun_changes_nothing(&root_dir, &cmp);
    check_eval_world_size_1_and_mcap(&root_dir);
    check_report_compare(&root_dir);
    check_sweep(&root_dir);
    check_stage2_data_parallel(&root_dir);
    check_interrupted_pipeline_resumes(&root_dir);
    check_stage2_init_errors(&root_dir);
}
