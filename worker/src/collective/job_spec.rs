//! [`JobSpec`]: what a rank needs to know to join a job's collective.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::error::CollectiveError;

/// The per-user directory under which every job gets its iceoryx2 root directory
/// (`<runtime_dir>/<job_id>/`): `$XDG_RUNTIME_DIR/momad-iox2` when `XDG_RUNTIME_DIR` is an
/// absolute path short enough for socket paths, else `/tmp/momad-iox2-<uid>`. Kept short on
/// purpose: iceoryx2 places unix sockets there, and socket paths are limited to 107 bytes. A
/// shared directory would let one user's jobs fail at setup, or let a user who pre-creates it
/// control every job's parent directory; [`ensure_private_runtime_dir`] makes sure it is this
/// user's alone.
pub fn default_runtime_dir() -> PathBuf {
    if let Some(xdg) = std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from)
        && xdg.is_absolute()
    {
        let dir = xdg.join("momad-iox2");
        if dir
            .to_str()
            .is_some_and(|d| d.len() <= MAX_DEFAULT_RUNTIME_DIR_LEN)
        {
            return dir;
        }
    }
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    PathBuf::from(format!("/tmp/momad-iox2-{uid}"))
}

/// Why the iceoryx2 runtime directory cannot be used; each names the directory and the fix.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeDirError {
    /// It could not be created.
    #[error("cannot create the iceoryx2 runtime directory {}: {source}", dir.display())]
    Create {
        /// The directory.
        dir: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Its metadata could not be read.
    #[error("cannot inspect {}: {source}", dir.display())]
    Inspect {
        /// The directory.
        dir: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A symlink or a file is in its place.
    #[error(
        "the iceoryx2 runtime directory {} is not a directory (a symlink or file is in the way); remove it",
        dir.display()
    )]
    NotADirectory {
        /// The directory.
        dir: PathBuf,
    },
    /// Another user owns it.
    #[error(
        "the iceoryx2 runtime directory {} belongs to uid {owner}, not to you (uid {me}); another \
         user created it: remove it, or set XDG_RUNTIME_DIR to a directory of yours",
        dir.display()
    )]
    Foreign {
        /// The directory.
        dir: PathBuf,
        /// Its owner.
        owner: u32,
        /// The effective uid of this process.
        me: u32,
    },
    /// Its mode could not be set to 0700.
    #[error("cannot make {} private (chmod 700): {source}", dir.display())]
    Chmod {
        /// The directory.
        dir: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Creates the runtime directory `dir` (mode 0700) if it is missing, and checks that it is this
/// user's: a real directory (not a symlink), owned by the effective uid; its mode is set to
/// exactly 0700 (whatever the umask).
///
/// # Errors
/// [`RuntimeDirError`]: a directory that cannot be created, is not a directory, or belongs to
/// someone else.
pub fn ensure_private_runtime_dir(dir: &Path) -> Result<(), RuntimeDirError> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    let dir_buf = || dir.to_path_buf();
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(source) => {
            return Err(RuntimeDirError::Create {
                dir: dir_buf(),
                source,
            });
        }
    }
    let meta = std::fs::symlink_metadata(dir).map_err(|source| RuntimeDirError::Inspect {
        dir: dir_buf(),
        source,
    })?;
    if !meta.file_type().is_dir() {
        return Err(RuntimeDirError::NotADirectory { dir: dir_buf() });
    }
    // SAFETY: geteuid has no preconditions and cannot fail.
    let me = unsafe { libc::geteuid() };
    if meta.uid() != me {
        return Err(RuntimeDirError::Foreign {
            dir: dir_buf(),
            owner: meta.uid(),
            me,
        });
    }
    // Exactly 0700, whatever the umask did at creation: iceoryx2 sets the process umask to 0177
    // for a moment while it creates a socket (`unix_datagram_socket.rs`), so a directory made by
    // another thread at that moment comes out 0600, without the owner's search bit.
    if meta.mode() & 0o777 != 0o700 {
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).map_err(
            |source| RuntimeDirError::Chmod {
                dir: dir_buf(),
                source,
            },
        )?;
    }
    Ok(())
}

/// Longest accepted job id. The combined limit of [`SOCKET_PATH_LIMIT`] is usually tighter:
/// with the default runtime directory a job id may have at least 16 characters (the
/// coordinator's ids have at most 16).
pub const MAX_JOB_ID_LEN: usize = 24;

/// Longest accepted `runtime_dir` in bytes.
pub const MAX_RUNTIME_DIR_LEN: usize = 40;

/// Longest unix socket path Linux accepts (`sun_path` is 108 bytes with the NUL). iceoryx2
/// creates each event listener as a socket
/// `<runtime_dir>/<job_id>/iox2_<job_id>_<listener id, up to 39 digits>.event`, so
/// `len(runtime_dir) + 2 * len(job_id) + 53` must not exceed it.
pub const SOCKET_PATH_LIMIT: usize = 107;

/// Longest default runtime directory: it leaves room for job ids of 16 characters.
const MAX_DEFAULT_RUNTIME_DIR_LEN: usize = SOCKET_PATH_LIMIT - SOCKET_PATH_OVERHEAD - 2 * 16;

/// Bytes of the longest listener socket path beyond `runtime_dir` and twice the job id.
const SOCKET_PATH_OVERHEAD: usize = 53;

/// Default timeout of one collective call ([`JobSpec::timeout`]).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(60);
/// Default timeout of the rendezvous in `connect` ([`JobSpec::connect_timeout`]).
pub const DEFAULT_CONNECT_TIMEOUT: Duration = Duration::from_secs(60);
/// Default busy-poll time before a rank blocks on its event listener ([`JobSpec::spin`]).
pub const DEFAULT_SPIN: Duration = Duration::from_micros(30);
/// Default interval of the peer liveness check while blocked ([`JobSpec::liveness_interval`]).
pub const DEFAULT_LIVENESS_INTERVAL: Duration = Duration::from_millis(100);

/// Describes one rank of a job: who it is, how many floats one all-reduce carries, and how long
/// to wait for peers.
///
/// Every rank of a job must use the same `job_id`, `world_size`, `n_floats` and `runtime_dir`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobSpec {
    /// The job id: ASCII letters, digits or `-` (no `_`, so that the shared-memory prefix
    /// `iox2_<job_id>_` of one job is never a prefix of another job's), at most
    /// [`MAX_JOB_ID_LEN`] and, with the default runtime directory, at least 16 are allowed (see
    /// [`SOCKET_PATH_LIMIT`]).
    pub job_id: String,
    /// This rank, `0..world_size`.
    pub rank: usize,
    /// Number of ranks in the job.
    pub world_size: usize,
    /// Length of the all-reduce buffer in `f32`s, the same on every rank and every step.
    pub n_floats: usize,
    /// How long one collective call waits for its peers before it fails with
    /// [`CollectiveError::Timeout`]. A peer that is dead is reported sooner, after at most about
    /// one [`liveness_interval`](Self::liveness_interval).
    pub timeout: Duration,
    /// How long `connect` waits for all ranks to create their ports.
    pub connect_timeout: Duration,
    /// How long a waiting rank busy-polls before it blocks on its event listener.
    pub spin: Duration,
    /// How often a blocked rank checks that its peers' iceoryx2 nodes are alive.
    pub liveness_interval: Duration,
    /// Directory holding the per-job iceoryx2 root directories (default [`default_runtime_dir`]).
    pub runtime_dir: PathBuf,
}

impl JobSpec {
    /// A spec with the default timeouts and runtime directory.
    pub fn new(job_id: impl Into<String>, rank: usize, world_size: usize, n_floats: usize) -> Self {
        Self {
            job_id: job_id.into(),
            rank,
            world_size,
            n_floats,
            timeout: DEFAULT_TIMEOUT,
            connect_timeout: DEFAULT_CONNECT_TIMEOUT,
            spin: DEFAULT_SPIN,
            liveness_interval: DEFAULT_LIVENESS_INTERVAL,
            runtime_dir: default_runtime_dir(),
        }
    }

    /// This job's iceoryx2 root directory, `<runtime_dir>/<job_id>/`.
    pub fn root_dir(&self) -> PathBuf {
        job_root_dir(&self.runtime_dir, &self.job_id)
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`CollectiveError::InvalidSpec`] naming the field and its value.
    pub fn validate(&self) -> Result<(), CollectiveError> {
        self.check().map_err(|reason| CollectiveError::InvalidSpec {
            rank: self.rank,
            reason,
        })
    }

    fn check(&self) -> Result<(), SpecError> {
        validate_job_id(&self.job_id)?;
        if self.world_size == 0 {
            return Err(SpecError::ZeroWorldSize);
        }
        if self.rank >= self.world_size {
            return Err(SpecError::RankOutOfRange {
                rank: self.rank,
                world_size: self.world_size,
            });
        }
        if self.n_floats == 0 {
            return Err(SpecError::EmptyBuffer);
        }
        for (name, value) in [
            ("timeout", self.timeout),
            ("connect_timeout", self.connect_timeout),
            ("liveness_interval", self.liveness_interval),
        ] {
            if value.is_zero() {
                return Err(SpecError::ZeroDuration(name));
            }
        }
        validate_runtime_dir(&self.runtime_dir)?;
        let dir_len = self.runtime_dir.as_os_str().len();
        let socket_len = dir_len + 2 * self.job_id.len() + SOCKET_PATH_OVERHEAD;
        if socket_len > SOCKET_PATH_LIMIT {
            return Err(SpecError::SocketPathTooLong {
                job_id: self.job_id.clone(),
                runtime_dir: self.runtime_dir.clone(),
                socket_len,
                max_id: SOCKET_PATH_LIMIT.saturating_sub(dir_len + SOCKET_PATH_OVERHEAD) / 2,
            });
        }
        Ok(())
    }
}

/// Why a [`JobSpec`], a job id or a runtime directory cannot describe a job; each names the
/// field and its value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    /// The job id is empty or longer than [`MAX_JOB_ID_LEN`].
    #[error("job_id must have 1 to {MAX_JOB_ID_LEN} characters, got {} ({job_id:?})", job_id.len())]
    JobIdLength {
        /// The job id as given.
        job_id: String,
    },
    /// The job id has a character other than ASCII letters, digits and `-`.
    #[error("job_id may contain only ASCII letters, digits and '-', got {bad:?} in {job_id:?}")]
    JobIdChar {
        /// The job id as given.
        job_id: String,
        /// The first offending character.
        bad: char,
    },
    /// `world_size` is 0.
    #[error("world_size must be at least 1, got 0")]
    ZeroWorldSize,
    /// `rank` is not below `world_size`.
    #[error("rank must be below world_size {world_size}, got {rank}")]
    RankOutOfRange {
        /// The rank as given.
        rank: usize,
        /// The world size.
        world_size: usize,
    },
    /// The leg between hosts names a host outside `0..hosts`.
    #[error("the host must be below the number of hosts {hosts}, got {host}")]
    HostOutOfRange {
        /// The host as given.
        host: usize,
        /// The number of hosts.
        hosts: usize,
    },
    /// `n_floats` is 0.
    #[error("n_floats must be at least 1, got 0")]
    EmptyBuffer,
    /// A timeout or interval (named) is zero.
    #[error("{0} must be positive, got 0")]
    ZeroDuration(&'static str),
    /// The runtime directory is not valid UTF-8.
    #[error("runtime_dir must be valid UTF-8, got {}", .0.display())]
    RuntimeDirNotUtf8(PathBuf),
    /// The runtime directory is relative.
    #[error("runtime_dir must be an absolute path, got {0:?}")]
    RuntimeDirRelative(PathBuf),
    /// The runtime directory is longer than [`MAX_RUNTIME_DIR_LEN`].
    #[error(
        "runtime_dir must have at most {MAX_RUNTIME_DIR_LEN} bytes (iceoryx2 puts unix sockets \
         under it), got {} ({:?})", .0.as_os_str().len(), .0
    )]
    RuntimeDirTooLong(PathBuf),
    /// The job id and runtime directory together make iceoryx2 socket paths over the limit.
    #[error(
        "job_id {job_id:?} is too long for runtime_dir {}: iceoryx2's listener sockets would \
         need {socket_len} bytes of path, the limit is {SOCKET_PATH_LIMIT}; use a job id of at \
         most {max_id} characters or a shorter runtime_dir", runtime_dir.display()
    )]
    SocketPathTooLong {
        /// The job id.
        job_id: String,
        /// The runtime directory.
        runtime_dir: PathBuf,
        /// The socket path length they need.
        socket_len: usize,
        /// The longest job id that would fit this directory.
        max_id: usize,
    },
    /// iceoryx2 rejects a name derived from the job id or runtime directory.
    #[error("invalid iceoryx2 {what} {value:?}: {detail}")]
    IceoryxName {
        /// Which name: "prefix" or "root path".
        what: &'static str,
        /// The name.
        value: String,
        /// iceoryx2's error.
        detail: String,
    },
}

/// `<runtime_dir>/<job_id>/`.
pub(crate) fn job_root_dir(runtime_dir: &Path, job_id: &str) -> PathBuf {
    runtime_dir.join(job_id)
}

/// Checks a job id; the error names the problem.
pub(crate) fn validate_job_id(job_id: &str) -> Result<(), SpecError> {
    if job_id.is_empty() || job_id.len() > MAX_JOB_ID_LEN {
        return Err(SpecError::JobIdLength {
            job_id: job_id.to_string(),
        });
    }
    if let Some(bad) = job_id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-'))
    {
        return Err(SpecError::JobIdChar {
            job_id: job_id.to_string(),
            bad,
        });
    }
    Ok(())
}

/// Checks that a runtime directory is absolute, UTF-8 and short enough for socket paths.
pub(crate) fn validate_runtime_dir(dir: &Path) -> Result<(), SpecError> {
    let Some(text) = dir.to_str() else {
        return Err(SpecError::RuntimeDirNotUtf8(dir.to_path_buf()));
    };
    if !dir.is_absolute() {
        return Err(SpecError::RuntimeDirRelative(dir.to_path_buf()));
    }
    if text.len() > MAX_RUNTIME_DIR_LEN {
        return Err(SpecError::RuntimeDirTooLong(dir.to_path_buf()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_default_spec_is_valid() {
        JobSpec::new("job-42", 1, 2, 10).validate().unwrap();
        JobSpec::new("a".repeat(16), 1, 2, 10).validate().unwrap();
    }

    #[test]
    fn bad_fields_are_named() {
        let cases: Vec<(JobSpec, &str)> = vec![
            (JobSpec::new("job_42", 0, 2, 10), "'_'"),
            (JobSpec::new("", 0, 2, 10), "job_id must have 1 to"),
            (JobSpec::new("a".repeat(25), 0, 2, 10), "got 25"),
            (
                JobSpec {
                    runtime_dir: "/tmp/momad-iox2".into(),
                    ..JobSpec::new("a".repeat(20), 0, 2, 10)
                },
                "use a job id of at most 19 characters",
            ),
            (
                JobSpec::new("j", 2, 2, 10),
                "rank must be below world_size 2, got 2",
            ),
            (JobSpec::new("j", 0, 0, 10), "world_size must be at least 1"),
            (JobSpec::new("j", 0, 1, 0), "n_floats must be at least 1"),
            (
                JobSpec {
                    timeout: Duration::ZERO,
                    ..JobSpec::new("j", 0, 1, 1)
                },
                "timeout must be positive",
            ),
            (
                JobSpec {
                    runtime_dir: "rel/dir".into(),
                    ..JobSpec::new("j", 0, 1, 1)
                },
                "absolute",
            ),
            (
                JobSpec {
                    runtime_dir: format!("/tmp/{}", "x".repeat(40)).into(),
                    ..JobSpec::new("j", 0, 1, 1)
                },
                "at most 40 bytes",
            ),
        ];
        for (spec, expected) in cases {
            let msg = spec.validate().unwrap_err().to_string();
            assert!(
                msg.contains(expected),
                "{msg:?} should contain {expected:?}"
            );
        }
    }

    #[test]
    fn root_dir_is_under_the_runtime_dir() {
        let spec = JobSpec::new("j7", 0, 1, 1);
        assert_eq!(spec.root_dir(), default_runtime_dir().join("j7"));
    }

    #[test]
    fn the_default_runtime_dir_is_per_user_and_fits_socket_paths() {
        let dir = default_runtime_dir();
        validate_runtime_dir(&dir).unwrap();
        let uid = unsafe { libc::geteuid() };
        let text = dir.display().to_string();
        assert!(
            text.ends_with(&format!("momad-iox2-{uid}"))
                || std::env::var_os("XDG_RUNTIME_DIR").is_some(),
            "{text}"
        );
    }

    #[test]
    fn runtime_dirs_are_private_and_foreign_ones_are_refused() {
        use std::os::unix::fs::{MetadataExt, PermissionsExt};
        let base = PathBuf::from(format!("/tmp/momad-rtdir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        std::fs::create_dir_all(&base).unwrap();
        // Created private.
        let fresh = base.join("fresh");
        ensure_private_runtime_dir(&fresh).unwrap();
        assert_eq!(std::fs::metadata(&fresh).unwrap().mode() & 0o777, 0o700);
        // An own directory left open by an older version is tightened.
        let open = base.join("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o755)).unwrap();
        ensure_private_runtime_dir(&open).unwrap();
        assert_eq!(std::fs::metadata(&open).unwrap().mode() & 0o777, 0o700);
        // One that lost the owner's search bit (made while iceoryx2's umask 0177 was in force on
        // another thread) gets it back.
        let no_search = base.join("no-search");
        std::fs::create_dir(&no_search).unwrap();
        std::fs::set_permissions(&no_search, std::fs::Permissions::from_mode(0o600)).unwrap();
        ensure_private_runtime_dir(&no_search).unwrap();
        assert_eq!(std::fs::metadata(&no_search).unwrap().mode() & 0o777, 0o700);
        // A symlink (to a directory of ours) is refused.
        let link = base.join("link");
        std::os::unix::fs::symlink(&fresh, &link).unwrap();
        let e = ensure_private_runtime_dir(&link).unwrap_err();
        assert!(matches!(e, RuntimeDirError::NotADirectory { .. }), "{e}");
        assert!(e.to_string().contains("not a directory"), "{e}");
        // Another user's directory is refused, naming its owner (needs root to create one).
        if unsafe { libc::geteuid() } == 0 {
            let foreign = base.join("foreign");
            std::fs::create_dir(&foreign).unwrap();
            let c = std::ffi::CString::new(foreign.to_str().unwrap()).unwrap();
            assert_eq!(unsafe { libc::chown(c.as_ptr(), 4242, 4242) }, 0);
            let e = ensure_private_runtime_dir(&foreign)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("belongs to uid 4242") && e.contains(foreign.to_str().unwrap()),
                "{e}"
            );
        }
        std::fs::remove_dir_all(&base).unwrap();
    }
}
