//! [`ReportError`]: why a report could not be written.

use std::path::PathBuf;

/// Why a report (or one of its parts) could not be written. Each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be read or written (permissions, disk full; a retry after fixing that
    /// helps).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The run's `config.toml` does not load.
    #[error("{path}: {source}")]
    Config {
        /// The config file.
        path: PathBuf,
        /// What the loader said.
        source: crate::config::ConfigError,
    },
    /// The loss curve has no finite loss to draw.
    #[error("{path}: no step with a finite loss to draw")]
    EmptyCurve {
        /// The chart that was not drawn.
        path: PathBuf,
    },
    /// Drawing or encoding the chart failed.
    #[error("{path}: cannot draw the chart: {message}")]
    Plot {
        /// The chart.
        path: PathBuf,
        /// What plotters or the PNG encoder said.
        message: String,
    },
}
