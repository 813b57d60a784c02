//! [`PointRecord`]: what became of one sweep point (what the runner did, how it ended), read by
//! the runner that fills it and the summaries that report it.

use std::path::PathBuf;

use crate::eval::EvalResults;

/// What the runner decided to do with a point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PointAction {
    /// Final checkpoint and results were already there.
    AlreadyFinished,
    /// Trained earlier; evaluated now.
    Evaluated,
    /// Resumed from a checkpoint, then evaluated.
    Resumed {
        /// Step of the checkpoint resumed from.
        from_step: u64,
    },
    /// Trained from the start, then evaluated.
    Started,
    /// Nothing was done (the point's directory did not match, or the sweep stopped first).
    NotRun,
}

/// Which part of a point failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Checking the point directory against the sweep (config changed).
    Check,
    /// Training.
    Train,
    /// Evaluation.
    Evaluate,
    /// Storing the results.
    Save,
}

impl Phase {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Check => "check",
            Phase::Train => "train",
            Phase::Evaluate => "evaluate",
            Phase::Save => "save",
        }
    }
}

/// How a point ended.
#[derive(Debug, Clone, PartialEq)]
pub enum PointOutcome {
    /// Evaluated (now or earlier).
    Done(Box<EvalResults>),
    /// A phase failed; `message` is the whole error chain.
    Failed {
        /// The phase.
        phase: Phase,
        /// The error.
        message: String,
    },
    /// Training returned without the final checkpoint.
    Incomplete {
        /// Newest checkpoint step (`None`: none).
        step: Option<u64>,
        /// Steps the point trains for.
        steps: u64,
    },
    /// The sweep stopped before this point.
    NotRun,
}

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
    pub action: PointAction,
    /// How it ended.
    pub outcome: PointOutcome,
    /// Problems that did not fail the point (e.g. the report could not be written).
    pub warnings: Vec<String>,
}
