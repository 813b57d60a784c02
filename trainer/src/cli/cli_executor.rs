//! [`CliExecutor`]: the [`RunExecutor`] of `momad pipeline` and `momad sweep` — multi-process
//! training (`momad train` semantics) and evaluation on the run's default splits (`momad eval`
//! semantics; the run queue writes the report). A run stopped by SIGINT / SIGTERM stops the queue; its error is
//! kept so the command exits with the signal's code.

use super::CliError;
use super::eval::{default_splits, evaluate_with_workers};
use super::train::train_resolved;
use crate::coordinator::TrainError;
use crate::eval::EvalResults;
use crate::run_queue::{PlannedRun, RunExecutor};

/// Trains and evaluates runs as the CLI commands do.
pub(crate) struct CliExecutor {
    /// Whether to draw progress bars.
    pub progress: bool,
    /// The error of a run stopped by a signal (the queue stops after it).
    pub interrupted: Option<anyhow::Error>,
}

impl CliExecutor {
    /// An executor that has run nothing yet.
    pub fn new(progress: bool) -> Self {
        Self {
            progress,
            interrupted: None,
        }
    }
}

impl RunExecutor for CliExecutor {
    fn train(&mut self, run: &PlannedRun, resume: bool) -> anyhow::Result<()> {
        match train_resolved(&run.config, &run.dir, resume, self.progress, None) {
            Ok(outcome) => {
                eprintln!(
                    "momad: {}: trained {} steps ({} skipped, {} restarts)",
                    run.name, outcome.steps, outcome.skipped_steps, outcome.restarts
                );
                Ok(())
            }
            Err(CliError::Usage(e) | CliError::Failed(e)) => {
                let copy = anyhow::anyhow!("{e:#}");
                if e.chain().any(|c| {
                    matches!(
                        c.downcast_ref::<TrainError>(),
                        Some(TrainError::Interrupted { .. })
                    )
                }) {
                    self.interrupted = Some(e);
                }
                Err(copy)
            }
        }
    }

    fn evaluate(&mut self, run: &PlannedRun) -> anyhow::Result<EvalResults> {
        eprintln!("momad: {}: evaluating", run.name);
        let splits = default_splits(&run.config);
        let ev = evaluate_with_workers(&run.dir, &run.config, splits, None, None, self.progress)?;
        Ok(ev.results)
    }

    fn should_stop(&self) -> bool {
        self.interrupted.is_some()
    }
}
