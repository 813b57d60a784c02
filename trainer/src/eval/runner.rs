//! `momad eval`: predicts every frame of the validation split with worker processes (scenes
//! sharded over ranks in scene order; each rank carries its slot state from frame to frame and
//! resets it at scene starts), then computes the metrics for the validation and Turning splits.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use momad_dataloader::classes::{DetClass, MapClass};
use momad_dataloader::sample::Sample;
use momad_dataloader::source::FrameSource;
use momad_model::prediction::FramePrediction;
use momad_worker::eval_worker::{EvalPlan, read_predictions};

use super::results::{EvalResults, SplitResults};
use crate::config::ResolvedConfig;
use crate::coordinator::{TrainOptions, run_eval_workers};
use crate::metrics::{
    DetectionConfig, DetectionPrediction, DetectionSample, MapLine, MapPrediction, MapSample,
    MotionConfig, MotionPrediction, MotionSample, constant_velocity_plans, evaluate_detection,
    evaluate_map, evaluate_motion, evaluate_planning_samples,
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

/// Runs the evaluation of the run in `run_dir`.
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
    let (step, checkpoint) = match &opts.checkpoint {
        Some(c) => (checkpoint_step(c), c.clone()),
        None => momad_worker::checkpoint::latest(run_dir).with_context(|| {
            format!(
                "{} has no checkpoint to evaluate (train first)",
                run_dir.display()
            )
        })?,
    };
    let source = momad_dataloader::source::open_split(&cfg.data, &cfg.data.val_split)
        .with_context(|| format!("cannot open validation split `{}`", cfg.data.val_split))?;
    let samples: Vec<Sample> = source.samples().to_vec();
    let mut scenes: Vec<(String, usize)> = Vec::new();
    for s in &samples {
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
        checkpoint: checkpoint.clone(),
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
        run_dir: run_dir.to_path_buf(),
        resume: false,
        progress: opts.progress,
        stop_after: None,
    };
    run_eval_workers(&eval_cfg, &topts, &plan_file, samples.len()).map_err(anyhow::Error::from)?;
    let by_token = read_predictions(&plan).map_err(anyhow::Error::msg)?;
    let predictions: Vec<FramePrediction> = samples
        .iter()
        .map(|s| {
            by_token
                .get(&s.token)
                .cloned()
                .with_context(|| format!("no prediction for sample {}", s.token))
        })
        .collect::<anyhow::Result<_>>()?;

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
        splits.push(split_metrics(split, &samples, &predictions, &keep, cfg)?);
    }
    let results = EvalResults {
        run: run_dir.display().to_string(),
        stage: cfg.train.stage,
        variant: variant_name(resolved),
        horizon_s: horizon_s(resolved),
        checkpoint_step: step,
        splits,
    };
    momad_worker::checkpoint::write_json(&eval_dir.join("results.json"), &results)?;
    Ok(Evaluation {
        results,
        samples,
        predictions,
        source,
    })
}

fn checkpoint_step(dir: &Path) -> u64 {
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

fn split_metrics(
    split: &str,
    samples: &[Sample],
    predictions: &[FramePrediction],
    keep: &[usize],
    cfg: &crate::config::JobConfig,
) -> anyhow::Result<SplitResults> {
    let sub: Vec<Sample> = keep.iter().map(|&i| samples[i].clone()).collect();
    let preds: Vec<&FramePrediction> = keep.iter().map(|&i| &predictions[i]).collect();
    let scenes = {
        let mut v: Vec<&str> = sub.iter().map(|s| s.scene_name.as_str()).collect();
        v.dedup();
        v.len()
    };
    if sub.is_empty() {
        return Ok(SplitResults {
            split: split.into(),
            scenes: 0,
            samples: 0,
            planning: None,
            detection: None,
            map: None,
            motion: None,
            constant_velocity: None,
        });
    }
    let planning = if preds.iter().all(|p| p.plan.is_some()) {
        let plans: Vec<Vec<[f64; 2]>> = preds
            .iter()
            .map(|p| {
                p.plan
                    .as_ref()
                    .map(|pl| {
                        pl.trajectory
                            .iter()
                            .map(|q| [q[0] as f64, q[1] as f64])
                            .collect()
                    })
                    .unwrap_or_default()
            })
            .collect();
        let steps = cfg.planner.ego_future_steps;
        Some(
            evaluate_planning_samples(&sub, &plans, steps)
                .with_context(|| format!("planning metrics of split {split}"))?,
        )
    } else {
        None
    };
    let constant_velocity = match planning {
        Some(_) => {
            let steps = cfg.planner.ego_future_steps;
            let plans = constant_velocity_plans(&sub, steps);
            Some(
                evaluate_planning_samples(&sub, &plans, steps)
                    .with_context(|| format!("constant-velocity reference of split {split}"))?,
            )
        }
        None => None,
    };
    let det_samples: Vec<DetectionSample> = sub
        .iter()
        .zip(&preds)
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
        .collect();
    let detection = Some(
        evaluate_detection(&det_samples, &DetectionConfig::default())
            .with_context(|| format!("detection metrics of split {split}"))?,
    );
    let map_samples: Vec<MapSample> = sub
        .iter()
        .zip(&preds)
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
        .collect();
    let map =
        Some(evaluate_map(&map_samples).with_context(|| format!("map metrics of split {split}"))?);
    let motion = if preds
        .iter()
        .any(|p| p.boxes.iter().any(|b| b.motion.is_some()))
    {
        let ms: Vec<MotionSample> = sub
            .iter()
            .zip(&preds)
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
                                .map(|mode| {
                                    mode.iter().map(|q| [q[0] as f64, q[1] as f64]).collect()
                                })
                                .collect(),
                        })
                    })
                    .collect();
                MotionSample::from_sample(s, mp)
            })
            .collect();
        Some(
            evaluate_motion(&ms, &MotionConfig::default())
                .with_context(|| format!("motion metrics of split {split}"))?,
        )
    } else {
        None
    };
    Ok(SplitResults {
        split: split.into(),
        scenes,
        samples: sub.len(),
        planning,
        detection,
        map,
        motion,
        constant_velocity,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_are_sharded_contiguously_and_balanced() {
        let scenes: Vec<(String, usize)> = (0..5).map(|i| (format!("s{i}"), 10)).collect();
        let s = shard_scenes(&scenes, 2);
        assert_eq!(s, vec![vec!["s0", "s1", "s2"], vec!["s3", "s4"]]);
        let one = shard_scenes(&scenes, 1);
        assert_eq!(one[0].len(), 5);
    }
}
