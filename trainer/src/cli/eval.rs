//! `momad eval`: predictions over the validation split with worker processes, metrics for the
//! validation and Turning splits, `<run>/eval/results.json`, `<run>/report.md`, optional MCAP.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use super::CliError;
use crate::config::ResolvedConfig;
use crate::eval::{EvalOptions, EvalResults, Evaluation, evaluate};
use crate::report::{compare, load_run_config, write_report};

/// Arguments of `momad eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Run directory written by `momad train`.
    pub run_dir: PathBuf,
    /// Split to report (repeatable): `val` (the whole validation split) or `turning` (its
    /// Turning-nuScenes scenes). Default: val, plus turning when `eval.turning` is on.
    #[arg(long = "split", value_parser = ["val", "turning"])]
    pub splits: Vec<String>,
    /// Worker processes (default: train.world_size of the run).
    #[arg(long)]
    pub world_size: Option<usize>,
    /// Checkpoint folder to evaluate: a path, or one inside the run directory
    /// (`checkpoints/step-002000`). Default: the newest of the run.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Also write the validation frames with GT, predictions and plans to this MCAP file.
    #[arg(long, value_name = "OUT")]
    pub mcap: Option<PathBuf>,
    /// Print a line every few seconds instead of a progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Print the results as JSON instead of Markdown tables.
    #[arg(long)]
    pub json: bool,
}

/// The splits to report by default.
pub(crate) fn default_splits(resolved: &ResolvedConfig) -> Vec<String> {
    let mut s = vec!["val".to_string()];
    if resolved.config.eval.turning {
        s.push("turning".into());
    }
    s
}

/// Evaluates a trained run with worker processes, writing neither `<run>/eval/results.json` nor
/// the report: `momad eval` ([`evaluate_run`]) and the run queue of `momad pipeline` and
/// `momad sweep` (`run_queue::save_results`) each write them once.
pub(crate) fn evaluate_with_workers(
    run_dir: &Path,
    resolved: &ResolvedConfig,
    splits: Vec<String>,
    world_size: Option<usize>,
    checkpoint: Option<PathBuf>,
    progress: bool,
) -> anyhow::Result<Evaluation> {
    let exe = std::env::current_exe().context("cannot find the momad binary to start workers")?;
    let opts = EvalOptions {
        exe,
        world_size: world_size.unwrap_or(resolved.config.train.world_size),
        checkpoint,
        splits,
        progress,
    };
    evaluate(run_dir, resolved, &opts)
}

/// Evaluates a trained run and writes its report (`momad eval`).
pub(crate) fn evaluate_run(
    run_dir: &Path,
    resolved: &ResolvedConfig,
    splits: Vec<String>,
    world_size: Option<usize>,
    checkpoint: Option<PathBuf>,
    progress: bool,
    mcap: Option<&Path>,
) -> anyhow::Result<EvalResults> {
    let ev = evaluate_with_workers(run_dir, resolved, splits, world_size, checkpoint, progress)?;
    crate::run_queue::save_results(run_dir, &ev.results)?;
    let report = write_report(run_dir, &ev.results, resolved)
        .with_context(|| format!("cannot write the report of {}", run_dir.display()))?;
    eprintln!("momad: report written to {}", report.display());
    if let Some(out) = mcap {
        let summary = crate::eval::mcap_export::export_mcap(
            out,
            &ev.samples,
            &ev.predictions,
            ev.source.as_ref(),
        )
        .with_context(|| format!("cannot export {}", out.display()))?;
        eprintln!(
            "momad: wrote {} ({} frames, {} scenes, {} messages, {:.1} MB)",
            summary.path.display(),
            summary.frames,
            summary.scenes,
            summary.messages,
            summary.bytes as f64 / 1e6
        );
    }
    Ok(ev.results)
}

/// Runs `momad eval`.
pub fn run(args: EvalArgs) -> Result<(), CliError> {
    let resolved = load_run_config(&args.run_dir).map_err(|e| {
        CliError::Usage(anyhow::anyhow!(
            "{e} (is {} a run directory written by `momad train`?)",
            args.run_dir.display()
        ))
    })?;
    let splits = if args.splits.is_empty() {
        default_splits(&resolved)
    } else {
        args.splits.clone()
    };
    let results = evaluate_run(
        &args.run_dir,
        &resolved,
        splits,
        args.world_size,
        args.checkpoint.clone(),
        !args.no_progress,
        args.mcap.as_deref(),
    )?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&results).context("cannot serialise the results")?
        );
    } else {
        let name = args
            .run_dir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_else(|| "run".into());
        println!("{}", compare(&[(name.as_str(), &results)]));
    }
    Ok(())
}
