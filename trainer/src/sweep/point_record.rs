//! [`PointRecord`]: what became of one sweep point (what the runner did, how it ended), read by
//! the runner that fills it and the summaries that report it.

use std::path::PathBuf;

use crate::run_queue::{RunAction, RunOutcome};

/// One point of a finished sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct PointRecord {
    /// Position in the expansion.
    pub index: usize,
    /// Point id.
    pub id: String,
    /// `(key, value)` per axis.
    pub values: Vec<(String, toml::Value)>,
    /// Run directory.
    pub dir: PathBuf,
    /// What was done.
    pub action: RunAction,
    /// How it ended.
    pub outcome: RunOutcome,
    /// Problems that did not fail the point (e.g. the report could not be written).
    pub warnings: Vec<String>,
}
