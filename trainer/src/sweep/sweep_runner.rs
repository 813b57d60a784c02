//! [`run_sweep`]: runs the points of a [`SweepPlan`] one after another, skipping finished ones,
//! resuming interrupted ones and starting the rest, through a [`PointRunner`] that knows how to
//! train and evaluate one point (the CLI's multi-process training and evaluation; fakes in tests).
//! A failing point is recorded and the sweep goes on with the next one.

use std::path::{Path, PathBuf};

use super::point_record::{Phase, PointAction, PointOutcome, PointRecord};
use super::point_state::{PointState, eval_results_path};
use super::sweep_summary::SweepSummary;
use super::{PlannedPoint, SweepError, SweepPlan};
use crate::eval::EvalResults;
use crate::report::{load_run_config, write_report};

/// Trains and evaluates single sweep points.
pub trait PointRunner {
    /// Trains `point` in `point.dir` with `point.config`; with `resume`, continues from the newest
    /// checkpoint there (`momad train --resume` semantics), else starts from step 0. Returning
    /// `Ok` without the final checkpoint (e.g. a `--stop-after`) leaves the point incomplete.
    ///
    /// # Errors
    /// Any training failure; it is recorded for this point and the sweep continues.
    fn train(&mut self, point: &PlannedPoint, resume: bool) -> anyhow::Result<()>;

    /// Evaluates the final checkpoint of `point` (the runner stores the results as
    /// `<dir>/eval/results.json` and writes `<dir>/report.md`).
    ///
    /// # Errors
    /// Any evaluation failure; it is recorded for this point and the sweep continues.
    fn evaluate(&mut self, point: &PlannedPoint) -> anyhow::Result<EvalResults>;

    /// Checked before each point: `true` stops the sweep (e.g. after Ctrl-C); the remaining
    /// points are recorded as not run.
    fn should_stop(&self) -> bool {
        false
    }
}

/// A [`PointRunner`] made of two closures.
pub struct FnRunner<T, E> {
    /// `train(point, resume)`.
    pub train: T,
    /// `evaluate(point)`.
    pub evaluate: E,
}

impl<T, E> PointRunner for FnRunner<T, E>
where
    T: FnMut(&PlannedPoint, bool) -> anyhow::Result<()>,
    E: FnMut(&PlannedPoint) -> anyhow::Result<EvalResults>,
{
    fn train(&mut self, point: &PlannedPoint, resume: bool) -> anyhow::Result<()> {
        (self.train)(point, resume)
    }

    fn evaluate(&mut self, point: &PlannedPoint) -> anyhow::Result<EvalResults> {
        (self.evaluate)(point)
    }
}

/// Progress of [`run_sweep`], for the CLI to print.
#[derive(Debug)]
pub enum SweepEvent<'a> {
    /// A point is about to run (`action` is the plan: resume, start, evaluate, skip).
    Starting {
        /// The point.
        point: &'a PlannedPoint,
        /// Points in the sweep.
        total: usize,
        /// What will be done.
        action: &'a PointAction,
    },
    /// A point ended.
    Done {
        /// Points in the sweep.
        total: usize,
        /// How it went.
        record: &'a PointRecord,
    },
}

/// Runs every point of `plan` with `runner`, reporting through `progress`, and returns the
/// summary (write it with [`SweepSummary::write`]). Never stops on a failing point.
pub fn run_sweep(
    plan: &SweepPlan,
    runner: &mut dyn PointRunner,
    progress: &mut dyn FnMut(&SweepEvent),
) -> SweepSummary {
    let total = plan.points.len();
    let mut records = Vec::with_capacity(total);
    for point in &plan.points {
        let record = if runner.should_stop() {
            record_of(point, PointAction::NotRun, PointOutcome::NotRun)
        } else {
            run_point(point, total, runner, progress)
        };
        progress(&SweepEvent::Done {
            total,
            record: &record,
        });
        records.push(record);
    }
    SweepSummary::new(&plan.spec, &plan.root, records)
}

fn record_of(point: &PlannedPoint, action: PointAction, outcome: PointOutcome) -> PointRecord {
    PointRecord {
        index: point.point.index,
        id: point.point.id.clone(),
        values: point.point.values.clone(),
        dir: point.dir.clone(),
        action,
        outcome,
        warnings: Vec::new(),
    }
}

fn failed(phase: Phase, e: impl std::fmt::Display) -> PointOutcome {
    PointOutcome::Failed {
        phase,
        message: e.to_string(),
    }
}

/// Whether the directory's checkpoints belong to the point's current config.
fn check_config(point: &PlannedPoint) -> Result<(), String> {
    if !crate::run_dir::RunDir::new(&point.dir).config().exists() {
        return Ok(());
    }
    match load_run_config(&point.dir) {
        Ok(stored) if stored.config == point.config.config => Ok(()),
        Ok(_) => Err(SweepError::ConfigChanged {
            id: point.point.id.clone(),
            dir: point.dir.clone(),
        }
        .to_string()),
        Err(e) => Err(e.to_string()),
    }
}

fn run_point(
    point: &PlannedPoint,
    total: usize,
    runner: &mut dyn PointRunner,
    progress: &mut dyn FnMut(&SweepEvent),
) -> PointRecord {
    let steps = point.config.config.train.steps;
    let state = PointState::inspect(&point.dir, steps);
    let action = match &state {
        PointState::Finished { .. } => PointAction::AlreadyFinished,
        PointState::Trained { .. } => PointAction::Evaluated,
        PointState::Interrupted { step } => PointAction::Resumed { from_step: *step },
        PointState::Fresh => PointAction::Started,
    };
    if state.has_checkpoints()
        && let Err(message) = check_config(point)
    {
        return record_of(
            point,
            PointAction::NotRun,
            PointOutcome::Failed {
                phase: Phase::Check,
                message,
            },
        );
    }
    progress(&SweepEvent::Starting {
        point,
        total,
        action: &action,
    });
    if let PointState::Finished { results, .. } = state {
        return record_of(point, action, PointOutcome::Done(results));
    }
    if matches!(action, PointAction::Resumed { .. } | PointAction::Started) {
        let resume = matches!(action, PointAction::Resumed { .. });
        if let Err(e) = runner.train(point, resume) {
            return record_of(point, action, failed(Phase::Train, format!("{e:#}")));
        }
        match PointState::inspect(&point.dir, steps) {
            PointState::Trained { .. } | PointState::Finished { .. } => {}
            PointState::Interrupted { step } => {
                return record_of(
                    point,
                    action,
                    PointOutcome::Incomplete {
                        step: Some(step),
                        steps,
                    },
                );
            }
            PointState::Fresh => {
                return record_of(
                    point,
                    action,
                    PointOutcome::Incomplete { step: None, steps },
                );
            }
        }
    }
    let results = match runner.evaluate(point) {
        Ok(r) => r,
        Err(e) => return record_of(point, action, failed(Phase::Evaluate, format!("{e:#}"))),
    };
    if let Err(e) = save_results(&point.dir, &results) {
        return record_of(point, action, failed(Phase::Save, e));
    }
    let mut record = record_of(point, action, PointOutcome::Done(Box::new(results)));
    if let PointOutcome::Done(results) = &record.outcome
        && let Err(e) = write_report(&point.dir, results, &point.config)
    {
        record.warnings.push(format!("report not written: {e}"));
    }
    record
}

/// Writes `results` to `<run>/eval/results.json` atomically (temporary file, then rename).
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
    std::fs::write(&tmp, json).map_err(|e| write_err(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| write_err(&path, e))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::collections::BTreeSet;

    use super::*;
    use crate::report::run_report::tests::results;
    use crate::sweep::SweepSpec;
    use crate::sweep::point_state::tests::fake_checkpoint;

    /// A fake training/evaluation: training writes the run's config and checkpoints every
    /// `checkpoint_every` steps up to the end (or up to `crash_at` for points listed in `crash`),
    /// evaluation returns fixture results scaled by the noise scale (or fails for `eval_fail`).
    struct Fake {
        calls: RefCell<Vec<String>>,
        crash: BTreeSet<String>,
        crash_at: u64,
        eval_fail: BTreeSet<String>,
        stop_after_points: Option<usize>,
    }

    impl Fake {
        fn new() -> Self {
            Self {
                calls: RefCell::new(vec![]),
                crash: BTreeSet::new(),
                crash_at: 4,
                eval_fail: BTreeSet::new(),
                stop_after_points: None,
            }
        }
    }

    impl PointRunner for Fake {
        fn train(&mut self, point: &PlannedPoint, resume: bool) -> anyhow::Result<()> {
            let id = &point.point.id;
            self.calls
                .borrow_mut()
                .push(format!("train {id} resume={resume}"));
            let run = crate::run_dir::RunDir::new(&point.dir);
            run.create()?;
            std::fs::write(run.config(), point.config.to_toml())?;
            let steps = point.config.config.train.steps;
            let start = momad_worker::checkpoint::latest(&point.dir)
                .map(|(s, _)| s)
                .unwrap_or(0);
            assert_eq!(resume, start > 0, "resume exactly when a checkpoint exists");
            let end = if self.crash.contains(id) {
                self.crash_at
            } else {
                steps
            };
            let mut step = start;
            while step < end {
                step = (step + 4).min(end);
                fake_checkpoint(&point.dir, step);
            }
            if self.crash.contains(id) {
                anyhow::bail!("worker 1 died at step {}", end + 1);
            }
            Ok(())
        }

        fn evaluate(&mut self, point: &PlannedPoint) -> anyhow::Result<EvalResults> {
            let id = &point.point.id;
            self.calls.borrow_mut().push(format!("evaluate {id}"));
            if self.eval_fail.contains(id) {
                return Err(anyhow::anyhow!("no val split").context("cannot evaluate"));
            }
            let ns = point.config.config.model.denoise.noise_scale;
            Ok(results("momad", 6, 1.0 + ns))
        }

        fn should_stop(&self) -> bool {
            self.stop_after_points.is_some_and(|n| {
                self.calls
                    .borrow()
                    .iter()
                    .filter(|c| c.starts_with("evaluate"))
                    .count()
                    >= n
            })
        }
    }

    fn plan(tmp: &Path) -> SweepPlan {
        std::fs::write(tmp.join("base.toml"), "[train]\nstage = 1\nsteps = 8\n")
            .unwrap_or_else(|e| panic!("{e}"));
        let text = "base = \"base.toml\"\n[grid]\n\"model.denoise.noise_scale\" = [0.0, 0.1, 0.2]\n\"train.seed\" = [1, 2]\n";
        let spec =
            SweepSpec::parse(&tmp.join("sweep.toml"), text).unwrap_or_else(|e| panic!("{e}"));
        SweepPlan::resolve(&spec, &tmp.join("runs"), &[]).unwrap_or_else(|e| panic!("{e}"))
    }

    fn ids(plan: &SweepPlan, i: usize) -> String {
        plan.points[i].point.id.clone()
    }

    #[test]
    fn failures_are_recorded_and_a_rerun_resumes_only_what_is_missing() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let plan = plan(tmp.path());
        let mut fake = Fake::new();
        fake.crash.insert(ids(&plan, 1));
        fake.eval_fail.insert(ids(&plan, 4));
        let mut events = Vec::new();
        let summary = run_sweep(&plan, &mut fake, &mut |e| {
            events.push(match e {
                SweepEvent::Starting { point, action, .. } => {
                    format!("start {} {action:?}", point.point.id)
                }
                SweepEvent::Done { record, .. } => format!("done {}", record.id),
            })
        });
        assert_eq!(events.len(), 12);
        assert_eq!(summary.records.len(), 6);
        let r = &summary.records;
        assert!(matches!(&r[0].outcome, PointOutcome::Done(_)));
        assert_eq!(r[0].action, PointAction::Started);
        assert!(
            r[0].dir.join("report.md").exists(),
            "a report per evaluated point"
        );
        assert!(eval_results_path(&r[0].dir).exists());
        match &r[1].outcome {
            PointOutcome::Failed {
                phase: Phase::Train,
                message,
            } => assert!(message.contains("worker 1 died at step 5"), "{message}"),
            other => panic!("{other:?}"),
        }
        match &r[4].outcome {
            PointOutcome::Failed {
                phase: Phase::Evaluate,
                message,
            } => {
                assert_eq!(message, "cannot evaluate: no val split")
            }
            other => panic!("{other:?}"),
        }
        assert!(
            r.iter()
                .enumerate()
                .filter(|(i, _)| ![1, 4].contains(i))
                .all(|(_, r)| matches!(r.outcome, PointOutcome::Done(_)))
        );
        let md = summary.markdown();
        assert!(
            md.contains("**failed** (train)") && md.contains("**failed** (evaluate)"),
            "{md}"
        );

        // Rerun: finished points are skipped, the crashed one resumes from its checkpoint, the
        // one whose evaluation failed is only evaluated.
        let mut again = Fake::new();
        let summary = run_sweep(&plan, &mut again, &mut |_| {});
        let calls = again.calls.borrow().clone();
        assert_eq!(
            calls,
            [
                format!("train {} resume=true", ids(&plan, 1)),
                format!("evaluate {}", ids(&plan, 1)),
                format!("evaluate {}", ids(&plan, 4))
            ]
        );
        let actions: Vec<PointAction> = summary.records.iter().map(|r| r.action.clone()).collect();
        assert_eq!(actions[0], PointAction::AlreadyFinished);
        assert_eq!(actions[1], PointAction::Resumed { from_step: 4 });
        assert_eq!(actions[4], PointAction::Evaluated);
        assert!(
            summary
                .records
                .iter()
                .all(|r| matches!(r.outcome, PointOutcome::Done(_)))
        );
        // Finished points keep their stored results.
        match &summary.records[2].outcome {
            PointOutcome::Done(r) => assert_eq!(**r, results("momad", 6, 1.1)),
            other => panic!("{other:?}"),
        }
        // A third run does nothing at all.
        let mut third = Fake::new();
        run_sweep(&plan, &mut third, &mut |_| {});
        assert!(third.calls.borrow().is_empty());
    }

    #[test]
    fn incomplete_training_stop_and_changed_config() {
        let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let plan = plan(tmp.path());
        // Training that returns Ok without the final checkpoint leaves the point incomplete.
        let mut short = FnRunner {
            train: |p: &PlannedPoint, _resume: bool| {
                fake_checkpoint(&p.dir, 4);
                Ok(())
            },
            evaluate: |_p: &PlannedPoint| -> anyhow::Result<EvalResults> {
                anyhow::bail!("must not evaluate")
            },
        };
        let mut stopper = Fake::new();
        stopper.stop_after_points = Some(2);
        let s = run_sweep(&plan, &mut stopper, &mut |_| {});
        assert_eq!(
            s.records
                .iter()
                .filter(|r| r.outcome == PointOutcome::NotRun)
                .count(),
            4
        );
        assert!(s.markdown().contains("not run"));
        let s = run_sweep(&plan, &mut short, &mut |_| {});
        assert_eq!(
            s.records[2].outcome,
            PointOutcome::Incomplete {
                step: Some(4),
                steps: 8
            }
        );
        assert_eq!(s.records[2].action, PointAction::Started);
        assert!(matches!(s.records[0].outcome, PointOutcome::Done(_)));

        // A point directory trained with another config is not resumed.
        let p = &plan.points[3];
        let mut other = p.config.clone();
        other.config.train.lr *= 2.0;
        std::fs::write(
            crate::run_dir::RunDir::new(&p.dir).config(),
            other.to_toml(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let mut fake = Fake::new();
        let s = run_sweep(&plan, &mut fake, &mut |_| {});
        match &s.records[3].outcome {
            PointOutcome::Failed {
                phase: Phase::Check,
                message,
            } => assert!(message.contains("different config"), "{message}"),
            other => panic!("{other:?}"),
        }
        assert!(!fake.calls.borrow().iter().any(|c| c.contains(&p.point.id)));
    }
}
