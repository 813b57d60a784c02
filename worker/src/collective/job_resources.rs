//! A job's iceoryx2 resources: its isolated config (shared-memory prefix `iox2_<job_id>_`, root
//! directory `<runtime_dir>/<job_id>/`), its node and service names, and their removal when the
//! job is over ([`cleanup_job`]) or was abandoned ([`cleanup_stale_jobs`]).

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use super::error::CollectiveError;
use super::job_spec::{
    SpecError, default_runtime_dir, job_root_dir, validate_job_id, validate_runtime_dir,
};

/// Where POSIX shared memory lives on Linux; iceoryx2's segments are files here.
pub(crate) const SHM_DIR: &str = "/dev/shm";

/// A job directory younger than this is never treated as stale by [`cleanup_stale_jobs`]: its
/// ranks may still be starting and not have created their nodes yet.
pub const STALE_JOB_GRACE: Duration = Duration::from_secs(120);

/// The shared-memory file prefix of a job, `iox2_<job_id>_`.
pub(crate) fn shm_prefix(job_id: &str) -> String {
    format!("iox2_{job_id}_")
}

/// The iceoryx2 node name of a rank, `<job_id>-r<rank>`.
pub(crate) fn node_name(job_id: &str, rank: usize) -> String {
    format!("{job_id}-r{rank}")
}

/// The name of one of a rank's services, `momad/<job_id>/<kind>/<rank>`.
pub(crate) fn service_name(job_id: &str, kind: &str, rank: usize) -> String {
    format!("momad/{job_id}/{kind}/{rank}")
}

/// The iceoryx2 config that isolates one job: its own file prefix and root directory, and
/// dead-node cleanup on node creation and service open (so restarting a crashed job under the
/// same id needs no manual step) but not on node destruction.
///
/// # Errors
/// [`SpecError::IceoryxName`] when iceoryx2 rejects the prefix or root path they make.
pub fn job_config(runtime_dir: &Path, job_id: &str) -> Result<Config, SpecError> {
    let invalid = |what, value: &str, e: &dyn std::fmt::Debug| SpecError::IceoryxName {
        what,
        value: value.to_string(),
        detail: format!("{e:?}"),
    };
    let mut config = Config::default();
    let prefix = shm_prefix(job_id);
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| invalid("prefix", &prefix, &e))?;
    let root = format!("{}/", job_root_dir(runtime_dir, job_id).display());
    let root_path = iceoryx2::prelude::Path::new(root.as_bytes())
        .map_err(|e| invalid("root path", &root, &e))?;
    config.global.set_root_path(&root_path);
    // A rank that exits must not remove the nodes of dead peers: the survivors would then see
    // the dead rank as gone instead of dead. Dead nodes are removed when a node of the job is
    // created (a restart) and by `cleanup_job`.
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    Ok(config)
}

/// What [`cleanup_job`] removed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead iceoryx2 nodes whose resources iceoryx2 itself removed first.
    pub dead_nodes: usize,
    /// Files removed from `/dev/shm` (`iox2_<job_id>_*`).
    pub shm_files: usize,
    /// Whether the job's root directory existed and was removed.
    pub root_dir_removed: bool,
}

/// Removes every resource of job `job_id` under the default runtime directory
/// ([`default_runtime_dir`]): the coordinator calls it after all workers exited or died.
///
/// # Errors
/// See [`cleanup_job_in`].
pub fn cleanup_job(job_id: &str) -> Result<CleanupReport, CollectiveError> {
    cleanup_job_in(&default_runtime_dir(), job_id)
}

/// Removes every resource of job `job_id`: iceoryx2 first cleans the nodes of dead ranks, then
/// every `/dev/shm/iox2_<job_id>_*` file and the root directory `<runtime_dir>/<job_id>/` are
/// deleted (iceoryx2 itself leaves a 16-byte `…global_mgmt` segment behind even after clean
/// runs). Safe to call twice.
///
/// # Errors
/// [`CollectiveError::InvalidJobId`] for a malformed job id or runtime directory,
/// [`CollectiveError::JobStillRunning`] if a rank of the job is still alive (stopped processes
/// count as alive), [`CollectiveError::Cleanup`] if a file cannot be removed.
pub fn cleanup_job_in(runtime_dir: &Path, job_id: &str) -> Result<CleanupReport, CollectiveError> {
    let invalid = |reason: SpecError| CollectiveError::InvalidJobId {
        job_id: job_id.to_string(),
        reason,
    };
    validate_job_id(job_id).map_err(invalid)?;
    validate_runtime_dir(runtime_dir).map_err(invalid)?;
    let root = job_root_dir(runtime_dir, job_id);
    let mut report = CleanupReport::default();

    if root.is_dir() {
        let config = job_config(runtime_dir, job_id).map_err(invalid)?;
        let census = NodeCensus::take(&config);
        if !census.alive.is_empty() {
            return Err(CollectiveError::JobStillRunning {
                job_id: job_id.to_string(),
                alive: census.alive,
            });
        }
        report.dead_nodes = census.dead_cleaned;
    }

    report.shm_files = remove_shm_files(Path::new(SHM_DIR), job_id)?;

    match fs::remove_dir_all(&root) {
        Ok(()) => report.root_dir_removed = true,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(source) => {
            return Err(CollectiveError::Cleanup {
                job_id: job_id.to_string(),
                path: root,
                source,
            });
        }
    }
    Ok(report)
}

/// Folder of a job's root directory where ranks that leave without their coordinator sign out.
const LEFT_DIR: &str = "left";

/// Signs rank `rank` out of job `job_id` (under [`default_runtime_dir`]) when its coordinator
/// died; the last of the `world` ranks to sign out removes the job's `/dev/shm` files and root
/// directory. Returns whether this call removed them. Nobody else would: the coordinator that
/// removes them after a normal end is gone, and the other ranks' nodes are still alive when
/// each decides to leave, so [`cleanup_job`] would refuse.
///
/// # Errors
/// A malformed job id, or a file that cannot be written or removed.
pub fn leave_job(job_id: &str, rank: usize, world: usize) -> Result<bool, CollectiveError> {
    leave_job_in(&default_runtime_dir(), job_id, rank, world)
}

/// [`leave_job`] under another runtime directory.
///
/// # Errors
/// See [`leave_job`].
pub fn leave_job_in(
    runtime_dir: &Path,
    job_id: &str,
    rank: usize,
    world: usize,
) -> Result<bool, CollectiveError> {
    validate_job_id(job_id).map_err(|reason| CollectiveError::InvalidJobId {
        job_id: job_id.to_string(),
        reason,
    })?;
    let root = job_root_dir(runtime_dir, job_id);
    let left = root.join(LEFT_DIR);
    let cleanup_err = |path: PathBuf, source| CollectiveError::Cleanup {
        job_id: job_id.to_string(),
        path,
        source,
    };
    fs::create_dir_all(&left).map_err(|e| cleanup_err(left.clone(), e))?;
    let mark = left.join(format!("rank-{rank}"));
    fs::write(&mark, b"").map_err(|e| cleanup_err(mark.clone(), e))?;
    let signed = fs::read_dir(&left)
        .map_err(|e| cleanup_err(left.clone(), e))?
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with("rank-"))
        .count();
    if signed < world {
        return Ok(false);
    }
    // Every rank has decided to exit: nothing maps the job's files any more on purpose.
    remove_shm_files(Path::new(SHM_DIR), job_id)?;
    match fs::remove_dir_all(&root) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(true),
        Err(source) => Err(cleanup_err(root, source)),
    }
}

/// Removes the resources of abandoned jobs under `runtime_dir`: every job directory older than
/// `grace` whose iceoryx2 nodes are all dead or gone (crashed coordinators, killed test runs).
/// Returns the ids of the jobs it removed. A job that cannot be removed is skipped with a
/// `tracing` warning, since leftovers of another job must not stop this one from starting.
///
/// [`IceoryxCollective::connect`](super::IceoryxCollective::connect) runs this on rank 0 with
/// [`STALE_JOB_GRACE`].
///
/// # Errors
/// [`CollectiveError::Cleanup`] if `runtime_dir` exists but cannot be listed.
pub fn cleanup_stale_jobs(
    runtime_dir: &Path,
    grace: Duration,
) -> Result<Vec<String>, CollectiveError> {
    let entries = match fs::read_dir(runtime_dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(CollectiveError::Cleanup {
                job_id: "*".to_string(),
                path: runtime_dir.to_path_buf(),
                source,
            });
        }
    };
    let mut names: Vec<String> = entries
        .filter_map(Result::ok)
        .filter(|e| e.file_type().map(|t| t.is_dir()).unwrap_or(false))
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|name| validate_job_id(name).is_ok())
        .collect();
    names.sort();

    let mut removed = Vec::new();
    for job_id in names {
        let root = job_root_dir(runtime_dir, &job_id);
        if youngest_age(&root) < grace {
            continue;
        }
        let Ok(config) = job_config(runtime_dir, &job_id) else {
            continue;
        };
        if NodeCensus::take(&config).any_not_dead() {
            continue;
        }
        match cleanup_job_in(runtime_dir, &job_id) {
            Ok(_) => removed.push(job_id),
            Err(err) => {
                tracing::warn!(job_id, %err, "could not remove the resources of a stale job")
            }
        }
    }
    Ok(removed)
}

/// The nodes found under one job's config.
struct NodeCensus {
    /// Names of live nodes.
    alive: Vec<String>,
    /// Nodes in a state that cannot be judged (no permission, half-created).
    unknown: usize,
    /// Dead nodes whose resources were removed.
    dead_cleaned: usize,
}

impl NodeCensus {
    /// Lists the job's nodes and removes the stale resources of dead ones.
    fn take(config: &Config) -> Self {
        let mut census = NodeCensus {
            alive: Vec::new(),
            unknown: 0,
            dead_cleaned: 0,
        };
        let node_dir = config.global.node_dir();
        let node_dir_exists =
            std::str::from_utf8(node_dir.as_bytes()).is_ok_and(|dir| Path::new(dir).is_dir());
        if !node_dir_exists {
            return census;
        }
        let listed = Node::<ipc::Service>::list(config, |state| {
            match state {
                NodeState::Alive(view) => census.alive.push(
                    view.details()
                        .as_ref()
                        .map(|d| d.name().as_str().to_string())
                        .unwrap_or_else(|| view.id().to_string()),
                ),
                NodeState::Dead(view) => {
                    if view.try_remove_stale_resources().is_ok() {
                        census.dead_cleaned += 1;
                    }
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => census.unknown += 1,
            }
            CallbackProgression::Continue
        });
        if listed.is_err() {
            census.unknown += 1;
        }
        census
    }

    fn any_not_dead(&self) -> bool {
        !self.alive.is_empty() || self.unknown > 0
    }
}

/// Time since the most recent modification of a job directory or its node/service
/// subdirectories (zero when unknown, so an unreadable directory is never called stale).
fn youngest_age(root: &Path) -> Duration {
    let now = SystemTime::now();
    [
        root.to_path_buf(),
        root.join("nodes"),
        root.join("services"),
    ]
    .iter()
    .filter_map(|p| fs::metadata(p).ok())
    .map(|m| {
        m.modified()
            .ok()
            .and_then(|t| now.duration_since(t).ok())
            .unwrap_or(Duration::ZERO)
    })
    .min()
    .unwrap_or(Duration::ZERO)
}

/// Removes `<shm_dir>/iox2_<job_id>_*`; returns how many files went.
fn remove_shm_files(shm_dir: &Path, job_id: &str) -> Result<usize, CollectiveError> {
    let prefix = shm_prefix(job_id);
    let cleanup_err = |path: PathBuf, source| CollectiveError::Cleanup {
        job_id: job_id.to_string(),
        path,
        source,
    };
    let entries = match fs::read_dir(shm_dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(source) => return Err(cleanup_err(shm_dir.to_path_buf(), source)),
    };
    let mut removed = 0;
    for entry in entries.filter_map(Result::ok) {
        let matches = entry
            .file_name()
            .to_str()
            .is_some_and(|name| name.starts_with(&prefix));
        if !matches {
            continue;
        }
        match fs::remove_file(entry.path()) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(source) => return Err(cleanup_err(entry.path(), source)),
        }
    }
    Ok(removed)
}

/// The names of job `job_id`'s files in `/dev/shm` (`iox2_<job_id>_*`), sorted; for
/// diagnostics (an empty list after [`cleanup_job`] means nothing leaked).
pub fn job_shm_files(job_id: &str) -> Vec<String> {
    let prefix = shm_prefix(job_id);
    let mut names: Vec<String> = fs::read_dir(SHM_DIR)
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|name| name.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_the_job_id() {
        assert_eq!(shm_prefix("job-7"), "iox2_job-7_");
        assert_eq!(node_name("job-7", 2), "job-7-r2");
        assert_eq!(service_name("job-7", "grad", 1), "momad/job-7/grad/1");
    }

    #[test]
    fn the_config_isolates_the_job() {
        let config = job_config(Path::new("/tmp/momad-iox2"), "job-7").unwrap();
        assert_eq!(config.global.prefix.as_bytes(), b"iox2_job-7_");
        assert_eq!(
            config.global.root_path().as_bytes(),
            b"/tmp/momad-iox2/job-7/"
        );
    }

    #[test]
    fn shm_cleanup_removes_only_the_jobs_prefix() {
        let dir = std::env::temp_dir().join(format!("momad-shm-cleanup-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        for name in [
            "iox2_a-1_x.data",
            "iox2_a-1_node.global_mgmt",
            "iox2_a-10_x.data",
            "iox2_b_x",
            "other",
        ] {
            fs::write(dir.join(name), b"x").unwrap();
        }
        assert_eq!(remove_shm_files(&dir, "a-1").unwrap(), 2);
        let mut left: Vec<String> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        left.sort();
        assert_eq!(left, ["iox2_a-10_x.data", "iox2_b_x", "other"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn cleanup_rejects_malformed_job_ids() {
        let err = cleanup_job("../etc").unwrap_err();
        assert!(err.to_string().contains("job_id may contain only"), "{err}");
    }

    #[test]
    fn stale_jobs_without_nodes_are_removed_and_young_ones_kept() {
        let runtime = PathBuf::from(format!("/tmp/momad-stale-{}", std::process::id()));
        fs::create_dir_all(runtime.join("stale-job-a").join("nodes")).unwrap();
        fs::create_dir_all(runtime.join("not_a_job")).unwrap();
        assert_eq!(
            cleanup_stale_jobs(&runtime, Duration::from_secs(3600)).unwrap(),
            Vec::<String>::new()
        );
        assert!(runtime.join("stale-job-a").is_dir());
        assert_eq!(
            cleanup_stale_jobs(&runtime, Duration::ZERO).unwrap(),
            vec!["stale-job-a".to_string()]
        );
        assert!(!runtime.join("stale-job-a").exists());
        assert!(
            runtime.join("not_a_job").is_dir(),
            "directories that are not job ids are left alone"
        );
        fs::remove_dir_all(&runtime).unwrap();
    }
}
