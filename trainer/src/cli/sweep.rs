//! `momad sweep`: every point of a sweep file as its own multi-process run, evaluated and
//! reported; finished points skipped, interrupted ones resumed; `<root>/summary.md` and `.csv`.

use anyhow::Context as _;

use super::CliError;
use super::eval::{default_splits, evaluate_run};
use super::train::train_resolved;
use crate::coordinator::TrainError;
use crate::eval::EvalResults;
use crate::sweep::{
    PlannedPoint, PointAction, PointOutcome, PointRunner, SweepEvent, SweepPlan, SweepSpec,
    run_sweep,
};

/// Arguments of `momad sweep`.
#[derive(Debug, clap::Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub runs: super::MultiRunArgs,
}

struct CliRunner {
    progress: bool,
    interrupted: bool,
}

impl PointRunner for CliRunner {
    fn train(&mut self, point: &PlannedPoint, resume: bool) -> anyhow::Result<()> {
        match train_resolved(&point.config, &point.dir, resume, self.progress, None) {
            Ok(_) => Ok(()),
            Err(CliError::Usage(e) | CliError::Failed(e)) => {
                if matches!(
                    e.downcast_ref::<TrainError>(),
                    Some(TrainError::Interrupted { .. })
                ) {
                    self.interrupted = true;
                }
                Err(e)
            }
        }
    }

    fn evaluate(&mut self, point: &PlannedPoint) -> anyhow::Result<EvalResults> {
        let splits = default_splits(&point.config);
        evaluate_run(
            &point.dir,
            &point.config,
            splits,
            None,
            None,
            self.progress,
            None,
        )
    }

    fn should_stop(&self) -> bool {
        self.interrupted
    }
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
    let mut runner = CliRunner {
        progress: !args.runs.no_progress,
        interrupted: false,
    };
    let mut on_event = |e: &SweepEvent| match e {
        SweepEvent::Starting {
            point,
            total,
            action,
        } => {
            let what = match action {
                PointAction::AlreadyFinished => "finished earlier; skipped".to_string(),
                PointAction::Evaluated => "trained earlier; evaluating".to_string(),
                PointAction::Resumed { from_step } => format!("resuming from step {from_step}"),
                PointAction::Started => "training".to_string(),
                PointAction::NotRun => "not run".to_string(),
            };
            eprintln!(
                "momad: [{}/{total}] {}: {what}",
                point.point.index + 1,
                point.point.id
            );
        }
        SweepEvent::Done { total, record } => {
            let how = match &record.outcome {
                PointOutcome::Done(_) => "done".to_string(),
                PointOutcome::Failed { phase, message } => {
                    format!("FAILED ({}): {message}", phase.name())
                }
                PointOutcome::Incomplete { step, steps } => format!(
                    "incomplete (checkpoint {} of {steps})",
                    step.map_or("none".into(), |s| s.to_string())
                ),
                PointOutcome::NotRun => "not run".to_string(),
            };
            eprintln!("momad: [{}/{total}] {}: {how}", record.index + 1, record.id);
            for w in &record.warnings {
                eprintln!("momad:   warning: {w}");
            }
        }
    };
    let summary = run_sweep(&plan, &mut runner, &mut on_event);
    let (md, csv) = summary.write().context("cannot write the sweep summary")?;
    println!("{}", summary.markdown());
    eprintln!("momad: summary in {} and {}", md.display(), csv.display());
    let failed = summary
        .records
        .iter()
        .filter(|r| !matches!(r.outcome, PointOutcome::Done(_)))
        .count();
    if runner.interrupted {
        return Err(CliError::Failed(anyhow::anyhow!(
            "interrupted; run the same command again to resume the sweep"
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
