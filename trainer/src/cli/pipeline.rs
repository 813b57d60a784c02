//! `momad pipeline`: stage 1, then every stage-2 run of the pipeline file from it, each evaluated
//! and reported, then `<root>/comparison.md`. Finished runs are skipped and interrupted ones
//! resumed, so re-running the command after a crash or Ctrl-C continues where it stopped.

use anyhow::Context as _;

use super::CliError;
use super::eval::{default_splits, evaluate_run};
use super::train::train_resolved;
use crate::eval::EvalResults;
use crate::pipeline::{COMPARISON_FILE, PipelinePlan, PipelineSpec, PlannedRun};
use crate::report::compare;
use crate::sweep::{PointState, read_eval_results};

/// Arguments of `momad pipeline`.
#[derive(Debug, clap::Args)]
pub struct PipelineArgs {
    #[command(flatten)]
    pub runs: super::MultiRunArgs,
}

/// Trains `run` unless its final checkpoint exists; resumes it from an earlier checkpoint.
pub(crate) fn ensure_trained(run: &PlannedRun, progress: bool) -> Result<(), CliError> {
    run.check_dir().map_err(|e| CliError::Usage(e.into()))?;
    let steps = run.config.config.train.steps;
    let resume = match PointState::inspect(&run.dir, steps) {
        PointState::Fresh => false,
        PointState::Interrupted { step } => {
            eprintln!("momad: {}: resuming from step {step} of {steps}", run.name);
            true
        }
        PointState::Trained { .. } | PointState::Finished { .. } => {
            eprintln!("momad: {}: already trained ({steps} steps)", run.name);
            return Ok(());
        }
    };
    if !resume {
        eprintln!(
            "momad: {}: training {steps} steps in {}",
            run.name,
            run.dir.display()
        );
    }
    let outcome = train_resolved(&run.config, &run.dir, resume, progress, None)?;
    eprintln!(
        "momad: {}: trained {} steps ({} skipped, {} restarts)",
        run.name, outcome.steps, outcome.skipped_steps, outcome.restarts
    );
    Ok(())
}

fn ensure_evaluated(run: &PlannedRun, progress: bool) -> Result<EvalResults, CliError> {
    if let PointState::Finished { results, .. } =
        PointState::inspect(&run.dir, run.config.config.train.steps)
    {
        eprintln!("momad: {}: already evaluated", run.name);
        return Ok(*results);
    }
    eprintln!("momad: {}: evaluating", run.name);
    let splits = default_splits(&run.config);
    let world = Some(run.config.config.train.world_size);
    let results = evaluate_run(&run.dir, &run.config, splits, world, None, progress, None)
        .with_context(|| format!("evaluating pipeline run `{}`", run.name))?;
    debug_assert!(read_eval_results(&run.dir).is_some());
    Ok(results)
}

/// Runs `momad pipeline`.
pub fn run(args: PipelineArgs) -> Result<(), CliError> {
    let spec = PipelineSpec::read(args.runs.file()).map_err(|e| CliError::Usage(e.into()))?;
    let root = args
        .runs
        .root
        .clone()
        .unwrap_or_else(|| spec.default_root());
    let sets = args.runs.all_sets();
    let plan = PipelinePlan::resolve(&spec, &root, &sets).map_err(|e| CliError::Usage(e.into()))?;
    for run in std::iter::once(&plan.stage1).chain(&plan.stage2) {
        run.check_dir().map_err(|e| CliError::Usage(e.into()))?;
    }
    let progress = !args.runs.no_progress;
    let t0 = std::time::Instant::now();
    ensure_trained(&plan.stage1, progress)?;
    let mut results = Vec::with_capacity(plan.stage2.len());
    for run in &plan.stage2 {
        ensure_trained(run, progress)?;
        results.push((run.name.as_str(), ensure_evaluated(run, progress)?));
    }
    let rows: Vec<(&str, &EvalResults)> = results.iter().map(|(n, r)| (*n, r)).collect();
    let mut text = format!(
        "# Pipeline `{}`\n\nStage 1: `{}`; stage 2 runs: {}. Each run's own report is `<run>/report.md`.\n\n",
        spec.name,
        plan.stage1.dir.display(),
        plan.stage2
            .iter()
            .map(|r| format!("`{}`", r.dir.display()))
            .collect::<Vec<_>>()
            .join(", ")
    );
    text.push_str(&compare(&rows));
    let path = root.join(COMPARISON_FILE);
    std::fs::write(&path, &text).with_context(|| format!("cannot write {}", path.display()))?;
    println!("{text}");
    eprintln!(
        "momad: pipeline finished in {:.1} min; comparison in {}",
        t0.elapsed().as_secs_f64() / 60.0,
        path.display()
    );
    Ok(())
}
