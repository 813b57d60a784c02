//! `momad-trainer`: the coordinator side of momad — the command line, experiment configs,
//! launching and supervising worker processes, checkpoints and resume, sweeps, evaluation and
//! reports. The metrics themselves live in `momad-metrics`, re-exported as [`metrics`]. The binary `momad` (root package) is a thin shell around [`cli::main`].
#![warn(missing_docs)]

pub mod cli;
pub mod config;
pub mod coordinator;
pub mod eval;
pub mod pipeline;
pub mod report;
pub mod run_inputs;
pub mod run_queue;
pub mod sweep;

/// The run-directory layout (owned by the worker crate, which reads and writes it too).
pub use momad_worker::run_dir;

/// Evaluation metrics (the `momad-metrics` crate).
pub use momad_metrics as metrics;
