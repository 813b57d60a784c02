//! `momad eval`: predicts every frame of the validation split with worker processes (scenes
//! sharded over ranks in scene order; each rank carries its slot state from frame to frame and
//! resets it at scene starts), then computes the metrics for the validation and Turning splits.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use momad_dataloader::classes::{DetClass, MapClass};
use momad_dataloader::sample::Sample;
use momad_dataloader::source::FrameSource;
use momad_model::motion::motion_planning_head::EGO_STATUS_FORWARD_SPEED;
use momad_model::prediction::FramePrediction;
use momad_worker::batch::plan_command;
use momad_worker::eval_worker::{EvalPlan, read_predictions};

use super::results::{EvalResults, SplitResults};
use crate::config::ResolvedConfig;
use crate::coordinator::{TrainOptions, run_eval_workers};
use crate::metrics::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, CommandMean, DISTANCE_BANDS_M, DetectionConfig,
    DetectionPrediction, DetectionSample, MapLine, MapPrediction, MapSample, MotionConfig,
    MotionPrediction, MotionSample, PlanChoice, PlanDiagnostics, PlanningFrame, PlanningIntervals,
    PlanningMetrics, ScenePlanningSums, bootstrap_intervals, constant_velocity_plans,
    evaluate_detection, evaluate_detection_bands, evaluate_map, evaluate_motion, planning_frames,
    planning_outcomes, scene_planning_sums,
};
use crate::run_dir::RunDir;

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The `momad` binary (workers re-execute it).
    pub exe: PathBuf,
    /// Worker processes.
    pub world_size: usize,
    /// Checkpoint folder (default: the newest of the run).
    pub checkpoint: Option<PathBuf>,
    /// Splits to report (`val`, `turning`).
    pub splits: Vec<String>,
    /// Progress bar.
    pub progress: bool,
}

/// Everything an evaluation produced, for reports and exports.
pub struct Evaluation {
    /// The metrics.
    pub results: EvalResults,
    /// Validation samples in canonical order.
    pub samples: Vec<Sample>,
    /// Their predictions, same order.
    pub predictions: Vec<FramePrediction>,
    /// The validation split's frames.
    pub source: Box<dyn FrameSource>,
}

/// Splits `scenes` (with frame counts, in order) into `n` contiguous groups of similar size.
pub fn shard_scenes(scenes: &[(String, usize)], n: usize) -> Vec<Vec<String>> {
    let total: usize = scenes.iter().map(|s| s.1).sum();
    let mut out = vec![Vec::new(); n.max(1)];
    let mut acc = 0usize;
    for (name, len) in scenes {
        let r = ((acc * out.len()) / total.max(1)).min(out.len() - 1);
        out[r].push(name.clone());
        acc += len;
    }
    out
}

/// Runs the evaluation of the run in `run_dir`. Writes only the workers' plan and predictions
/// under `<run>/eval/`; the caller saves the results (`run_queue::save_results`).
///
/// # Errors
/// Missing checkpoints or data, worker failures, metric errors — each naming what failed.
pub fn evaluate(
    run_dir: &Path,
    resolved: &ResolvedConfig,
    opts: &EvalOptions,
) -> anyhow::Result<Evaluation> {
    let cfg = &resolved.config;
    let run = RunDir::new(run_dir);
    super::worker_agreement::check_worker_agreement(run_dir, resolved)?;
    let (step, checkpoint) = match &opts.checkpoint {
        Some(c) => {
            let c = resolve_checkpoint(run_dir, c)?;
            (checkpoint_step(&c), c)
        }
        None => momad_worker::checkpoint::latest(run_dir).with_context(|| {
            format!(
                "{} has no checkpoint to evaluate (train first)",
                run_dir.display()
            )
        })?,
    };
    let source = momad_dataloader::split_source::open_split(&cfg.data, &cfg.data.val_split)
        .with_context(|| format!("cannot open validation split `{}`", cfg.data.val_split))?;
    let samples: Vec<Sample> = source.samples().to_vec();
    let predictions = predict(&run, resolved, opts, &checkpoint, &samples)?;

    let command_mean = if predictions.iter().all(|p| p.plan.is_some()) {
        fit_command_mean(cfg)
    } else {
        None
    };
    let turning = momad_dataloader::turning::turning_scenes(&samples, cfg.data.turning_threshold_m);
    let mut splits = Vec::new();
    for split in &opts.splits {
        let keep: Vec<usize> = match split.as_str() {
            "val" => (0..samples.len()).collect(),
            "turning" => (0..samples.len())
                .filter(|&i| turning.contains(&samples[i].scene_name))
                .collect(),
            other => anyhow::bail!("unknown evaluation split `{other}`; allowed: val, turning"),
        };
        splits.push(split_metrics(
            split,
            &samples,
            &predictions,
            &keep,
            cfg,
            command_mean.as_ref(),
        )?);
    }
    let results = EvalResults {
        run: run_dir.display().to_string(),
        stage: cfg.train.stage,
        variant: variant_name(resolved),
        horizon_s: horizon_s(resolved),
        checkpoint_step: step,
        splits,
    };
    Ok(Evaluation {
        results,
        samples,
        predictions,
        source,
    })
}

/// Runs the evaluation workers on `checkpoint` over `samples` (sharded by scene) and returns
/// their predictions in sample order.
fn predict(
    run: &RunDir,
    resolved: &ResolvedConfig,
    opts: &EvalOptions,
    checkpoint: &Path,
    samples: &[Sample],
) -> anyhow::Result<Vec<FramePrediction>> {
    let cfg = &resolved.config;
    let mut scenes: Vec<(String, usize)> = Vec::new();
    for s in samples {
        match scenes.last_mut() {
            Some((n, c)) if *n == s.scene_name => *c += 1,
            _ => scenes.push((s.scene_name.clone(), 1)),
        }
    }
    let world = opts.world_size.max(1).min(scenes.len().max(1));
    let eval_dir = run.eval();
    std::fs::create_dir_all(run.logs())
        .with_context(|| format!("cannot create {}", run.logs().display()))?;
    std::fs::create_dir_all(&eval_dir)
        .with_context(|| format!("cannot create {}", eval_dir.display()))?;
    let plan = EvalPlan {
        split: cfg.data.val_split.clone(),
        checkpoint: checkpoint.to_path_buf(),
        scenes: shard_scenes(&scenes, world),
        outputs: (0..world)
            .map(|r| eval_dir.join(format!("predictions-rank{r}.jsonl")))
            .collect(),
        max_boxes: 300,
        collision_rescore: cfg.eval.collision_rescore,
    };
    for p in &plan.outputs {
        let _ = std::fs::remove_file(p);
    }
    let plan_file = eval_dir.join("plan.json");
    momad_worker::checkpoint::write_json(&plan_file, &plan)?;
    let mut eval_cfg = resolved.clone();
    eval_cfg.config.train.world_size = world;
    let topts = TrainOptions {
        exe: opts.exe.clone(),
        run_dir: run.root().to_path_buf(),
        resume: false,
        progress: opts.progress,
        stop_after: None,
        host: None,
    };
    run_eval_workers(&eval_cfg, &topts, &plan_file, samples.len()).map_err(anyhow::Error::from)?;
    let by_token = read_predictions(&plan)?;
    samples
        .iter()
        .map(|s| {
            by_token
                .get(&s.token)
                .cloned()
                .with_context(|| format!("no prediction for sample {}", s.token))
        })
        .collect()
}

/// The checkpoint folder `--checkpoint` names: the path as given, or, when it is relative and
/// not there, the same path inside the run directory (`--checkpoint checkpoints/step-002000`).
///
/// # Errors
/// When neither holds a `model.safetensors`, naming both and listing the run's checkpoints.
fn resolve_checkpoint(run_dir: &Path, given: &Path) -> anyhow::Result<PathBuf> {
    let has_model = |dir: &Path| momad_worker::checkpoint::weights_file(dir).is_file();
    if has_model(given) {
        return Ok(given.to_path_buf());
    }
    let inside = run_dir.join(given);
    if given.is_relative() && has_model(&inside) {
        return Ok(inside);
    }
    let tried = if given.is_relative() {
        format!(" nor in {}", inside.display())
    } else {
        String::new()
    };
    let names: Vec<String> = momad_worker::checkpoint::list(run_dir)
        .iter()
        .filter_map(|(_, dir)| Some(dir.strip_prefix(run_dir).ok()?.display().to_string()))
        .collect();
    let known = if names.is_empty() {
        "it has none".to_string()
    } else {
        format!("it has {}", names.join(", "))
    };
    anyhow::bail!(
        "checkpoint {}: no model.safetensors there{tried} ({} is the run directory; {known})",
        given.display(),
        run_dir.display()
    )
}

/// The step of a checkpoint folder: from its `state.json` (so a copied or renamed folder keeps
/// its step), else from its `step-NNNNNN` name, else 0.
fn checkpoint_step(dir: &Path) -> u64 {
    if let Ok(state) = momad_worker::checkpoint::read_json::<momad_worker::runner::RunState>(
        &dir.join("state.json"),
    ) {
        return state.step;
    }
    dir.file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_prefix("step-"))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0)
}

fn variant_name(resolved: &ResolvedConfig) -> String {
    serde_json::to_value(&resolved.config.planner.variant)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_else(|| "momad".into())
}

fn horizon_s(resolved: &ResolvedConfig) -> usize {
    resolved.config.planner.ego_future_steps / 2
}

/// The input-blind reference planner fitted on the training split (`None`, with a warning, when
/// the split cannot be opened: the evaluation goes on without that row).
fn fit_command_mean(cfg: &crate::config::JobConfig) -> Option<CommandMean> {
    match momad_dataloader::split_source::open_split(&cfg.data, &cfg.data.train_split) {
        Ok(train) => Some(CommandMean::fit(
            train.samples(),
            cfg.planner.ego_future_steps,
            |s| plan_command(s, &cfg.planner),
        )),
        Err(e) => {
            tracing::warn!(
                "no input-blind reference: cannot open training split `{}`: {e}",
                cfg.data.train_split
            );
            None
        }
    }
}

/// Planning metrics and per-scene totals of `plans` on `frames` (whose own plans are replaced).
fn planning_of(
    frames: &[PlanningFrame],
    plans: Vec<Vec<[f64; 2]>>,
    scene_of: &[&str],
    steps: usize,
) -> Result<(PlanningMetrics, Vec<ScenePlanningSums>), crate::metrics::MetricsError> {
    let frames: Vec<PlanningFrame> = frames
        .iter()
        .zip(plans)
        .map(|(f, plan)| PlanningFrame { plan, ..f.clone() })
        .collect();
    let outcomes = planning_outcomes(&frames, steps)?;
    Ok((
        PlanningMetrics::from_outcomes(&outcomes, steps),
        scene_planning_sums(&outcomes, scene_of, steps),
    ))
}

fn intervals(scenes: &[ScenePlanningSums]) -> Option<PlanningIntervals> {
    bootstrap_intervals(scenes, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)
}

/// Every metric of one split: the frames `keep` of `samples` and their predictions.
fn split_metrics(
    split: &str,
    samples: &[Sample],
    predictions: &[FramePrediction],
    keep: &[usize],
    cfg: &crate::config::JobConfig,
    command_mean: Option<&CommandMean>,
) -> anyhow::Result<SplitResults> {
    let sub: Vec<Sample> = keep.iter().map(|&i| samples[i].clone()).collect();
    let preds: Vec<&FramePrediction> = keep.iter().map(|&i| &predictions[i]).collect();
    let scenes = {
        let mut v: Vec<&str> = sub.iter().map(|s| s.scene_name.as_str()).collect();
        v.dedup();
        v.len()
    };
    if sub.is_empty() {
        return Ok(SplitResults::empty(split));
    }
    let mut out = SplitResults {
        scenes,
        samples: sub.len(),
        ..SplitResults::empty(split)
    };
    let plan_preds: Option<Vec<&momad_model::prediction::PlanPrediction>> =
        preds.iter().map(|p| p.plan.as_ref()).collect();
    if let Some(plan_preds) = plan_preds {
        planning_results(&mut out, split, &sub, &plan_preds, cfg, command_mean)?;
    }
    let det_samples = detection_samples(&sub, &preds);
    out.detection = Some(
        evaluate_detection(&det_samples, &DetectionConfig::default())
            .with_context(|| format!("detection metrics of split {split}"))?,
    );
    out.detection_bands =
        evaluate_detection_bands(&det_samples, &DetectionConfig::default(), &DISTANCE_BANDS_M)
            .with_context(|| format!("detection AP by distance of split {split}"))?;
    let map_samples = map_samples(&sub, &preds);
    out.map =
        Some(evaluate_map(&map_samples).with_context(|| format!("map metrics of split {split}"))?);
    out.motion = if preds
        .iter()
        .any(|p| p.boxes.iter().any(|b| b.motion.is_some()))
    {
        let ms = motion_samples(&sub, &preds);
        Some(
            evaluate_motion(&ms, &MotionConfig::default())
                .with_context(|| format!("motion metrics of split {split}"))?,
        )
    } else {
        None
    };
    Ok(out)
}

/// The planning rows of one split: the model's plans, the constant-velocity and (with
/// `command_mean`) input-blind references, their scene intervals and the plan diagnostics.
fn planning_results(
    out: &mut SplitResults,
    split: &str,
    sub: &[Sample],
    plan_preds: &[&momad_model::prediction::PlanPrediction],
    cfg: &crate::config::JobConfig,
    command_mean: Option<&CommandMean>,
) -> anyhow::Result<()> {
    let steps = cfg.planner.ego_future_steps;
    let scene_of: Vec<&str> = sub.iter().map(|s| s.scene_token.as_str()).collect();
    let plans: Vec<Vec<[f64; 2]>> = plan_preds
        .iter()
        .map(|pl| {
            pl.trajectory
                .iter()
                .map(|q| [f64::from(q[0]), f64::from(q[1])])
                .collect()
        })
        .collect();
    let frames = planning_frames(sub, &plans, steps)
        .with_context(|| format!("planning frames of split {split}"))?;
    let (planning, scene_sums) = planning_of(&frames, plans, &scene_of, steps)
        .with_context(|| format!("planning metrics of split {split}"))?;
    let (cv, cv_scenes) = planning_of(
        &frames,
        constant_velocity_plans(sub, steps),
        &scene_of,
        steps,
    )
    .with_context(|| format!("constant-velocity reference of split {split}"))?;
    if let Some(mean) = command_mean {
        let (blind, blind_scenes) = planning_of(
            &frames,
            mean.plans(sub, |s| plan_command(s, &cfg.planner)),
            &scene_of,
            steps,
        )
        .with_context(|| format!("input-blind reference of split {split}"))?;
        out.input_blind = Some(blind);
        out.input_blind_intervals = intervals(&blind_scenes);
    }
    out.planning = Some(planning);
    out.planning_intervals = intervals(&scene_sums);
    out.planning_scenes = scene_sums;
    out.constant_velocity = Some(cv);
    out.constant_velocity_intervals = intervals(&cv_scenes);
    let choices: Vec<PlanChoice<'_>> = plan_preds.iter().map(|p| plan_choice(p)).collect();
    out.plan_diagnostics = Some(PlanDiagnostics::compute(sub, &choices, steps));
    Ok(())
}

/// Detection samples (GT and predicted boxes, global frame) of one split.
fn detection_samples(sub: &[Sample], preds: &[&FramePrediction]) -> Vec<DetectionSample> {
    sub.iter()
        .zip(preds)
        .map(|(s, p)| {
            let dets = p
                .boxes
                .iter()
                .filter_map(|b| {
                    let class = DetClass::from_index(b.label)?;
                    Some(DetectionPrediction::from_lidar_box(
                        s,
                        class,
                        b.center.map(f64::from),
                        b.size_lwh.map(|v| f64::from(v.max(1e-3))),
                        f64::from(b.yaw),
                        b.velocity.map(f64::from),
                        f64::from(b.score),
                    ))
                })
                .collect();
            DetectionSample::from_sample(s, dets)
        })
        .collect()
}

/// Map samples (GT and predicted polylines) of one split.
fn map_samples(sub: &[Sample], preds: &[&FramePrediction]) -> Vec<MapSample> {
    sub.iter()
        .zip(preds)
        .map(|(s, p)| MapSample {
            token: s.token.clone(),
            gt: s.map.iter().map(MapLine::from_element).collect(),
            predictions: p
                .map
                .iter()
                .filter_map(|m| {
                    Some(MapPrediction {
                        class: *MapClass::ALL.get(m.label)?,
                        points: m
                            .points
                            .iter()
                            .map(|q| [q[0] as f64, q[1] as f64])
                            .collect(),
                        score: f64::from(m.score),
                    })
                })
                .collect(),
        })
        .collect()
}

/// Motion samples (GT futures and predicted modes, global frame) of one split.
fn motion_samples(sub: &[Sample], preds: &[&FramePrediction]) -> Vec<MotionSample> {
    sub.iter()
        .zip(preds)
        .map(|(s, p)| {
            let l2g = s.lidar2global();
            let mp = p
                .boxes
                .iter()
                .filter_map(|b| {
                    let class = DetClass::from_index(b.label)?;
                    let m = b.motion.as_ref()?;
                    let g = l2g.transform_point3(glam::DVec3::new(
                        b.center[0] as f64,
                        b.center[1] as f64,
                        b.center[2] as f64,
                    ));
                    Some(MotionPrediction {
                        class,
                        translation: g.to_array(),
                        score: f64::from(b.score),
                        modes: m
                            .modes
                            .iter()
                            .map(|mode| mode.iter().map(|q| [q[0] as f64, q[1] as f64]).collect())
                            .collect(),
                    })
                })
                .collect();
            MotionSample::from_sample(s, mp)
        })
        .collect()
}

/// The plan diagnostics' view of a predicted plan.
fn plan_choice(p: &momad_model::prediction::PlanPrediction) -> PlanChoice<'_> {
    PlanChoice {
        command: p.command,
        candidates: &p.candidates,
        selected_mode: p.selected_mode,
        trajectory: &p.trajectory,
        forward_speed: p.ego_status.get(EGO_STATUS_FORWARD_SPEED).copied(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::Protocol;
    use crate::metrics::test_samples::sample;
    use momad_dataloader::classes::Command;
    use momad_model::prediction::PlanPrediction;

    #[test]
    fn the_predicted_and_the_gt_ego_status_share_the_speed_index() {
        assert_eq!(
            EGO_STATUS_FORWARD_SPEED,
            momad_dataloader::sample::EGO_STATUS_FORWARD_SPEED
        );
    }

    #[test]
    fn a_relative_checkpoint_is_found_in_the_run_directory_and_a_missing_one_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path().join("run");
        let ck = run.join("checkpoints").join("step-002000");
        std::fs::create_dir_all(&ck).unwrap();
        std::fs::write(ck.join("model.safetensors"), b"").unwrap();
        std::fs::write(ck.join("state.json"), b"{}").unwrap();
        // relative to the run directory (the current directory does not hold it)
        let rel = Path::new("checkpoints/step-002000");
        assert_eq!(resolve_checkpoint(&run, rel).unwrap(), ck);
        // a path that exists as given wins
        assert_eq!(resolve_checkpoint(&run, &ck).unwrap(), ck);
        let err = resolve_checkpoint(&run, Path::new("checkpoints/step-004000"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("checkpoints/step-004000"), "{err}");
        assert!(err.contains("it has checkpoints/step-002000"), "{err}");
        let err = resolve_checkpoint(&tmp.path().join("empty"), &ck.with_file_name("nope"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("it has none"), "{err}");
    }

    #[test]
    fn checkpoint_step_reads_the_state_then_the_folder_name() {
        let tmp = tempfile::tempdir().unwrap();
        let named = tmp.path().join("step-000420");
        std::fs::create_dir(&named).unwrap();
        assert_eq!(checkpoint_step(&named), 420);
        let copied = tmp.path().join("copy-of-a-checkpoint");
        std::fs::create_dir(&copied).unwrap();
        assert_eq!(checkpoint_step(&copied), 0);
        // a `state.json` as `momad train` writes it
        let state = r#"{"step":1000,"stream":{"step":1000,"epoch":0,"cursor":4,"slots":[]},
            "nonfinite_streak":0,"skipped_total":0,"params_hash":1,"world_size":2,"batch":1,
            "seed":0,"device":"flex"}"#;
        std::fs::write(copied.join("state.json"), state).unwrap();
        assert_eq!(checkpoint_step(&copied), 1000);
    }

    /// Two scenes of 8 straight frames at 5 m/s; the planner's reported plan is offset sideways
    /// by 0.5 m (scene a) or 1 m (scene b) while its straight mode 0 is the GT.
    fn scenes_and_predictions() -> (Vec<Sample>, Vec<FramePrediction>) {
        let gt: Vec<[f32; 2]> = vec![[0.0, 2.5]; 6];
        let mut samples = Vec::new();
        let mut preds = Vec::new();
        for (scene, offset) in [("a", 0.5f32), ("b", 1.0)] {
            for f in 0..8 {
                samples.push(sample(scene, f, &gt, Command::Straight, 5.0));
                let exact: Vec<[f32; 2]> = (1..=6).map(|k| [0.0, 2.5 * k as f32]).collect();
                let shifted: Vec<[f32; 2]> = exact.iter().map(|p| [p[0] + offset, p[1]]).collect();
                let candidates: Vec<Vec<[f32; 2]>> = (0..Command::COUNT)
                    .flat_map(|_| [exact.clone(), shifted.clone()])
                    .collect();
                preds.push(FramePrediction {
                    plan: Some(PlanPrediction {
                        command: Command::Straight.index(),
                        scores: vec![0.0; candidates.len()],
                        candidates,
                        selected_mode: 2 * Command::Straight.index() + 1,
                        trajectory: shifted,
                        ttm_index: None,
                        ego_status: vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0 + offset, 0.0, 0.0, 0.0],
                    }),
                    ..FramePrediction::default()
                });
            }
        }
        (samples, preds)
    }

    #[test]
    fn split_metrics_have_references_intervals_and_diagnostics() {
        let cfg = crate::config::load_str("t.toml", "[train]\nstage = 1\n", &[])
            .unwrap_or_else(|e| panic!("{e}"))
            .config;
        assert_eq!(cfg.planner.ego_future_steps, 6);
        let (samples, preds) = scenes_and_predictions();
        let keep: Vec<usize> = (0..samples.len()).collect();
        let mean = CommandMean::fit(&samples, 6, |s| plan_command(s, &cfg.planner));
        let r = split_metrics("val", &samples, &preds, &keep, &cfg, Some(&mean))
            .unwrap_or_else(|e| panic!("{e:#}"));
        let p = Protocol::RunningMean;
        let avg =
            |m: &Option<PlanningMetrics>| m.as_ref().and_then(|m| m.l2.avg(p)).unwrap_or(f64::NAN);
        assert!((avg(&r.planning) - 0.75).abs() < 1e-6);
        // Every GT is the same straight line: the input-blind mean is exact, and so is the
        // constant-velocity plan (5 m/s forward = lidar +y).
        assert!(avg(&r.input_blind).abs() < 1e-6);
        assert!(avg(&r.constant_velocity).abs() < 1e-6);
        let i = r
            .planning_intervals
            .as_ref()
            .and_then(|i| i.l2_avg)
            .unwrap_or_else(|| panic!("interval"));
        assert!(
            i.low >= 0.5 - 1e-6
                && i.high <= 1.0 + 1e-6
                && i.low < i.estimate
                && i.estimate < i.high,
            "{i:?}"
        );
        assert_eq!(r.planning_scenes.len(), 2);
        assert!(r.input_blind_intervals.is_some() && r.constant_velocity_intervals.is_some());
        let d = r
            .plan_diagnostics
            .clone()
            .unwrap_or_else(|| panic!("diagnostics"));
        assert!(d.oracle_l2.avg(p).unwrap_or(f64::NAN).abs() < 1e-6);
        assert!((d.selected_l2.avg(p).unwrap_or(f64::NAN) - 0.75).abs() < 1e-6);
        assert_eq!(d.mode_histogram[Command::Straight.index()], vec![0, 16]);
        // Predicted speed 4.5 / 5.0 against a constant GT 5.0: no R².
        assert_eq!(d.speed_r2, None);
        assert_eq!(r.detection_bands.len(), 3);
        let back: SplitResults =
            serde_json::from_str(&serde_json::to_string(&r).unwrap_or_default())
                .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.planning_scenes, r.planning_scenes);
        assert_eq!(back.plan_diagnostics, r.plan_diagnostics);
    }

    #[test]
    fn scenes_are_sharded_contiguously_and_balanced() {
        let scenes: Vec<(String, usize)> = (0..5).map(|i| (format!("s{i}"), 10)).collect();
        let s = shard_scenes(&scenes, 2);
        assert_eq!(s, vec![vec!["s0", "s1", "s2"], vec!["s3", "s4"]]);
        let one = shard_scenes(&scenes, 1);
        assert_eq!(one[0].len(), 5);
    }
}
