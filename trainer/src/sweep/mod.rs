//! Sweeps: a grid over any config keys, each point its own multi-process run in
//! `<sweep root>/<point id>`, resumable, with a summary in the layout of the MomAD paper's
//! noise-level × history-frames ablations (`<root>/summary.md`, `<root>/summary.csv`).
//!
//! | step | item |
//! |---|---|
//! | read the sweep file | [`SweepSpec::read`] (format in [`sweep_spec`]) |
//! | resolve every point before anything runs | [`SweepPlan::resolve`] |
//! | run: skip finished, resume interrupted, start fresh; failures recorded | [`run_sweep`] with a [`crate::run_queue::RunExecutor`] (the engine `momad pipeline` shares) |
//! | summarise | [`SweepSummary::markdown`], [`SweepSummary::csv`], [`SweepSummary::write`] |
//! | aggregate over training seeds (`repeat = N` or a `train.seed` axis) | [`SeedSummary`] |
//! | judge the paper's claims, show its numbers (`[[claim]]`, `[[paper]]`) | [`judge`], [`claim`] |
//!
//! A point is a [`crate::run_queue::PlannedRun`] named by its id; how far it got is its
//! [`crate::run_queue::RunState`]. Nothing here prints; the CLI prints the summary.

pub mod claim;
pub mod point_record;
pub mod seed_plot;
pub mod seed_summary;
pub mod sweep_error;
pub mod sweep_plan;
pub mod sweep_runner;
pub mod sweep_spec;
pub mod sweep_summary;

pub use claim::{Claim, ClaimMetric, PaperRow, Verdict, judge};
pub use point_record::PointRecord;
pub use seed_summary::{SeedStat, SeedSummary};
pub use sweep_error::SweepError;
pub use sweep_plan::{PlannedPoint, SweepPlan};
pub use sweep_runner::{SweepEvent, run_sweep};
pub use sweep_spec::{GridAxis, SweepPoint, SweepSpec};
pub use sweep_summary::{
    SUMMARY_CSV_FILE, SUMMARY_MD_FILE, SUMMARY_SEEDS_CSV_FILE, SweepSummary, csv_field,
};
