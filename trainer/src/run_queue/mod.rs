//! Named runs brought to their end, resumably: one engine for `momad pipeline` (stage 1, then
//! the stage-2 runs, stopping at the first that fails) and `momad sweep` (every grid point,
//! recording failures and going on).
//!
//! | item | what |
//! |---|---|
//! | [`PlannedRun`] | a run's name, directory and resolved config; [`PlannedRun::check_dir`] |
//! | [`RunState`] | how far its directory got: fresh, interrupted at a step, trained, finished |
//! | [`run_once`] with a [`RunExecutor`] | skip, evaluate, resume or start it; [`RunResult`] says what was done ([`RunAction`]) and how it ended ([`RunOutcome`]) |
//!
//! A run is *finished* when its final checkpoint (`train.steps`) and `eval/results.json` are
//! present, *interrupted* when it has checkpoints but not the final one, *fresh* otherwise.
//! Nothing here prints.

pub mod planned_run;
pub mod run_executor;
pub mod run_once;
pub mod run_record;
pub mod run_state;

pub use planned_run::{PlannedRun, RunDirError};
pub use run_executor::{FnExecutor, RunExecutor};
pub use run_once::{RunResult, run_once, save_results};
pub use run_record::{Phase, RunAction, RunOutcome};
pub use run_state::{RunState, eval_results_path, read_eval_results};
