//! [`run_once`]: brings one named run to its end, whatever state its directory is in — skips a
//! finished run, evaluates a trained one, resumes an interrupted one, starts a fresh one — and
//! says what it did and how it ended. `momad pipeline` and `momad sweep` run every run through it.

use std::path::{Path, PathBuf};

use super::run_record::{Phase, RunAction, RunOutcome};
use super::run_state::{RunState, eval_results_path};
use super::{PlannedRun, RunExecutor};
use crate::eval::EvalResults;
use crate::report::write_report;
use crate::sweep::SweepError;

/// What [`run_once`] did with a run and how it ended.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// What was done.
    pub action: RunAction,
    /// How it ended.
    pub outcome: RunOutcome,
    /// Problems that did not fail the run (e.g. the report could not be written).
    pub warnings: Vec<String>,
}

impl RunResult {
    fn new(action: RunAction, outcome: RunOutcome) -> Self {
        Self {
            action,
            outcome,
            warnings: Vec::new(),
        }
    }
}

fn failed(action: RunAction, phase: Phase, e: impl std::fmt::Display) -> RunResult {
    RunResult::new(
        action,
        RunOutcome::Failed {
            phase,
            message: e.to_string(),
        },
    )
}

/// Trains `run` to its final checkpoint with `executor` (resuming where its directory stopped)
/// and, with `evaluate`, evaluates it and stores the results. `on_start` hears the decision
/// before anything runs. A directory holding a run of another config is not touched
/// ([`Phase::Check`]). Never panics on a failing run: the failure is the outcome.
pub fn run_once(
    run: &PlannedRun,
    evaluate: bool,
    executor: &mut dyn RunExecutor,
    on_start: &mut dyn FnMut(&RunAction, &RunState),
) -> RunResult {
    let steps = run.config.config.train.steps;
    let state = RunState::inspect(&run.dir, steps);
    let action = match (&state, evaluate) {
        (RunState::Finished { .. }, _) | (RunState::Trained { .. }, false) => {
            RunAction::AlreadyFinished
        }
        (RunState::Trained { .. }, true) => RunAction::Evaluated,
        (RunState::Interrupted { step }, _) => RunAction::Resumed { from_step: *step },
        (RunState::Fresh, _) => RunAction::Started,
    };
    if state.has_checkpoints()
        && let Err(e) = run.check_dir()
    {
        return failed(RunAction::NotRun, Phase::Check, e);
    }
    on_start(&action, &state);
    match (state, evaluate) {
        (RunState::Finished { results, .. }, true) => {
            return RunResult::new(action, RunOutcome::Done(results));
        }
        (RunState::Finished { .. } | RunState::Trained { .. }, false) => {
            return RunResult::new(action, RunOutcome::Trained);
        }
        _ => {}
    }
    if matches!(action, RunAction::Resumed { .. } | RunAction::Started) {
        let resume = matches!(action, RunAction::Resumed { .. });
        if let Err(e) = executor.train(run, resume) {
            return failed(action, Phase::Train, format!("{e:#}"));
        }
        match RunState::inspect(&run.dir, steps) {
            RunState::Trained { .. } | RunState::Finished { .. } => {}
            RunState::Interrupted { step } => {
                let step = Some(step);
                return RunResult::new(action, RunOutcome::Incomplete { step, steps });
            }
            RunState::Fresh => {
                return RunResult::new(action, RunOutcome::Incomplete { step: None, steps });
            }
        }
    }
    if !evaluate {
        return RunResult::new(action, RunOutcome::Trained);
    }
    let results = match executor.evaluate(run) {
        Ok(r) => r,
        Err(e) => return failed(action, Phase::Evaluate, format!("{e:#}")),
    };
    if let Err(e) = save_results(&run.dir, &results) {
        return failed(action, Phase::Save, e);
    }
    let mut result = RunResult::new(action, RunOutcome::Done(Box::new(results)));
    if let RunOutcome::Done(results) = &result.outcome
        && let Err(e) = write_report(&run.dir, results, &run.config)
    {
        result.warnings.push(format!("report not written: {e}"));
    }
    result
}

/// Writes `results` to `<run>/eval/results.json` atomically (a synced temporary file, then a
/// rename), so an interrupted write leaves the previous results as they were.
///
/// # Errors
/// [`SweepError::Write`] naming the file.
pub fn save_results(run_dir: &Path, results: &EvalResults) -> Result<PathBuf, SweepError> {
    let path = eval_results_path(run_dir);
    let write_err = |path: &Path, source| SweepError::Write {
        path: path.to_path_buf(),
        source,
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| write_err(parent, e))?;
    }
    let json = serde_json::to_vec_pretty(results)
        .map_err(|e| write_err(&path, std::io::Error::other(e)))?;
    let tmp = path.with_extension("json.tmp");
    std::fs::File::create(&tmp)
        .and_then(|mut f| {
            std::io::Write::write_all(&mut f, &json)?;
            f.sync_all()
        })
        .map_err(|e| write_err(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| write_err(&path, e))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run_queue::FnExecutor;
    use crate::run_queue::run_state::tests::fake_checkpoint;

    /// A stage-1 run of 8 steps in `tmp/run`.
    fn run(tmp: &Path) -> PlannedRun {
        let base = tmp.join("base.toml");
        std::fs::write(&base, "[train]\nstage = 1\nsteps = 8\n").unwrap_or_else(|e| panic!("{e}"));
        PlannedRun {
            name: "stage1".into(),
            dir: tmp.join("run"),
            config: crate::config::load(&base, &[]).unwrap_or_else(|e| panic!("{e}")),
        }
    }

    /// Training writes the run's config and checkpoints every 4 steps, up to `stop_at`.
    fn trainer(stop_at: u64) -> impl FnMut(&PlannedRun, bool) -> anyhow::Result<()> {
        move |r: &PlannedRun, _resume: bool| {
            let dir = crate::run_dir::RunDir::new(&r.dir);
            dir.create()?;
            std::fs::write(dir.config(), r.config.to_toml())?;
            let start = momad_worker::checkpoint::latest(&r.dir).map_or(0, |(s, _)| s);
            let mut step = start;
            while step < stop_at {
                step += 4;
                fake_checkpoint(&r.dir, step);
            }
            Ok(())
        }
    }

    fn no_eval(_: &PlannedRun) -> anyhow::Result<EvalResults> {
        panic!("a run without evaluation is never evaluated")
    }

    #[test]
    fn a_run_without_evaluation_trains_resumes_and_then_is_skipped() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let r = run(tmp.path());
        let mut seen = Vec::new();
        // stopped at step 4 of 8: incomplete
        let mut short = FnExecutor {
            train: trainer(4),
            evaluate: no_eval,
        };
        let first = run_once(&r, false, &mut short, &mut |a, _| seen.push(a.clone()));
        assert_eq!(first.action, RunAction::Started);
        let incomplete = RunOutcome::Incomplete {
            step: Some(4),
            steps: 8,
        };
        assert_eq!(first.outcome, incomplete);
        // the next call resumes from step 4 and ends trained
        let mut full = FnExecutor {
            train: trainer(8),
            evaluate: no_eval,
        };
        let second = run_once(&r, false, &mut full, &mut |a, _| seen.push(a.clone()));
        assert_eq!(second.action, RunAction::Resumed { from_step: 4 });
        assert_eq!(second.outcome, RunOutcome::Trained);
        // then it is finished: nothing is trained again
        let mut never = FnExecutor {
            train: |_: &PlannedRun, _: bool| -> anyhow::Result<()> { panic!("trained again") },
            evaluate: no_eval,
        };
        let third = run_once(&r, false, &mut never, &mut |a, _| seen.push(a.clone()));
        assert_eq!(third.action, RunAction::AlreadyFinished);
        assert_eq!(third.outcome, RunOutcome::Trained);
        assert_eq!(seen.len(), 3, "on_start hears every decision");
    }

    #[test]
    fn a_directory_of_another_config_is_not_touched() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let r = run(tmp.path());
        let mut full = FnExecutor {
            train: trainer(4),
            evaluate: no_eval,
        };
        run_once(&r, false, &mut full, &mut |_, _| {});
        let mut other = r.clone();
        other.config.config.train.seed += 1;
        let mut never = FnExecutor {
            train: |_: &PlannedRun, _: bool| -> anyhow::Result<()> { panic!("trained") },
            evaluate: no_eval,
        };
        let res = run_once(&other, false, &mut never, &mut |_, _| panic!("not started"));
        assert_eq!(res.action, RunAction::NotRun);
        match res.outcome {
            RunOutcome::Failed {
                phase: Phase::Check,
                message,
            } => assert!(message.contains("different config"), "{message}"),
            o => panic!("unexpected {o:?}"),
        }
    }
}
