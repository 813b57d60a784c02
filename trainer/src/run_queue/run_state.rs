//! [`RunState`]: how far a named run's directory got (a pipeline run or a sweep point), read
//! from disk.

use std::path::{Path, PathBuf};

use crate::eval::EvalResults;
use crate::run_dir::RunDir;

/// `<run>/eval/results.json`.
pub fn eval_results_path(run_dir: &Path) -> PathBuf {
    RunDir::new(run_dir).eval_results()
}

/// Reads `<run>/eval/results.json`; `None` when it is missing or does not parse.
pub fn read_eval_results(run_dir: &Path) -> Option<EvalResults> {
    let bytes = std::fs::read(eval_results_path(run_dir)).ok()?;
    serde_json::from_slice(&bytes).ok()
}

/// How far a run got.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// No complete checkpoint: train from the start.
    Fresh,
    /// Checkpoints, but not the final one: resume from `step`.
    Interrupted {
        /// Step of the newest complete checkpoint.
        step: u64,
    },
    /// The final checkpoint, but no (readable) evaluation results: evaluate.
    Trained {
        /// Step of the final checkpoint.
        step: u64,
    },
    /// The final checkpoint and evaluation results: nothing to do.
    Finished {
        /// Step of the final checkpoint.
        step: u64,
        /// The stored results.
        results: Box<EvalResults>,
    },
}

impl RunState {
    /// Inspects `run_dir` of a run that trains for `steps` steps.
    pub fn inspect(run_dir: &Path, steps: u64) -> Self {
        match momad_worker::checkpoint::latest(run_dir) {
            None => RunState::Fresh,
            Some((step, _)) if step < steps => RunState::Interrupted { step },
            Some((step, _)) => match read_eval_results(run_dir) {
                Some(results) => RunState::Finished {
                    step,
                    results: Box::new(results),
                },
                None => RunState::Trained { step },
            },
        }
    }

    /// Whether the directory holds checkpoints.
    pub fn has_checkpoints(&self) -> bool {
        !matches!(self, RunState::Fresh)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Writes a complete checkpoint of `step` into `run_dir` (as the worker does: a `step-N`
    /// folder with `state.json`).
    pub(crate) fn fake_checkpoint(run_dir: &Path, step: u64) {
        let dir = momad_worker::checkpoint::checkpoints_dir(run_dir)
            .join(momad_worker::checkpoint::step_dir_name(step));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(dir.join("state.json"), "{}").unwrap_or_else(|e| panic!("{e}"));
    }

    /// Writes `results` as `<run>/eval/results.json`.
    pub(crate) fn fake_results(run_dir: &Path, results: &EvalResults) {
        let path = eval_results_path(run_dir);
        std::fs::create_dir_all(path.parent().unwrap_or(run_dir)).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(path, serde_json::to_vec(results).unwrap_or_default())
            .unwrap_or_else(|e| panic!("{e}"));
    }

    #[test]
    fn states_from_disk() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let run = tmp.path();
        assert_eq!(RunState::inspect(run, 20), RunState::Fresh);
        // A half-written checkpoint (no state.json) does not count.
        std::fs::create_dir_all(momad_worker::checkpoint::checkpoints_dir(run).join("step-000010"))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(RunState::inspect(run, 20), RunState::Fresh);
        fake_checkpoint(run, 10);
        assert_eq!(
            RunState::inspect(run, 20),
            RunState::Interrupted { step: 10 }
        );
        fake_checkpoint(run, 20);
        assert_eq!(RunState::inspect(run, 20), RunState::Trained { step: 20 });
        let path = eval_results_path(run);
        std::fs::create_dir_all(path.parent().unwrap_or(run)).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(&path, "{truncated").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            RunState::inspect(run, 20),
            RunState::Trained { step: 20 },
            "unreadable results: evaluate again"
        );
        let r = crate::report::run_report::tests::results("momad", 6, 1.0);
        fake_results(run, &r);
        assert_eq!(
            RunState::inspect(run, 20),
            RunState::Finished {
                step: 20,
                results: Box::new(r)
            }
        );
    }
}
