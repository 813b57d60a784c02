//! The Markdown report of one run (`<run>/report.md`) with its loss-curve PNG (`<run>/loss.png`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::ReportError;
use super::chart_font::ChartFont;
use super::loss_curve::LossCurve;
use super::loss_plot::{LossPlot, write_loss_png};
use super::paper_layout::{
    CONSTANT_VELOCITY_LABEL, INPUT_BLIND_LABEL, PLANNING_LEGEND, long_horizon_block,
    plan_diagnostics_block, table1_block, table3_block, yardstick_block,
};
use crate::config::{self, ResolvedConfig};
use crate::eval::{EvalResults, SplitResults};
use crate::run_dir::RunDir;

/// Config keys the report lists under "what was trained" when the config has them (every scalar
/// of a `[planner]` section is listed as well).
pub const KEY_CONFIG_VALUES: [&str; 20] = [
    "train.stage",
    "train.steps",
    "train.seed",
    "train.world_size",
    "train.batch",
    "train.lr",
    "train.warmup_steps",
    "train.weight_decay",
    "train.init_from",
    "data.root",
    "data.source",
    "data.train_split",
    "data.val_split",
    "model.image_width",
    "model.image_height",
    "model.embed_dims",
    "model.det.num_anchors",
    "model.map.num_anchors",
    "model.denoise.enabled",
    "model.denoise.noise_scale",
];

/// Loaded config of a run directory (`<run>/config.toml`, the resolved config training wrote).
///
/// # Errors
/// [`ReportError::Io`] when the file cannot be read; [`ReportError::Config`] when it does not load.
pub fn load_run_config(run_dir: &Path) -> Result<ResolvedConfig, ReportError> {
    let path = RunDir::new(run_dir).config();
    let text = std::fs::read_to_string(&path).map_err(|source| ReportError::Io {
        path: path.clone(),
        source,
    })?;
    config::load_run_str(&path.display().to_string(), &text, &[])
        .map_err(|source| ReportError::Config { path, source })
}

/// How the loss chart came out.
#[derive(Debug, Clone, PartialEq)]
enum ChartStatus {
    /// Drawn (with text when a font was found).
    Drawn(LossPlot),
    /// No step with a finite loss in `metrics.jsonl`.
    NoLoss,
    /// Drawing or writing it failed (the report is written anyway).
    Failed(String),
}

/// Writes `<run_dir>/report.md` and `<run_dir>/loss.png` for `results` (what `momad eval`
/// computed) and `config` (the run's resolved config, e.g. from [`load_run_config`]). The loss
/// curve comes from `<run_dir>/metrics.jsonl`; a missing log, a missing font or a chart that cannot
/// be drawn is stated in the report and never fails it. Returns the report's path.
///
/// # Errors
/// [`ReportError::Io`] when `metrics.jsonl` exists but cannot be read or the report cannot be
/// written.
pub fn write_report(
    run_dir: &Path,
    results: &EvalResults,
    config: &ResolvedConfig,
) -> Result<PathBuf, ReportError> {
    let run = RunDir::new(run_dir);
    let curve = LossCurve::read(&run.metrics())?;
    let png = run.loss_png();
    let chart = if curve.has_loss() {
        match write_loss_png(&curve, &png, ChartFont::system()) {
            Ok(plot) => ChartStatus::Drawn(plot),
            Err(e) => ChartStatus::Failed(e.to_string()),
        }
    } else {
        ChartStatus::NoLoss
    };
    let text = render(run_dir, results, config, &curve, &chart);
    let path = run.report();
    std::fs::write(&path, text).map_err(|source| ReportError::Io {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// The value at dotted `key` of a TOML table, as report text.
fn lookup<'a>(table: &'a toml::Value, key: &str) -> Option<&'a toml::Value> {
    key.split('.').try_fold(table, |t, part| t.get(part))
}

fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn render(
    run_dir: &Path,
    r: &EvalResults,
    config: &ResolvedConfig,
    curve: &LossCurve,
    chart: &ChartStatus,
) -> String {
    let name = run_dir
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| run_dir.display().to_string());
    let cfg =
        toml::Value::try_from(&config.config).unwrap_or(toml::Value::Table(toml::Table::new()));
    let mut out = String::new();
    let _ = writeln!(out, "# Run report: {name}\n");
    let _ = writeln!(out, "## What was trained\n");
    let _ = writeln!(out, "| what | value |\n|---|---|");
    let _ = writeln!(out, "| run directory | `{}` |", run_dir.display());
    let _ = writeln!(out, "| stage | {} |", r.stage);
    let _ = writeln!(out, "| planner variant | {} |", r.variant);
    let _ = writeln!(out, "| planning horizon | {} s |", r.horizon_s);
    let total_steps = config.config.train.steps;
    let _ = writeln!(
        out,
        "| evaluated checkpoint | step {} of {total_steps} |",
        r.checkpoint_step
    );
    let (ws, b) = (config.config.train.world_size, config.config.train.batch);
    let _ = writeln!(
        out,
        "| workers × batch slots | {ws} × {b} (global batch {}) |",
        ws * b
    );
    for key in KEY_CONFIG_VALUES {
        if let Some(v) = lookup(&cfg, key) {
            let _ = writeln!(out, "| `{key}` | {} |", value_text(v));
        }
    }
    if let Some(toml::Value::Table(planner)) = cfg.get("planner") {
        for (k, v) in planner {
            if !v.is_table() {
                let _ = writeln!(out, "| `planner.{k}` | {} |", value_text(v));
            }
        }
    }
    let files: Vec<String> = config
        .files
        .iter()
        .map(|f| format!("`{}`", f.display()))
        .collect();
    let _ = writeln!(out, "| config | {} |", files.join(" → "));
    if !config.sets.is_empty() {
        let sets: Vec<String> = config.sets.iter().map(|s| format!("`--set {s}`")).collect();
        let _ = writeln!(out, "| overrides | {} |", sets.join(", "));
    }

    let _ = writeln!(out, "\n## Training loss\n");
    render_loss(&mut out, curve, chart);

    for split in &r.splits {
        render_split(&mut out, r, split);
    }
    if r.splits.is_empty() {
        let _ = writeln!(out, "\nNo evaluation splits in the results.");
    }
    out
}

fn render_loss(out: &mut String, curve: &LossCurve, chart: &ChartStatus) {
    match chart {
        ChartStatus::Drawn(plot) => {
            let _ = writeln!(out, "![training loss]({})\n", RunDir::LOSS_PNG);
            if !plot.text {
                let _ = writeln!(
                    out,
                    "No TrueType font was found ({} or the usual system paths), so the chart has no text: \
                     the thick blue line is the total loss, thin lines are the term groups ({}), red crosses \
                     mark skipped steps; x is the step.\n",
                    super::chart_font::FONT_ENV,
                    plot.groups.join(", ")
                );
            }
        }
        ChartStatus::NoLoss => {
            let _ = writeln!(
                out,
                "No step with a finite loss in `metrics.jsonl`: no loss curve.\n"
            );
        }
        ChartStatus::Failed(e) => {
            let _ = writeln!(out, "The loss curve could not be drawn: {e}\n");
        }
    }
    let finite: Vec<f64> = curve.points.iter().filter_map(|p| p.loss).collect();
    if let (Some(first), Some(last)) = (curve.points.first(), curve.points.last()) {
        let min = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let f = |v: Option<f64>| v.map(|x| format!("{x:.4}")).unwrap_or_else(|| "–".into());
        let _ = writeln!(
            out,
            "{} steps logged ({}–{}), {} skipped; loss {} at the first step, {} over the last 10 steps, minimum {}.",
            curve.points.len(),
            first.step,
            last.step,
            curve.skipped_steps().len(),
            f(first.loss),
            f(curve.tail_mean(10)),
            f(min.is_finite().then_some(min))
        );
    }
    if curve.malformed_lines > 0 {
        let _ = writeln!(
            out,
            "\n{} malformed lines of `metrics.jsonl` were ignored.",
            curve.malformed_lines
        );
    }
}

fn split_title(split: &str) -> String {
    match split {
        "val" => "validation split (nuScenes layout)".into(),
        "turning" => "Turning split".into(),
        other => format!("split `{other}`"),
    }
}

fn render_split(out: &mut String, r: &EvalResults, split: &SplitResults) {
    let _ = writeln!(
        out,
        "\n## {} — {} scenes, {} samples\n",
        split_title(&split.split),
        split.scenes,
        split.samples
    );
    let _ = writeln!(out, "### Planning (Table 1 layout)\n");
    match &split.planning {
        Some(p) => {
            let _ = writeln!(out, "{}\n", table1_block(p));
            if let Some(long) = long_horizon_block(p) {
                let _ = writeln!(out, "Long horizon (4–6 s):\n\n{long}\n");
            }
            let _ = writeln!(
                out,
                "The planner against the references on the same samples:\n\n{}\n",
                yardstick_block("planner (this run)", split)
            );
            for (label, reference) in [
                (INPUT_BLIND_LABEL, &split.input_blind),
                (CONSTANT_VELOCITY_LABEL, &split.constant_velocity),
            ] {
                if let Some(m) = reference {
                    let _ = writeln!(out, "Reference, {label}:\n\n{}\n", table1_block(m));
                }
            }
            let _ = writeln!(out, "{PLANNING_LEGEND}\n");
            let _ = writeln!(
                out,
                "{} samples evaluated, {} skipped (incomplete GT future), {} with a TPC predecessor.",
                p.n_samples, p.n_skipped, p.n_tpc_pairs
            );
            if let Some(gt) = p.gt_collision.avg(crate::metrics::Protocol::RunningMean) {
                let _ = writeln!(
                    out,
                    "The GT trajectory itself collides at {:.2} % (VAD Avg; those steps are not counted as plan collisions).",
                    100.0 * gt
                );
            }
        }
        None => {
            let _ = writeln!(out, "No planning results (stage-{} model).", r.stage);
        }
    }
    if let Some(d) = &split.plan_diagnostics {
        let _ = writeln!(
            out,
            "\n### Plan diagnostics\n\n{}",
            plan_diagnostics_block(d)
        );
    }
    let _ = writeln!(out, "\n### Perception and motion (Table 3 layout)\n");
    let _ = writeln!(out, "{}", table3_block(&r.variant, split));
    let _ = writeln!(
        out,
        "\nAMOTA is not evaluated by momad. mADE is the car minADE; planning Avg uses the VAD protocol and the paper's TPC."
    );
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::metrics::detection::{DetectionMetrics, TpErrors};
    use crate::metrics::detection_band::BandClassAp;
    use crate::metrics::map_ap::{MapClassAp, MapMetrics};
    use crate::metrics::motion::{MotionClass, MotionClassMetrics, MotionMetrics};
    use crate::metrics::{
        BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, DetectionBand, HorizonSeries, PlanDiagnostics,
        bootstrap_intervals,
    };
    use crate::report::paper_layout::tests::{planning, planning_scenes};
    use momad_dataloader::classes::{DetClass, MapClass};

    /// A split with every metric family, values shifted by `scale`.
    pub(crate) fn split(name: &str, steps: usize, scale: f64) -> SplitResults {
        let scenes = planning_scenes(steps, scale);
        let blind = planning_scenes(steps, 2.0);
        let l2 = |v: f64| HorizonSeries::from_sums(&vec![v; steps], &vec![1; steps]);
        SplitResults {
            split: name.into(),
            scenes: 4,
            samples: 40,
            planning: Some(planning(steps, scale)),
            detection: Some(DetectionMetrics {
                mean_ap: 0.4 * scale,
                mean_ap_present: Some(0.8 * scale),
                nd_score: 0.5 * scale,
                tp_errors: TpErrors {
                    trans_err: Some(0.5),
                    scale_err: Some(0.3),
                    orient_err: Some(0.6),
                    vel_err: None,
                    attr_err: Some(0.2),
                },
                tp_scores: [0.5, 0.7, 0.4, 0.0, 0.8],
                classes: vec![],
                num_samples: 40,
            }),
            map: Some(MapMetrics {
                thresholds: vec![0.5, 1.0, 1.5],
                classes: MapClass::ALL
                    .iter()
                    .map(|&class| MapClassAp {
                        class,
                        num_gts: 3,
                        num_preds: 5,
                        ap_by_threshold: vec![0.5; 3],
                        ap: 0.5 * scale,
                    })
                    .collect(),
                mean_ap: 0.55 * scale,
            }),
            motion: Some(MotionMetrics {
                classes: vec![MotionClassMetrics {
                    class: MotionClass::Car,
                    num_gt: 10,
                    num_pred: 12,
                    num_tp: 8,
                    min_ade: 0.61 * scale,
                    min_fde: 0.98 * scale,
                    miss_rate: 0.137,
                    epa: 0.4,
                }],
            }),
            constant_velocity: Some(planning(steps, 1.5)),
            input_blind: Some(planning(steps, 2.0)),
            planning_intervals: bootstrap_intervals(&scenes, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
            input_blind_intervals: bootstrap_intervals(&blind, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
            constant_velocity_intervals: None,
            planning_scenes: scenes,
            plan_diagnostics: Some(PlanDiagnostics {
                n_l2_frames: 40,
                selected_l2: l2(0.5 * scale),
                oracle_l2: l2(0.25 * scale),
                modes: 2,
                mode_histogram: vec![vec![3, 1], vec![0, 0], vec![36, 0]],
                distinct_modes: vec![2, 0, 1],
                mode_entropy_bits: vec![Some(0.811), None, Some(0.0)],
                speed_r2: Some(0.875),
                n_speed_frames: 40,
            }),
            detection_bands: vec![DetectionBand {
                min_m: 0.0,
                max_m: 20.0,
                mean_ap: 0.05,
                mean_ap_present: Some(0.5),
                classes: vec![BandClassAp {
                    class: DetClass::Car,
                    num_gt: 7,
                    ap: 0.5,
                }],
            }],
        }
    }

    /// Results of a run with a val and a turning split.
    pub(crate) fn results(variant: &str, steps: usize, scale: f64) -> EvalResults {
        EvalResults {
            run: format!("runs/{variant}"),
            stage: 2,
            variant: variant.into(),
            horizon_s: steps / 2,
            checkpoint_step: 300,
            splits: vec![
                split("val", steps, scale),
                split("turning", steps, scale * 1.2),
            ],
        }
    }

    fn resolved() -> ResolvedConfig {
        config::load_str(
            "test.toml",
            "[train]\nstage = 1\nsteps = 300\nseed = 7\n",
            &["model.denoise.noise_scale=0.1".into()],
        )
        .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn report_has_config_loss_and_every_split() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let run = tmp.path().join("my-run");
        std::fs::create_dir_all(&run).unwrap_or_else(|e| panic!("{e}"));
        let mut log = String::new();
        for step in 1..=30 {
            let skipped = step == 12;
            let loss = if skipped {
                "null".to_string()
            } else {
                format!("{}", 20.0 / step as f64)
            };
            let _ = writeln!(
                log,
                r#"{{"step":{step},"loss":{loss},"skipped":{skipped},"det_loss_box_0":1.0,"map_loss_cls_0":0.5}}"#
            );
        }
        std::fs::write(run.join("metrics.jsonl"), log).unwrap_or_else(|e| panic!("{e}"));
        let r = results("momad", 12, 1.0);
        let path = write_report(&run, &r, &resolved()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(path, run.join(RunDir::REPORT));
        let md = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{e}"));
        let png = std::fs::read(run.join(RunDir::LOSS_PNG)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(&png[1..4], b"PNG");
        for needle in [
            "# Run report: my-run",
            "| stage | 2 |",
            "| planner variant | momad |",
            "| planning horizon | 6 s |",
            "| evaluated checkpoint | step 300 of 300 |",
            "| `train.stage` | 1 |",
            "| `train.seed` | 7 |",
            "| `model.denoise.noise_scale` | 0.1 |",
            "`--set model.denoise.noise_scale=0.1`",
            "![training loss](loss.png)",
            "30 steps logged (1–30), 1 skipped",
            "## validation split (nuScenes layout) — 4 scenes, 40 samples",
            "## Turning split — 4 scenes, 40 samples",
            "| VAD running mean · TPC paper |",
            "| UniAD per-horizon † · TPC released code |",
            "Long horizon (4–6 s):",
            "| Method | det mAP | det mAP present | NDS |",
            "| momad | 0.400 | 0.800 | 0.500 | – | 55.0 | 50.0 | 0.61 |",
            "| minADE car |",
            "| planner (this run) | 0.",
            "| input-blind (per-command mean of train GT) | ",
            "| constant velocity (privileged: reads GT ego status) | ",
            "Reference, input-blind (per-command mean of train GT):",
            "95 % bootstrap intervals over 2 scenes (1000 resamples)",
            "### Plan diagnostics",
            "| oracle mode of the command | 0.25 | 0.25 | 0.25 | 0.25 |",
            "| straight | 36 | 0 | 1 | 0.00 |",
            "| left | 0 | 0 | 0 | – |",
            "Forward-speed R² of the predicted ego status against the GT (`ego_status[6]`, 40 frames): 0.875.",
            "| 0–20 m | 0.050 | 0.500 | 0.500 | – |",
        ] {
            assert!(md.contains(needle), "missing {needle:?} in\n{md}");
        }
        assert_eq!(md.matches("### Planning (Table 1 layout)").count(), 2);
        assert_eq!(md.matches("Long horizon (4–6 s):").count(), 2);
    }

    #[test]
    fn report_without_metrics_or_planning() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let mut r = results("sparsedrive", 6, 1.0);
        r.stage = 1;
        for s in &mut r.splits {
            s.planning = None;
            s.motion = None;
        }
        write_report(tmp.path(), &r, &resolved()).unwrap_or_else(|e| panic!("{e}"));
        let md = std::fs::read_to_string(tmp.path().join(RunDir::REPORT))
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(
            md.contains("No step with a finite loss in `metrics.jsonl`: no loss curve."),
            "{md}"
        );
        assert!(md.contains("No planning results (stage-1 model)."));
        assert!(!md.contains("Long horizon"));
        assert!(!tmp.path().join(RunDir::LOSS_PNG).exists());
    }

    #[test]
    fn chart_without_font_is_explained() {
        let curve = LossCurve::parse(r#"{"step":1,"loss":2.0,"det_loss_a":1.0}"#);
        let plot = LossPlot {
            path: "loss.png".into(),
            text: false,
            points: 1,
            groups: vec!["det".into()],
            skipped: 0,
        };
        let md = render(
            Path::new("r"),
            &results("momad", 6, 1.0),
            &resolved(),
            &curve,
            &ChartStatus::Drawn(plot),
        );
        assert!(md.contains("No TrueType font was found"), "{md}");
        assert!(md.contains("term groups (det)"));
    }

    #[test]
    fn run_config_round_trips() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let cfg = resolved();
        std::fs::write(tmp.path().join("config.toml"), cfg.to_toml())
            .unwrap_or_else(|e| panic!("{e}"));
        let back = load_run_config(tmp.path()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.config, cfg.config);
        assert!(matches!(
            load_run_config(&tmp.path().join("nope")),
            Err(ReportError::Io { .. })
        ));
    }
}
