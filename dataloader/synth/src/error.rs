//! Errors of the synthetic-world generator.

use std::path::PathBuf;

/// Why [`generate`](super::generate) failed. Nothing is retried automatically; every variant names
/// the field, location or path involved.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// A configuration value is out of range. Fix the value; retrying does not help.
    /// Its key is the setting's name (`scenes`, `image_width`, …; `data.synth.<name>` in a job
    /// config, `--<name>` of `momad data synth`). Not a `#[source]`: the message carries it.
    #[error("synth config: {0}")]
    InvalidConfig(momad_dataloader::config::ConfigValueError),
    /// The output directory exists, is not empty and was not created by this generator.
    #[error(
        "refusing to write into {path}: the directory is not empty and has no .momad_synth marker (choose an empty or new directory)"
    )]
    NotEmpty {
        /// The directory.
        path: PathBuf,
    },
    /// Reading, writing or deleting a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Encoding an image failed.
    #[error("{path}: encoding the image failed: {source}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The encoder error.
        #[source]
        source: image::ImageError,
    },
    /// Serialising a JSON file failed.
    #[error("{path}: writing JSON failed: {source}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The serialiser error.
        #[source]
        source: serde_json::Error,
    },
    /// No valid road layout was found for a location (a generator bug; try another seed).
    #[error("town of {location}: {message}")]
    Town {
        /// The location.
        location: String,
        /// The last geometric check that failed.
        message: String,
    },
    /// A scene could not be set up (e.g. no lane long enough for the ego).
    #[error("scene {scene}: {message}")]
    Scene {
        /// Scene name.
        scene: String,
        /// What went wrong.
        message: String,
    },
}

impl SynthError {
    /// An [`SynthError::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SynthError::Io {
            path: path.into(),
            source,
        }
    }
}
