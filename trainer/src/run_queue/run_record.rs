//! What became of one named run: what [`super::run_once`] did ([`RunAction`]), which part failed
//! ([`Phase`]) and how it ended ([`RunOutcome`]).

use crate::eval::EvalResults;

/// What the runner decided to do with a run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RunAction {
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
    /// Nothing was done (the run's directory did not match, or the queue stopped first).
    NotRun,
}

/// Which part of a point failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Checking the run directory against the run's config (config changed).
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

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunOutcome {
    /// Evaluated (now or earlier).
    Done(Box<EvalResults>),
    /// Trained to its final checkpoint (a run that is not evaluated, e.g. a pipeline's stage 1).
    Trained,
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
        /// Steps the run trains for.
        steps: u64,
    },
    /// The queue stopped before this run.
    NotRun,
}
