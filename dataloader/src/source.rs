//! Where samples and camera JPEGs come from: a nuScenes tree on disk ([`TreeSource`]) or a folder
//! of MCAP scene shards ([`crate::shards::ShardSource`]). Both yield the same [`Sample`]s in the
//! same canonical order (scene name, then frame index) and the same JPEG bytes.

use std::path::{Path, PathBuf};

use crate::sample::Sample;

/// Errors reading frames.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A sample or camera index is out of range.
    #[error("no camera {camera} in sample {sample} (the source has {samples} samples)")]
    OutOfRange {
        /// Sample index.
        sample: usize,
        /// Camera index.
        camera: usize,
        /// Number of samples.
        samples: usize,
    },
    /// A shard is malformed.
    #[error("shard {path}: {reason}")]
    Shard {
        /// The shard file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A source of assembled samples and their camera images.
pub trait FrameSource: Send + Sync {
    /// All samples, in canonical order (scene name, frame index).
    fn samples(&self) -> &[Sample];
    /// The JPEG bytes of camera `camera` (index into `Sample::cameras`) of sample `sample`.
    fn jpeg(&self, sample: usize, camera: usize) -> Result<Vec<u8>, SourceError>;
    /// A short description for logs (`tree /data/synth` or `shards /data/shards`).
    fn describe(&self) -> String;
}

/// Sorts samples into the canonical order shared by every source.
pub fn canonical_order(samples: &mut [Sample]) {
    samples.sort_by(|a, b| a.scene_name.cmp(&b.scene_name).then(a.frame_index.cmp(&b.frame_index)));
}

/// Samples assembled from a nuScenes tree; JPEGs are read from the dataroot.
#[derive(Debug, Clone)]
pub struct TreeSource {
    root: PathBuf,
    samples: Vec<Sample>,
}

impl TreeSource {
    /// A source over already assembled `samples` whose files live under `root`.
    pub fn new(root: &Path, mut samples: Vec<Sample>) -> Self {
        canonical_order(&mut samples);
        Self { root: root.to_path_buf(), samples }
    }

    /// The dataroot.
    pub fn root(&self) -> &Path {
        &self.root
    }
}

impl FrameSource for TreeSource {
    fn samples(&self) -> &[Sample] {
        &self.samples
    }

    fn jpeg(&self, sample: usize, camera: usize) -> Result<Vec<u8>, SourceError> {
        let cam = self.samples.get(sample).and_then(|s| s.cameras.get(camera)).ok_or(SourceError::OutOfRange {
            sample,
            camera,
            samples: self.samples.len(),
        })?;
        let path = self.root.join(&cam.filename);
        std::fs::read(&path).map_err(|source| SourceError::Io { path, source })
    }

    fn describe(&self) -> String {
        format!("tree {}", self.root.display())
    }
}
