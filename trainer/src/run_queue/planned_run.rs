//! [`PlannedRun`]: one named run of a pipeline or a sweep — its name, directory and resolved
//! config — and the check that its directory holds no run of another config.

use std::path::PathBuf;

use crate::config::ResolvedConfig;
use crate::report::load_run_config;
use crate::run_dir::RunDir;

/// One run with its resolved config and directory.
#[derive(Debug, Clone)]
pub struct PlannedRun {
    /// The run's name (`stage1`, a stage-2 run's name, a sweep point's id).
    pub name: String,
    /// Its directory.
    pub dir: PathBuf,
    /// The resolved config.
    pub config: ResolvedConfig,
}

/// Why a run's directory cannot be used for it.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The directory holds a run of another config.
    #[error(
        "run `{name}`: {dir} was trained with a different config than it is given now; restore \
         the pipeline or sweep file, use another --root, or move that directory away"
    )]
    ConfigChanged {
        /// The run name.
        name: String,
        /// Its directory.
        dir: PathBuf,
    },
    /// The directory's stored config cannot be read.
    #[error("run `{name}`: {message}")]
    Unreadable {
        /// The run name.
        name: String,
        /// What failed (names the file).
        message: String,
    },
}

impl PlannedRun {
    /// Checks that `dir` holds no run, or a run of exactly this config.
    ///
    /// # Errors
    /// [`RunDirError`].
    pub fn check_dir(&self) -> Result<(), RunDirError> {
        if !RunDir::new(&self.dir).config().exists() {
            return Ok(());
        }
        match load_run_config(&self.dir) {
            Ok(stored) if stored.config == self.config.config => Ok(()),
            Ok(_) => Err(RunDirError::ConfigChanged {
                name: self.name.clone(),
                dir: self.dir.clone(),
            }),
            Err(e) => Err(RunDirError::Unreadable {
                name: self.name.clone(),
                message: e.to_string(),
            }),
        }
    }
}
