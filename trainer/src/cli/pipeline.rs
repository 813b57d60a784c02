//! `momad pipeline`: stage 1, then every stage-2 run of the pipeline file from it, each evaluated
//! and reported, then `<root>/comparison.md`. Finished runs are skipped and interrupted ones
//! resumed, so re-running the command after a crash or Ctrl-C continues where it stopped.

use anyhow::Context as _;

use super::CliError;
use super::cli_executor::CliExecutor;
use crate::eval::EvalResults;
use crate::pipeline::{COMPARISON_FILE, PipelinePlan, PipelineSpec};
use crate::report::compare;
use crate::run_queue::{Phase, PlannedRun, RunAction, RunOutcome, run_once};

/// Arguments of `momad pipeline`.
#[derive(Debug, clap::Args)]
pub struct PipelineArgs {
    #[command(flatten)]
    pub runs: super::MultiRunArgs,
}

/// Brings `run` to its end through the shared run queue ([`run_once`]): skipped when finished,
/// resumed when interrupted; with `evaluate`, evaluated and reported. Any outcome but the end
/// is an error naming the run (the pipeline stops there: stage 2 needs stage 1).
fn ensure_run(
    run: &PlannedRun,
    evaluate: bool,
    executor: &mut CliExecutor,
) -> Result<Option<EvalResults>, CliError> {
    let steps = run.config.config.train.steps;
    let result = run_once(run, evaluate, executor, &mut |action, _| match action {
        RunAction::AlreadyFinished | RunAction::Evaluated => {
            eprintln!("momad: {}: already trained ({steps} steps)", run.name);
            if evaluate && *action == RunAction::AlreadyFinished {
                eprintln!("momad: {}: already evaluated", run.name);
            }
        }
        RunAction::Resumed { from_step } => {
            eprintln!(
                "momad: {}: resuming from step {from_step} of {steps}",
                run.name
            );
        }
        RunAction::Started => eprintln!(
            "momad: {}: training {steps} steps in {}",
            run.name,
            run.dir.display()
        ),
        RunAction::NotRun => {}
    });
    for w in &result.warnings {
        eprintln!("momad: {}: warning: {w}", run.name);
    }
    match result.outcome {
        RunOutcome::Done(results) => Ok(Some(*results)),
        RunOutcome::Trained => Ok(None),
        _ if executor.interrupted.is_some() => {
            let e = executor.interrupted.take().expect("checked above");
            Err(CliError::Failed(e.context(format!(
                "pipeline run `{}` interrupted; run the same command again to resume",
                run.name
            ))))
        }
        RunOutcome::Failed {
            phase: Phase::Check,
            message,
        } => Err(CliError::Usage(anyhow::anyhow!("{message}"))),
        RunOutcome::Failed { phase, message } => Err(CliError::Failed(anyhow::anyhow!(
            "pipeline run `{}`: {} failed: {message}",
            run.name,
            phase.name()
        ))),
        RunOutcome::Incomplete { step, steps } => Err(CliError::Failed(anyhow::anyhow!(
            "pipeline run `{}` stopped at checkpoint {} of {steps}; run the same command again to continue",
            run.name,
            step.map_or("none".into(), |s| s.to_string())
        ))),
        RunOutcome::NotRun => Err(CliError::Failed(anyhow::anyhow!(
            "pipeline run `{}` was not run",
            run.name
        ))),
    }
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
    let mut executor = CliExecutor::new(!args.runs.no_progress);
    let t0 = std::time::Instant::now();
    ensure_run(&plan.stage1, false, &mut executor)?;
    let mut results = Vec::with_capacity(plan.stage2.len());
    for run in &plan.stage2 {
        let evaluated = ensure_run(run, true, &mut executor)?;
        results.push((
            run.name.as_str(),
            evaluated.expect("an evaluated run ends Done"),
        ));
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
