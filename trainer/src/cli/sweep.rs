//! `momad sweep`: every point of a sweep file as its own multi-process run, evaluated and
//! reported; finished points skipped, interrupted ones resumed; `<root>/summary.md` and `.csv`.

use anyhow::Context as _;

use super::CliError;
use super::cli_executor::CliExecutor;
use crate::run_queue::{RunAction, RunOutcome};
use crate::sweep::{SweepEvent, SweepPlan, SweepSpec, run_sweep};

/// Arguments of `momad sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub runs: super::MultiRunArgs,
}

/// Runs `momad sweep`.
pub fn run(args: SweepArgs) -> Result<(), CliError> {
    let spec = SweepSpec::read(args.runs.file()).map_err(|e| CliError::Usage(e.into()))?;
    let root = args
        .runs
        .root
        .clone()
        .unwrap_or_else(|| spec.default_root());
    let sets = args.runs.all_sets();
    let plan = SweepPlan::resolve(&spec, &root, &sets).map_err(|e| CliError::Usage(e.into()))?;
    eprintln!(
        "momad: sweep `{}`: {} points in {}",
        spec.name,
        plan.points.len(),
        root.display()
    );
    let mut executor = CliExecutor::new(!args.runs.no_progress);
    let mut on_event = |e: &SweepEvent| match e {
        SweepEvent::Starting {
            point,
            total,
            action,
        } => {
            let what = match action {
                RunAction::AlreadyFinished => "finished earlier; skipped".to_string(),
                RunAction::Evaluated => "trained earlier; evaluating".to_string(),
                RunAction::Resumed { from_step } => format!("resuming from step {from_step}"),
                RunAction::Started => "training".to_string(),
                RunAction::NotRun => "not run".to_string(),
            };
            eprintln!(
                "momad: [{}/{total}] {}: {what}",
                point.point.index + 1,
                point.point.id
            );
        }
        SweepEvent::Done { total, record } => {
            let how = match &record.outcome {
                RunOutcome::Done(_) => "done".to_string(),
                RunOutcome::Failed { phase, message } => {
                    format!("FAILED ({}): {message}", phase.name())
                }
                RunOutcome::Incomplete { step, steps } => format!(
                    "incomplete (checkpoint {} of {steps})",
                    step.map_or("none".into(), |s| s.to_string())
                ),
                RunOutcome::Trained => "trained, not evaluated".to_string(),
                RunOutcome::NotRun => "not run".to_string(),
            };
            eprintln!("momad: [{}/{total}] {}: {how}", record.index + 1, record.id);
            for w in &record.warnings {
                eprintln!("momad:   warning: {w}");
            }
        }
    };
    let summary = run_sweep(&plan, &mut executor, &mut on_event);
    let (md, csv) = summary.write().context("cannot write the sweep summary")?;
    println!("{}", summary.markdown());
    eprintln!("momad: summary in {} and {}", md.display(), csv.display());
    let failed = summary
        .records
        .iter()
        .filter(|r| !matches!(r.outcome, RunOutcome::Done(_)))
        .count();
    if let Some(e) = executor.interrupted.take() {
        return Err(CliError::Failed(e.context(
            "interrupted; run the same command again to resume the sweep",
        )));
    }
    if failed > 0 {
        return Err(CliError::Failed(anyhow::anyhow!(
            "{failed} of {} points did not finish (see above); run the same command again to retry them",
            summary.records.len()
        )));
    }
    Ok(())
}
