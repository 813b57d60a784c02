//! Where samples and camera JPEGs come from: a nuScenes tree on disk ([`TreeSource`]) or a folder
//! of MCAP scene shards ([`crate::shards::ShardSource`]; [`crate::split_source::open_split`]
//! opens either). Both yield the same [`Sample`]s in the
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
    /// A lidar point cloud is malformed.
    #[error("{path}: {reason}")]
    Lidar {
        /// The `.pcd.bin` file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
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
    /// The lidar points `[x, y, z]` (lidar frame) of sample `sample`, or `None` when the source
    /// carries no point clouds (MCAP shards): dense depth supervision then skips the sample.
    fn lidar_points(&self, sample: usize) -> Result<Option<Vec<[f32; 3]>>, SourceError> {
        let _ = sample;
        Ok(None)
    }
}

/// Sample `sample` of `samples`, or [`SourceError::OutOfRange`].
pub(crate) fn sample_at(samples: &[Sample], sample: usize) -> Result<&Sample, SourceError> {
    samples.get(sample).ok_or(SourceError::OutOfRange {
        sample,
        camera: 0,
        samples: samples.len(),
    })
}

/// Floats per point of a nuScenes `.pcd.bin` (x, y, z, intensity, ring).
pub const LIDAR_POINT_FLOATS: usize = 5;

/// The `[x, y, z]` of every point of a nuScenes `.pcd.bin` (little-endian float32, 5 per point).
///
/// # Errors
/// [`SourceError::Lidar`] when the length is not a whole number of points.
pub fn parse_lidar(path: &std::path::Path, bytes: &[u8]) -> Result<Vec<[f32; 3]>, SourceError> {
    let stride = 4 * LIDAR_POINT_FLOATS;
    if !bytes.len().is_multiple_of(stride) {
        return Err(SourceError::Lidar {
            path: path.to_path_buf(),
            reason: format!(
                "{} bytes is not a whole number of {stride}-byte points",
                bytes.len()
            ),
        });
    }
    let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    Ok(bytes
        .chunks_exact(stride)
        .map(|p| [f(&p[0..4]), f(&p[4..8]), f(&p[8..12])])
        .collect())
}

/// Sorts samples into the canonical order shared by every source.
pub fn canonical_order(samples: &mut [Sample]) {
    samples.sort_by(|a, b| {
        a.scene_name
            .cmp(&b.scene_name)
            .then(a.frame_index.cmp(&b.frame_index))
    });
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
        Self {
            root: root.to_path_buf(),
            samples,
        }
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
        let cam = self
            .samples
            .get(sample)
            .and_then(|s| s.cameras.get(camera))
            .ok_or(SourceError::OutOfRange {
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

    fn lidar_points(&self, sample: usize) -> Result<Option<Vec<[f32; 3]>>, SourceError> {
        let s = sample_at(&self.samples, sample)?;
        let path = self.root.join(&s.lidar_filename);
        let bytes = std::fs::read(&path).map_err(|source| SourceError::Io {
            path: path.clone(),
            source,
        })?;
        parse_lidar(&path, &bytes).map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lidar_points_keep_xyz_and_reject_partial_points() {
        let floats = [1.0f32, 2.0, 3.0, 9.0, 0.0, -4.0, 5.5, 6.0, 1.0, 2.0];
        let bytes: Vec<u8> = floats.iter().flat_map(|v| v.to_le_bytes()).collect();
        let p = std::path::Path::new("x.pcd.bin");
        assert_eq!(
            parse_lidar(p, &bytes).unwrap(),
            vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 6.0]]
        );
        let e = parse_lidar(p, &bytes[..bytes.len() - 4]).unwrap_err();
        assert!(e.to_string().contains("x.pcd.bin"), "{e}");
    }
}
