//! [`RunExecutor`]: how one named run is trained and evaluated (the CLI's multi-process training
//! and evaluation; fakes in tests), and [`FnExecutor`], one made of two closures.

use super::PlannedRun;
use crate::eval::EvalResults;

/// Trains and evaluates single runs.
pub trait RunExecutor {
    /// Trains `run` in `run.dir` with `run.config`; with `resume`, continues from the newest
    /// checkpoint there (`momad train --resume` semantics), else starts from step 0. Returning
    /// `Ok` without the final checkpoint (e.g. a `--stop-after`) leaves the run incomplete.
    ///
    /// # Errors
    /// Any training failure; it is recorded for this run.
    fn train(&mut self, run: &PlannedRun, resume: bool) -> anyhow::Result<()>;

    /// Evaluates the final checkpoint of `run`; [`super::run_once`] stores the results as
    /// `<dir>/eval/results.json` and writes `<dir>/report.md`.
    ///
    /// # Errors
    /// Any evaluation failure; it is recorded for this run.
    fn evaluate(&mut self, run: &PlannedRun) -> anyhow::Result<EvalResults>;

    /// Checked before each run: `true` stops the queue (e.g. after Ctrl-C); the remaining runs
    /// are recorded as not run.
    fn should_stop(&self) -> bool {
        false
    }
}

/// A [`RunExecutor`] made of two closures.
pub struct FnExecutor<T, E> {
    /// `train(run, resume)`.
    pub train: T,
    /// `evaluate(run)`.
    pub evaluate: E,
}

impl<T, E> RunExecutor for FnExecutor<T, E>
where
    T: FnMut(&PlannedRun, bool) -> anyhow::Result<()>,
    E: FnMut(&PlannedRun) -> anyhow::Result<EvalResults>,
{
    fn train(&mut self, run: &PlannedRun, resume: bool) -> anyhow::Result<()> {
        (self.train)(run, resume)
    }

    fn evaluate(&mut self, run: &PlannedRun) -> anyhow::Result<EvalResults> {
        (self.evaluate)(run)
    }
}
