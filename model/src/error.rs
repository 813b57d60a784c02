//! Error types of the model crate.

use std::path::PathBuf;

/// An out-of-range `[model]` or `[planner]` value (the one value error of every config section).
pub use momad_config_error::ConfigValueError;

/// Errors reading, writing or applying an anchor file.
#[derive(Debug, thiserror::Error)]
pub enum AnchorError {
    /// The file could not be read or written (retry may help if the cause is transient).
    #[error("anchor file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid anchor-set JSON document.
    #[error("anchor file {path}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// A tensor's data length does not match its shape, or its shape does not fit the model.
    #[error("anchor set field `{field}`: {message}")]
    Shape {
        /// Which tensor (`det`, `map`, `motion`, `plan`).
        field: &'static str,
        /// What is wrong, with the numbers.
        message: String,
    },
}

/// Inputs to a forward pass or a loss that do not fit the model (wrong shapes or counts).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputError {
    /// The number of slot states differs from the batch size.
    #[error("got {states} slot states for a batch of {batch}")]
    StateCount {
        /// Batch size of the images.
        batch: usize,
        /// Number of states passed in.
        states: usize,
    },
    /// A tensor or metadata shape differs from what the config implies.
    #[error("{what}: expected {expected}, got {got}")]
    Shape {
        /// The input.
        what: &'static str,
        /// Expected shape, as text.
        expected: String,
        /// Shape received, as text.
        got: String,
    },
    /// A cached slot state has the wrong sizes for this model (e.g. restored from another config).
    #[error("slot {slot} {bank} bank: {message}")]
    BankState {
        /// Batch slot.
        slot: usize,
        /// `det` or `map`.
        bank: &'static str,
        /// What is wrong.
        message: String,
    },
}
