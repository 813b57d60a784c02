//! Evaluation: inference over the validation and Turning splits (sharded over worker processes in
//! scene order, temporal state carried frame to frame), metrics, results files, reports.

pub mod mcap_export;
pub mod results;
pub mod runner;
pub mod worker_agreement;

pub use results::{EvalResults, SplitResults};
pub use runner::{EvalOptions, Evaluation, evaluate, shard_scenes};
