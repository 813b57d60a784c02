//! `momad train --launcher mpi` (feature `mpi`): one agent per host, started by `mpirun -np H`
//! or `srun --ntasks-per-node=1`; each is the coordinator of its host's workers
//! (`docs/multi_host.md`).
//!
//! Before any worker starts the agents agree over MPI, in this order: the resolved config (a
//! hash of it, all-gathered: a host whose config differs is named), the job id (drawn by host
//! 0, broadcast), the run directory (host 0 writes its inputs; every host must then read them:
//! the directory has to be on a file system every host sees under the same path) and the
//! all-reduce length. Each agent then runs one bridge thread per local worker (the leg between
//! hosts on its own duplicate of the agents' communicator, `MPI_THREAD_MULTIPLE`) and
//! supervises its workers exactly as on one host. A failure on any host ends the whole job
//! (`MPI_Abort`, which stops every agent, and each agent's workers with it); a stop by
//! SIGINT/SIGTERM reaches every worker through the all-reduce and ends every host after the
//! same step with its checkpoint.

use std::path::Path;
use std::time::Duration;

use anyhow::anyhow;
use momad_worker::collective::{
    ChunkLayout, JobSpec, MpiInterHost, bridge_job_id, cleanup_job, host_job_id, serve_bridge,
};
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator, CommunicatorCollectives, Root};

use super::CliError;
use super::train::{AgentOutcome, prepare_run};
use crate::config::ResolvedConfig;
use crate::coordinator::{self, HostPlacement, RunLock, TrainError, TrainOptions};
use crate::run_dir::RunDir;

/// A failure every agent knows of: each returns it (no abort needed).
fn usage(e: impl Into<anyhow::Error>) -> CliError {
    CliError::Usage(e.into())
}

/// All-gathers whether each host succeeded at one step of the agreement; an error on every host
/// when any failed, naming the hosts (and on a failing host its own error).
fn agree(
    world: &SimpleCommunicator,
    what: &str,
    local: Result<(), anyhow::Error>,
) -> Result<(), CliError> {
    let ok = u8::from(local.is_ok());
    let mut all = vec![0u8; world.size() as usize];
    world.all_gather_into(&ok, &mut all[..]);
    let failed: Vec<usize> = (0..all.len()).filter(|&h| all[h] == 0).collect();
    match (local, failed.is_empty()) {
        (Ok(()), true) => Ok(()),
        (Err(e), _) => Err(usage(e.context(format!("{what} (host {})", world.rank())))),
        (Ok(()), false) => Err(usage(anyhow!(
            "{what} failed on host(s) {failed:?} (see their output); nothing was started"
        ))),
    }
}

/// Checks that every host resolved the same config (and runs the same build: the hash is of
/// the serialised config).
fn agree_on_config(world: &SimpleCommunicator, resolved: &ResolvedConfig) -> Result<(), CliError> {
    use std::hash::{Hash, Hasher};
    let text = toml::to_string(&resolved.config).map_err(usage)?;
    let mut h = std::collections::hash_map::DefaultHasher::new();
    text.hash(&mut h);
    let mine = h.finish();
    let mut all = vec![0u64; world.size() as usize];
    world.all_gather_into(&mine, &mut all[..]);
    let differing: Vec<usize> = (1..all.len()).filter(|&i| all[i] != all[0]).collect();
    if differing.is_empty() {
        return Ok(());
    }
    Err(usage(anyhow!(
        "the resolved config of host(s) {differing:?} differs from host 0's (hashes {all:016x?}): \
         every host must run the same command with the same config files and --set overrides, \
         and the same momad build"
    )))
}

/// A job id stem all hosts agree on (host 0's pid and clock, broadcast): short enough for the
/// per-host and bridge job ids (`docs/multi_host.md`).
fn agree_on_job(world: &SimpleCommunicator) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut v = (u64::from(std::process::id()) << 32) ^ nanos;
    world.process_at_rank(0).broadcast_into(&mut v);
    format!("m{:010x}", v & 0xff_ffff_ffff)
}

/// What the agents agreed on before any worker starts.
struct Agreed {
    host: usize,
    hosts: usize,
    local_size: usize,
    /// This host's shared-memory job.
    job_id: String,
    /// Length of the all-reduce.
    floats: usize,
    /// The run directory's lock of this host.
    lock: RunLock,
}

/// The agreement of the module docs, in order; an error on every host when any step fails.
fn agree_before_start(
    world: &SimpleCommunicator,
    threading: mpi::Threading,
    resolved: &ResolvedConfig,
    run_dir: &Path,
) -> Result<Agreed, CliError> {
    let (host, hosts) = (world.rank() as usize, world.size() as usize);
    let threads = if threading == mpi::Threading::Multiple {
        Ok(())
    } else {
        Err(anyhow!(
            "this MPI provides {threading:?}; the agents need MPI_THREAD_MULTIPLE"
        ))
    };
    agree(world, "MPI threading", threads)?;
    agree_on_config(world, resolved)?;
    let workers = resolved.config.train.world_size;
    if workers % hosts != 0 {
        return Err(usage(anyhow!(
            "train.world_size = {workers} workers cannot be split over {hosts} hosts: make it a \
             multiple of the host count (each host runs world_size / hosts workers)"
        )));
    }
    let job_id = host_job_id(&agree_on_job(world), host);
    // Host 0 writes the run directory's inputs while the others wait; then every host reads them.
    let lock = RunLock::acquire(&RunDir::for_host(run_dir, host));
    let prepared = match (&lock, host) {
        (Err(e), _) => Err(anyhow!("{e}")),
        (Ok(_), 0) => prepare_run(resolved, run_dir).map(drop),
        (Ok(_), _) => Ok(()),
    };
    agree(world, "preparing the run directory", prepared)?;
    let mut floats = 0;
    let read = momad_worker::process::read_inputs(run_dir)
        .map_err(|e| {
            anyhow!(
                "{e} (the run directory must be on a file system every host sees under the same path)"
            )
        })
        .and_then(|(cfg, anchors)| {
            momad_worker::process::collective_floats(&cfg, anchors.as_ref(), workers)
                .map_err(anyhow::Error::from)
        })
        .map(|n| floats = n);
    agree(world, "reading the run directory", read)?;
    let lock = lock.map_err(|e| usage(anyhow!("{e}")))?;
    tracing::info!(host, hosts, floats, "agent: agreed");
    Ok(Agreed {
        host,
        hosts,
        local_size: workers / hosts,
        job_id,
        floats,
        lock,
    })
}

/// The bridge threads of this host, one per local rank, and their jobs' ids. One host (a
/// singleton `momad train --launcher mpi`) has no leg between hosts and gets none.
fn start_bridges(
    world: &SimpleCommunicator,
    a: &Agreed,
    comm: &momad_worker::config::CommConfig,
) -> (Vec<Bridge>, Vec<String>) {
    if a.hosts <= 1 {
        return (Vec::new(), Vec::new());
    }
    let layout = ChunkLayout::new(a.floats, a.local_size);
    // A bridge waits for its worker's whole step (and for its start), not only for peers.
    let wait = Duration::from_secs_f64(
        comm.startup_timeout_s.max(comm.step_timeout(None)) + comm.collective_timeout_s,
    );
    let mut bridges = Vec::with_capacity(a.local_size);
    let mut jobs = Vec::with_capacity(a.local_size);
    for l in 0..a.local_size {
        let spec = JobSpec {
            timeout: wait,
            connect_timeout: wait,
            ..JobSpec::new(bridge_job_id(&a.job_id, l), 1, 2, layout.chunk(l).len())
        };
        // A collective call: every agent duplicates in the same order.
        let Some(mut leg) = MpiInterHost::for_threads(world.duplicate(), a.host * a.local_size + l)
        else {
            eprintln!(
                "momad: host {}: MPI_THREAD_MULTIPLE is not in effect",
                a.host
            );
            world.abort(1);
        };
        jobs.push(spec.job_id.clone());
        bridges.push(std::thread::spawn(move || {
            serve_bridge(&spec, &mut *leg).map_err(|e| e.to_string())
        }));
    }
    (bridges, jobs)
}

/// A bridge thread: `Ok` once its worker left the job.
type Bridge = std::thread::JoinHandle<Result<(), String>>;

/// Trains as the agent of this host; see the module docs.
///
/// # Errors
/// A disagreement between the hosts (config, run directory), returned on every host, or a stop
/// by signal. Any other failure while training aborts the MPI job instead (after printing it).
pub(crate) fn train_across_hosts(
    resolved: &ResolvedConfig,
    run_dir: &Path,
    resume: bool,
    progress: bool,
    stop_after: Option<u64>,
) -> Result<AgentOutcome, CliError> {
    let (universe, threading) = mpi::initialize_with_threading(mpi::Threading::Multiple)
        .ok_or_else(|| usage(anyhow!("MPI is already initialised")))?;
    let world = universe.world();
    let agreed = agree_before_start(&world, threading, resolved, run_dir)?;
    let (host, hosts) = (agreed.host, agreed.hosts);
    let (bridges, bridge_jobs) = start_bridges(&world, &agreed, &resolved.config.comm);
    let remove_bridge_jobs = || {
        for job in &bridge_jobs {
            let _ = cleanup_job(job);
        }
    };
    let exe = std::env::current_exe().map_err(|e| {
        usage(anyhow!(
            "cannot find the momad binary to start workers: {e}"
        ))
    })?;
    let opts = TrainOptions {
        exe,
        run_dir: run_dir.to_path_buf(),
        resume,
        progress: progress && host == 0,
        stop_after,
        host: Some(HostPlacement {
            host,
            hosts,
            job_id: agreed.job_id.clone(),
        }),
    };
    let outcome = match coordinator::train(resolved, &opts, &agreed.lock) {
        Ok(outcome) => outcome,
        // Every worker of every host stopped after the same step, with its checkpoint.
        Err(e @ TrainError::Interrupted { .. }) => {
            remove_bridge_jobs();
            return Err(CliError::Failed(e.into()));
        }
        Err(e) => {
            eprintln!("momad: host {host} of {hosts}: {e}; aborting the job on every host");
            remove_bridge_jobs();
            world.abort(1);
        }
    };
    for (l, b) in bridges.into_iter().enumerate() {
        if let Ok(Err(e)) | Err(e) = b.join().map_err(|_| "panicked".to_string()) {
            eprintln!("momad: host {host}: bridge of local rank {l}: {e}; aborting the job");
            world.abort(1);
        }
    }
    remove_bridge_jobs();
    let mut hashes = vec![0u64; hosts];
    world.all_gather_into(&outcome.params_hash, &mut hashes[..]);
    if hashes.iter().any(|h| *h != hashes[0]) {
        return Err(CliError::Failed(anyhow!(
            "the hosts finished with different parameter hashes {hashes:016x?}"
        )));
    }
    world.barrier();
    Ok(AgentOutcome { outcome, host })
}
