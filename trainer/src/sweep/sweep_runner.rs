//! [`run_sweep`]: runs the points of a [`SweepPlan`] one after another through
//! [`run_once`] (skipping finished ones, resuming interrupted ones, starting the rest) with a
//! [`RunExecutor`] that knows how to train and evaluate one run. A failing point is recorded and
//! the sweep goes on with the next one.

use super::point_record::PointRecord;
use super::sweep_summary::SweepSummary;
use super::{PlannedPoint, SweepPlan};
use crate::run_queue::{RunAction, RunExecutor, RunOutcome, RunResult, run_once};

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
        action: &'a RunAction,
    },
    /// A point ended.
    Done {
        /// Points in the sweep.
        total: usize,
        /// How it went.
        record: &'a PointRecord,
    },
}

/// Runs every point of `plan` with `executor`, reporting through `progress`, and returns the
/// summary (write it with [`SweepSummary::write`]). Never stops on a failing point.
pub fn run_sweep(
    plan: &SweepPlan,
    executor: &mut dyn RunExecutor,
    progress: &mut dyn FnMut(&SweepEvent),
) -> SweepSummary {
    let total = plan.points.len();
    let mut records = Vec::with_capacity(total);
    for point in &plan.points {
        let result = if executor.should_stop() {
            RunResult {
                action: RunAction::NotRun,
                outcome: RunOutcome::NotRun,
                warnings: Vec::new(),
            }
        } else {
            run_once(&point.run, true, executor, &mut |action, _| {
                progress(&SweepEvent::Starting {
                    point,
                    total,
                    action,
                });
            })
        };
        let record = PointRecord {
            index: point.point.index,
            id: point.point.id.clone(),
            values: point.point.values.clone(),
            dir: point.run.dir.clone(),
            action: result.action,
            outcome: result.outcome,
            warnings: result.warnings,
        };
        progress(&SweepEvent::Done {
            total,
            record: &record,
        });
        records.push(record);
    }
    SweepSummary::new(&plan.spec, &plan.root, records)
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::collections::BTreeSet;

    use std::path::Path;

    use super::*;
    use crate::eval::EvalResults;
    use crate::report::run_report::tests::results;
    use crate::run_queue::run_state::tests::fake_checkpoint;
    use crate::run_queue::{FnExecutor, Phase, PlannedRun, eval_results_path};
    use crate::sweep::SweepSpec;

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

    impl RunExecutor for Fake {
        fn train(&mut self, point: &PlannedRun, resume: bool) -> anyhow::Result<()> {
            let id = &point.name;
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

        fn evaluate(&mut self, point: &PlannedRun) -> anyhow::Result<EvalResults> {
            let id = &point.name;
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
        assert!(matches!(&r[0].outcome, RunOutcome::Done(_)));
        assert_eq!(r[0].action, RunAction::Started);
        assert!(
            r[0].dir.join("report.md").exists(),
            "a report per evaluated point"
        );
        assert!(eval_results_path(&r[0].dir).exists());
        match &r[1].outcome {
            RunOutcome::Failed {
                phase: Phase::Train,
                message,
            } => assert!(message.contains("worker 1 died at step 5"), "{message}"),
            other => panic!("{other:?}"),
        }
        match &r[4].outcome {
            RunOutcome::Failed {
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
                .all(|(_, r)| matches!(r.outcome, RunOutcome::Done(_)))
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
        let actions: Vec<RunAction> = summary.records.iter().map(|r| r.action.clone()).collect();
        assert_eq!(actions[0], RunAction::AlreadyFinished);
        assert_eq!(actions[1], RunAction::Resumed { from_step: 4 });
        assert_eq!(actions[4], RunAction::Evaluated);
        assert!(
            summary
                .records
                .iter()
                .all(|r| matches!(r.outcome, RunOutcome::Done(_)))
        );
        // Finished points keep their stored results.
        match &summary.records[2].outcome {
            RunOutcome::Done(r) => assert_eq!(**r, results("momad", 6, 1.1)),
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
        let mut short = FnExecutor {
            train: |p: &PlannedRun, _resume: bool| {
                fake_checkpoint(&p.dir, 4);
                Ok(())
            },
            evaluate: |_p: &PlannedRun| -> anyhow::Result<EvalResults> {
                anyhow::bail!("must not evaluate")
            },
        };
        let mut stopper = Fake::new();
        stopper.stop_after_points = Some(2);
        let s = run_sweep(&plan, &mut stopper, &mut |_| {});
        assert_eq!(
            s.records
                .iter()
                .filter(|r| r.outcome == RunOutcome::NotRun)
                .count(),
            4
        );
        assert!(s.markdown().contains("not run"));
        let s = run_sweep(&plan, &mut short, &mut |_| {});
        assert_eq!(
            s.records[2].outcome,
            RunOutcome::Incomplete {
                step: Some(4),
                steps: 8
            }
        );
        assert_eq!(s.records[2].action, RunAction::Started);
        assert!(matches!(s.records[0].outcome, RunOutcome::Done(_)));

        // A point directory trained with another config is not resumed.
        let p = &plan.points[3];
        let mut other = p.run.config.clone();
        other.config.train.lr *= 2.0;
        std::fs::write(
            crate::run_dir::RunDir::new(&p.run.dir).config(),
            other.to_toml(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let mut fake = Fake::new();
        let s = run_sweep(&plan, &mut fake, &mut |_| {});
        match &s.records[3].outcome {
            RunOutcome::Failed {
                phase: Phase::Check,
                message,
            } => assert!(message.contains("different config"), "{message}"),
            other => panic!("{other:?}"),
        }
        assert!(!fake.calls.borrow().iter().any(|c| c.contains(&p.point.id)));
    }
}
