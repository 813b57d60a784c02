//! [`check_shm_space`]: refuse to start a job whose all-reduce segments do not fit in
//! `/dev/shm`, with [`ShmSpaceError`] naming the directory, the sizes and the fix.

use std::path::{Path, PathBuf};

use super::job_ports::DATA_SAMPLES_PREALLOCATED;
use crate::collective::chunk_layout::ChunkLayout;
use crate::collective::job_spec::JobSpec;

/// Bytes of `/dev/shm` the whole job's data segments can touch: every rank publishes its
/// gradients and its reduced chunk, each with 3 preallocated samples.
fn job_shm_bytes(layout: &ChunkLayout, n_floats: usize, world: usize) -> u64 {
    let per_rank = DATA_SAMPLES_PREALLOCATED * (n_floats + layout.max_chunk_len()) * 4;
    (world * per_rank) as u64
}

/// Why the shared-memory filesystem cannot hold a job's segments.
#[derive(Debug, thiserror::Error)]
pub(super) enum ShmSpaceError {
    /// The path has an interior NUL byte.
    #[error("{}: the path has a NUL byte", .0.display())]
    Path(PathBuf),
    /// `statvfs` failed.
    #[error("cannot stat {}: {source}", dir.display())]
    Stat {
        /// The directory.
        dir: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Less space is free than the segments need.
    #[error(
        "{} has {} MiB free, but this job's all-reduce segments need {} MiB ({world} ranks \
         × {DATA_SAMPLES_PREALLOCATED} samples × ({n_floats} gradient + {chunk_floats} chunk \
         floats) × 4 B); give it more space, e.g. `docker run --shm-size={}g …` (or \
         `--ipc=host`), or free /dev/shm",
        dir.display(), mib(*free), mib(*needed), suggest_gib(*needed)
    )]
    TooSmall {
        /// The directory.
        dir: PathBuf,
        /// Free bytes.
        free: u64,
        /// Bytes the job needs.
        needed: u64,
        /// Ranks.
        world: usize,
        /// Gradient floats per rank.
        n_floats: usize,
        /// Longest chunk of the reduce-scatter.
        chunk_floats: usize,
    },
}

fn mib(bytes: u64) -> String {
    format!("{:.0}", bytes as f64 / (1024.0 * 1024.0))
}

/// 1.5 × the need, in whole GiB (at least 1).
fn suggest_gib(needed: u64) -> u64 {
    (needed as f64 * 1.5 / (1u64 << 30) as f64).ceil().max(1.0) as u64
}

/// Fails when the shared-memory filesystem has less free space than the job's segments need:
/// they are sparse files, so a too-small `/dev/shm` (Docker's default is 64 MiB) would otherwise
/// show up as a worker killed by SIGBUS the first time it touches a page.
///
/// # Errors
/// [`ShmSpaceError`] when the directory cannot be examined or has too little space.
pub(super) fn check_shm_space(
    dir: &Path,
    layout: &ChunkLayout,
    spec: &JobSpec,
) -> Result<(), ShmSpaceError> {
    let needed = job_shm_bytes(layout, spec.n_floats, spec.world_size);
    let c = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes())
        .map_err(|_| ShmSpaceError::Path(dir.to_path_buf()))?;
    // SAFETY: `c` is a valid NUL-terminated path and `st` a properly sized out-parameter.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(ShmSpaceError::Stat {
            dir: dir.to_path_buf(),
            source: std::io::Error::last_os_error(),
        });
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    if free >= needed {
        return Ok(());
    }
    Err(ShmSpaceError::TooSmall {
        dir: dir.to_path_buf(),
        free,
        needed,
        world: spec.world_size,
        n_floats: spec.n_floats,
        chunk_floats: layout.max_chunk_len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_filesystem_is_named_with_the_sizes_and_the_fix() {
        // /dev/shm cannot hold 2^40 floats per rank on any machine this runs on.
        let spec = JobSpec::new("shm-space", 0, 2, 1 << 40);
        let layout = ChunkLayout::new(spec.n_floats, spec.world_size);
        let err = check_shm_space(Path::new("/dev/shm"), &layout, &spec).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, ShmSpaceError::TooSmall { world: 2, .. }),
            "{msg}"
        );
        let needed = job_shm_bytes(&layout, spec.n_floats, 2);
        assert!(msg.contains(&format!("need {} MiB", mib(needed))), "{msg}");
        assert!(msg.starts_with("/dev/shm has "), "{msg}");
        assert!(msg.contains("--shm-size="), "{msg}");
        let small = JobSpec::new("shm-space", 0, 1, 16);
        let layout = ChunkLayout::new(small.n_floats, small.world_size);
        check_shm_space(Path::new("/dev/shm"), &layout, &small).unwrap();
    }

    #[test]
    fn a_missing_directory_is_a_stat_error() {
        let spec = JobSpec::new("shm-space", 0, 1, 16);
        let layout = ChunkLayout::new(spec.n_floats, spec.world_size);
        let err = check_shm_space(Path::new("/no/such/dir"), &layout, &spec).unwrap_err();
        assert!(matches!(err, ShmSpaceError::Stat { .. }), "{err}");
        assert!(err.to_string().contains("/no/such/dir"), "{err}");
    }
}
