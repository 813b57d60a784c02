//! [`SweepError`]: why a sweep file, a point or the summary could not be used.

use std::path::PathBuf;

/// Why a sweep could not be planned or its summary written. Every variant names the sweep file,
/// the key or the point.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// The sweep file could not be read.
    #[error("cannot read sweep file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The sweep file is not valid TOML or does not have the sweep layout.
    #[error("{path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// What is wrong (with the line where known).
        message: String,
    },
    /// A key of `[grid]` or `[set]` is unusable (empty axis, duplicate value, key in both tables…).
    #[error("{path}: `{key}`: {message}")]
    Key {
        /// The file.
        path: PathBuf,
        /// The config key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// Two points got the same directory name.
    #[error(
        "{path}: points {first} and {second} both map to directory `{id}`; make the grid values distinguishable"
    )]
    DuplicateId {
        /// The file.
        path: PathBuf,
        /// The shared id.
        id: String,
        /// Index of the first point.
        first: usize,
        /// Index of the second point.
        second: usize,
    },
    /// A point's config does not resolve (unknown key, bad value): nothing has been run.
    #[error("sweep point {id}: {source}")]
    Point {
        /// The point id.
        id: String,
        /// The loader's error, naming the key.
        source: crate::config::ConfigError,
    },
    /// A summary or results file could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
}
