//! The coordinator: launches `world_size` worker processes (re-executing its own binary as
//! `momad worker …`), waits for all of them to be ready, starts them, shows progress and appends
//! `metrics.jsonl`, and supervises them: a worker that dies, hangs or fails stops the job with a
//! message naming the rank, the cause and the step; with `train.max_restarts > 0` all workers are
//! restarted from the last checkpoint. Every launch is its own iceoryx2 job (fresh job id), and its
//! shared-memory files are removed when it ends, whatever happened.

use std::collections::BTreeMap;
use std::io::Write;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use momad_worker::control::{Command, CoordinatorPort, StepReport};
use serde::Serialize;

use crate::config::ResolvedConfig;
use crate::run_dir::RunDir;

mod supervisor;
use supervisor::{StopRequest, Supervisor};

/// Why a training run stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A worker process exited without finishing.
    #[error(
        "rank {rank} died ({cause}) at step {step}{}",
        last_error.as_deref().map(|e| format!("; its log {log} ends with the error: {e}")).unwrap_or_else(|| format!("; see {log}"))
    )]
    Died {
        /// Rank.
        rank: usize,
        /// `signal 9` or `exit code 101`.
        cause: String,
        /// Step it was in (1-based).
        step: u64,
        /// Its log file.
        log: String,
        /// The last error line of its log, if any.
        last_error: Option<String>,
    },
    /// A worker stopped sending heartbeats (stopped, hung, or too slow to start).
    #[error(
        "rank {rank} stopped responding: no heartbeat for {silent_s:.1} s at step {step} (is it stopped or hung?)"
    )]
    Hung {
        /// Rank.
        rank: usize,
        /// Seconds of silence.
        silent_s: f64,
        /// Step it was in (1-based).
        step: u64,
    },
    /// A worker reported a failure.
    #[error("rank {rank} failed at step {step}: {message}")]
    Failed {
        /// Rank.
        rank: usize,
        /// Step (1-based).
        step: u64,
        /// Its message.
        message: String,
    },
    /// Workers did not become ready in time.
    #[error("rank {rank} did not become ready within {timeout_s:.0} s (see {log})")]
    StartTimeout {
        /// The first missing rank.
        rank: usize,
        /// The timeout.
        timeout_s: f64,
        /// Its log file.
        log: String,
    },
    /// The run was interrupted by a signal; the workers agreed on a step and checkpointed it
    /// (exit code 130 for SIGINT, 143 for SIGTERM).
    #[error(
        "interrupted by {signal}{}; resume with `momad train --resume {}`",
        checkpoint.as_ref().map(|c| format!(": checkpoint {} written", c.display())).unwrap_or_else(|| " before a checkpoint of this launch was written".into()),
        run_dir.display()
    )]
    Interrupted {
        /// `SIGINT` or `SIGTERM`.
        signal: &'static str,
        /// The checkpoint the stop wrote (`None` when stopped before the first step).
        checkpoint: Option<PathBuf>,
        /// The run directory.
        run_dir: PathBuf,
    },
    /// No step finished within the step watchdog's limit (`comm.step_timeout_s`).
    #[error(
        "no step finished for {timeout_s:.0} s (comm.step_timeout_s): {}",
        ranks.iter().map(|(rank, step, phase, log)| format!("rank {rank} is {phase} in step {step} (see {log})")).collect::<Vec<_>>().join("; ")
    )]
    StepTimeout {
        /// The limit.
        timeout_s: f64,
        /// `(rank, 1-based step, phase, log)` of the ranks that are not waiting for a peer (every
        /// rank when all are waiting).
        ranks: Vec<(usize, u64, &'static str, String)>,
    },
    /// Another coordinator trains in this run directory.
    #[error(
        "run directory {dir} is in use by another `momad train` (pid {pid}); wait for it to end or use another --run-dir"
    )]
    Locked {
        /// The run directory.
        dir: PathBuf,
        /// The pid written in its lock file (`?` when unreadable).
        pid: String,
    },
    /// Setup failed (run directory, processes, control plane).
    #[error("{0}")]
    Setup(String),
}

/// The message of the last `ERROR` line of a worker log, if any.
fn last_error_line(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines().rev().find_map(|l| {
        let (_, rest) = l.split_once(" ERROR ")?;
        let msg = rest.split_once(": ").map_or(rest, |(_, m)| m);
        Some(msg.trim().to_string())
    })
}

/// How to run.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The `momad` binary to re-execute for workers.
    pub exe: PathBuf,
    /// Run directory.
    pub run_dir: PathBuf,
    /// Continue from the newest checkpoint of the run directory.
    pub resume: bool,
    /// Show a progress bar (otherwise a line every few seconds).
    pub progress: bool,
    /// Stop with a checkpoint after this many steps (the schedule still spans `train.steps`).
    pub stop_after: Option<u64>,
    /// This coordinator's place in a job of several hosts (`momad train --launcher mpi`);
    /// `None` on one host.
    pub host: Option<HostPlacement>,
}

/// The workers of one host in a job of several: host `host` of `hosts` starts the
/// `world_size / hosts` consecutive global ranks from `host · world_size / hosts` in its own
/// shared-memory job `job_id` (agreed between the hosts before any worker starts).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostPlacement {
    /// This host, `0..hosts`.
    pub host: usize,
    /// Hosts of the job.
    pub hosts: usize,
    /// The iceoryx2 job id of this host's workers.
    pub job_id: String,
}

/// What a finished run reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainOutcome {
    /// Steps completed.
    pub steps: u64,
    /// Hash of the final parameters (identical on every rank).
    pub params_hash: u64,
    /// Restarts after failures.
    pub restarts: usize,
    /// Steps skipped because of non-finite values.
    pub skipped_steps: u64,
    /// The last checkpoint.
    pub checkpoint: Option<PathBuf>,
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Serialize)]
struct MetricsLine<'a> {
    step: u64,
    loss: Option<f64>,
    lr: f64,
    grad_norm: Option<f64>,
    skipped: bool,
    samples: usize,
    samples_per_s: f64,
    #[serde(flatten)]
    terms: BTreeMap<&'a str, Option<f64>>,
    step_ms: f64,
    data_wait_ms: f64,
    forward_ms: f64,
    backward_ms: f64,
    allreduce_ms: f64,
    optim_ms: f64,
    host_copy_ms: f64,
    time_s: f64,
}

fn append_line(path: &Path, value: &impl Serialize) {
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        && let Ok(s) = serde_json::to_string(value)
    {
        let _ = writeln!(f, "{s}");
    }
}

fn unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// A job id unique on this host: short, iceoryx2-safe.
fn new_job_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!(
        "j{:x}{:x}",
        std::process::id(),
        (nanos as u64) & 0xffff_ffff
    )
}

/// What the launched workers do.
#[derive(Debug, Clone)]
enum Mode {
    /// Train (optionally resuming).
    Train { resume: bool },
    /// Predict the frames of an evaluation plan (`frames` in total over all ranks).
    Eval { plan: PathBuf, frames: usize },
}

struct Child {
    rank: usize,
    proc: tokio::process::Child,
    exited: Option<std::process::ExitStatus>,
}

enum Attempt {
    Finished(TrainOutcome),
    Failed(TrainError),
    /// Stopped on a signal; `failure` when a worker failed during the stop (never restarted).
    Interrupted {
        signal: &'static str,
        checkpoint: Option<PathBuf>,
        failure: Option<TrainError>,
    },
}

impl TrainError {
    fn interrupted(
        signal: &'static str,
        checkpoint: Option<PathBuf>,
        failure: Option<TrainError>,
        run: &RunDir,
    ) -> Self {
        match failure {
            Some(e) => e,
            None => TrainError::Interrupted {
                signal,
                checkpoint,
                run_dir: run.root().to_path_buf(),
            },
        }
    }

    /// The exit code of a run that ended with this error: 130 / 143 for SIGINT / SIGTERM (the
    /// shell's convention), else 1.
    pub fn exit_code(&self) -> u8 {
        match self {
            TrainError::Interrupted {
                signal: "SIGINT", ..
            } => 130,
            TrainError::Interrupted { .. } => 143,
            _ => 1,
        }
    }
}

/// The exclusive lock of a run directory (`RUN_DIR/.lock`, or one per host of a multi-host
/// job: [`RunDir::lock_file`]; holding the owner's pid), released
/// by the kernel when the coordinator exits, however it exits.
pub struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    /// Takes the lock of `run` (creating the directory) or fails naming the pid that holds it.
    /// Take it before writing anything into the run directory.
    ///
    /// # Errors
    /// [`TrainError::Locked`], or [`TrainError::Setup`] when the lock file cannot be opened.
    pub fn acquire(run: &RunDir) -> Result<Self, TrainError> {
        std::fs::create_dir_all(run.root()).map_err(|e| {
            TrainError::Setup(format!(
                "cannot create run directory {}: {e}",
                run.root().display()
            ))
        })?;
        let path = run.lock_file();
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&path)
            .map_err(|e| TrainError::Setup(format!("cannot open {}: {e}", path.display())))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let pid = std::fs::read_to_string(&path)
                    .ok()
                    .map(|s| s.trim().to_string())
                    .filter(|s| !s.is_empty())
                    .unwrap_or_else(|| "?".into());
                return Err(TrainError::Locked {
                    dir: run.root().to_path_buf(),
                    pid,
                });
            }
            Err(std::fs::TryLockError::Error(e)) => {
                return Err(TrainError::Setup(format!(
                    "cannot lock {}: {e}",
                    path.display()
                )));
            }
        }
        use std::io::{Seek, SeekFrom};
        let written = file
            .set_len(0)
            .and_then(|()| file.seek(SeekFrom::Start(0)))
            .and_then(|_| writeln!(file, "{}", std::process::id()));
        written.map_err(|e| TrainError::Setup(format!("cannot write {}: {e}", path.display())))?;
        Ok(Self { _file: file })
    }
}

/// SIGINT and SIGTERM, caught from the moment a run's runtime exists until it returns (also
/// between restarts), so a stop is never the signal's default action once workers may run.
struct StopSignals {
    int: tokio::signal::unix::Signal,
    term: tokio::signal::unix::Signal,
}

impl StopSignals {
    fn install(rt: &tokio::runtime::Runtime) -> Result<Self, TrainError> {
        use tokio::signal::unix::{SignalKind, signal};
        let _enter = rt.enter();
        let err =
            |e: std::io::Error| TrainError::Setup(format!("cannot install signal handlers: {e}"));
        Ok(Self {
            int: signal(SignalKind::interrupt()).map_err(err)?,
            term: signal(SignalKind::terminate()).map_err(err)?,
        })
    }
}

/// Trains: launches, supervises, restarts, and returns when all steps are done.
///
/// # Errors
/// [`TrainError`]: the first failure that could not be recovered.
pub fn train(
    resolved: &ResolvedConfig,
    opts: &TrainOptions,
    _lock: &RunLock,
) -> Result<TrainOutcome, TrainError> {
    let cfg = &resolved.config;
    probe_devices(&cfg.train)?;
    let run = RunDir::for_host(&opts.run_dir, opts.host.as_ref().map_or(0, |h| h.host));
    // Across hosts a failure ends the job (the agents abort it); restarting every host from one
    // checkpoint is not built.
    let max_restarts = if opts.host.is_some() {
        0
    } else {
        cfg.train.max_restarts
    };
    run.create().map_err(|e| {
        TrainError::Setup(format!(
            "cannot create run directory {}: {e}",
            run.root().display()
        ))
    })?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| TrainError::Setup(format!("cannot start the tokio runtime: {e}")))?;
    let mut signals = StopSignals::install(&rt)?;
    let mut restarts = 0usize;
    let mut resume = opts.resume;
    loop {
        let attempt = rt.block_on(run_attempt(
            resolved,
            opts,
            &run,
            Mode::Train { resume },
            restarts,
            &mut signals,
        ));
        match attempt {
            Attempt::Finished(mut out) => {
                out.restarts = restarts;
                append_line(
                    &run.events(),
                    &serde_json::json!({"event": "finished", "time_s": unix_s(), "outcome": &out}),
                );
                return Ok(out);
            }
            Attempt::Interrupted {
                signal,
                checkpoint,
                failure,
            } => {
                // A stop the user asked for is never restarted, even if a worker failed in it.
                let e = TrainError::interrupted(signal, checkpoint, failure, &run);
                append_line(
                    &run.events(),
                    &serde_json::json!({"event": "interrupted", "time_s": unix_s(), "signal": signal, "error": e.to_string()}),
                );
                return Err(e);
            }
            Attempt::Failed(e) => {
                append_line(
                    &run.events(),
                    &serde_json::json!({"event": "failed", "time_s": unix_s(), "error": e.to_string(), "restarts": restarts}),
                );
                if restarts >= max_restarts || matches!(e, TrainError::Setup(_)) {
                    return Err(e);
                }
                restarts += 1;
                let from = momad_worker::checkpoint::latest(run.root())
                    .map(|(s, _)| format!("the checkpoint of step {s}"))
                    .unwrap_or_else(|| "scratch (no checkpoint yet)".into());
                eprintln!(
                    "momad: {e}; restarting all workers from {from} (restart {restarts} of {})",
                    cfg.train.max_restarts
                );
                append_line(
                    &run.events(),
                    &serde_json::json!({"event": "restart", "time_s": unix_s(), "from": from, "restart": restarts}),
                );
                resume = true;
            }
        }
    }
}

/// Runs evaluation workers over `plan_file` (written by the caller) and waits for them.
///
/// # Errors
/// [`TrainError`]: a worker that died, hung or failed, naming the rank.
pub fn run_eval_workers(
    resolved: &ResolvedConfig,
    opts: &TrainOptions,
    plan_file: &Path,
    frames: usize,
) -> Result<(), TrainError> {
    probe_devices(&resolved.config.train)?;
    let run = RunDir::new(&opts.run_dir);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| TrainError::Setup(format!("cannot start the tokio runtime: {e}")))?;
    let mut signals = StopSignals::install(&rt)?;
    match rt.block_on(run_attempt(
        resolved,
        opts,
        &run,
        Mode::Eval {
            plan: plan_file.to_path_buf(),
            frames,
        },
        0,
        &mut signals,
    )) {
        Attempt::Finished(_) => Ok(()),
        Attempt::Failed(e) => Err(e),
        Attempt::Interrupted {
            signal,
            checkpoint,
            failure,
        } => Err(TrainError::interrupted(signal, checkpoint, failure, &run)),
    }
}

/// Checks, before any worker starts, that every rank's device exists and computes
/// ([`momad_worker::backend_device::DeviceChoice::probe`]); flex always does.
fn probe_devices(train: &momad_worker::config::TrainConfig) -> Result<(), TrainError> {
    let device = train.device;
    if device == momad_worker::backend_device::DeviceChoice::Flex {
        return Ok(());
    }
    let mut seen = std::collections::BTreeSet::new();
    for rank in 0..train.world_size {
        if seen.insert(device.gpu_index(rank, &train.gpus)) {
            device
                .probe(rank, &train.gpus)
                .map_err(|e| TrainError::Setup(e.to_string()))?;
        }
    }
    Ok(())
}

/// The coordinator's side of a new job: the private runtime directory, the job's iceoryx2
/// config and the coordinator's port.
fn open_job(job: &str, world: usize) -> Result<CoordinatorPort, TrainError> {
    let runtime_dir = momad_worker::collective::default_runtime_dir();
    momad_worker::collective::ensure_private_runtime_dir(&runtime_dir)
        .map_err(|e| TrainError::Setup(e.to_string()))?;
    let iox = momad_worker::collective::job_config(&runtime_dir, job)
        .map_err(|e| TrainError::Setup(format!("iceoryx2 config of job {job}: {e}")))?;
    CoordinatorPort::create(&iox, job, world).map_err(|e| TrainError::Setup(e.to_string()))
}

/// The command that starts worker `rank` of `job` (its stderr appended to `log`).
fn worker_command(
    opts: &TrainOptions,
    run: &RunDir,
    rank: usize,
    world: usize,
    job: &str,
    mode: &Mode,
    log: std::fs::File,
) -> tokio::process::Command {
    let mut cmd = tokio::process::Command::new(&opts.exe);
    cmd.arg("worker")
        .arg("--run-dir")
        .arg(run.root())
        .arg("--rank")
        .arg(rank.to_string())
        .arg("--world-size")
        .arg(world.to_string())
        .arg("--job-id")
        .arg(job)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(log))
        .kill_on_drop(true)
        .process_group(0);
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // Workers share the machine's cores; more compute threads than cores only slows them.
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        let local = opts.host.as_ref().map_or(world, |h| world / h.hosts);
        cmd.env("RAYON_NUM_THREADS", (cores / local).max(1).to_string());
    }
    if let Some(h) = &opts.host {
        cmd.arg("--hosts")
            .arg(h.hosts.to_string())
            .arg("--host")
            .arg(h.host.to_string());
    }
    match mode {
        Mode::Train { resume } => {
            if *resume {
                cmd.arg("--resume");
            }
            if let Some(n) = opts.stop_after {
                cmd.arg("--stop-after").arg(n.to_string());
            }
        }
        Mode::Eval { plan, .. } => {
            cmd.arg("--eval").arg(plan);
        }
    }
    if std::env::var_os("MOMAD_LOG").is_none() {
        cmd.env("MOMAD_LOG", "info");
    }
    set_parent_death_signal(&mut cmd);
    cmd
}

async fn run_attempt(
    resolved: &ResolvedConfig,
    opts: &TrainOptions,
    run: &RunDir,
    mode: Mode,
    restarts: usize,
    signals: &mut StopSignals,
) -> Attempt {
    let cfg = &resolved.config;
    let world = cfg.train.world_size;
    let (job, first, local) = match &opts.host {
        Some(h) => {
            let local = world / h.hosts;
            (h.job_id.clone(), h.host * local, local)
        }
        None => (new_job_id(), 0, world),
    };
    let port = match open_job(&job, local) {
        Ok(p) => p,
        Err(e) => return Attempt::Failed(e),
    };
    append_line(
        &run.events(),
        &serde_json::json!({"event": "launch", "time_s": unix_s(), "job": job, "world_size": world, "resume": matches!(mode, Mode::Train { resume: true }), "eval": matches!(mode, Mode::Eval { .. }), "restarts": restarts}),
    );
    let mut children = Vec::with_capacity(local);
    for rank in first..first + local {
        let log = match std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(run.rank_log(rank))
        {
            Ok(f) => f,
            Err(e) => {
                return Attempt::Failed(TrainError::Setup(format!(
                    "cannot open {}: {e}",
                    run.rank_log(rank).display()
                )));
            }
        };
        let mut cmd = worker_command(opts, run, rank, world, &job, &mode, log);
        match cmd.spawn() {
            Ok(proc) => children.push(Child {
                rank,
                proc,
                exited: None,
            }),
            Err(e) => {
                kill_all(&mut children).await;
                drop(port);
                cleanup(&job);
                return Attempt::Failed(TrainError::Setup(format!(
                    "cannot start worker {rank} ({}): {e}",
                    opts.exe.display()
                )));
            }
        }
    }
    let pids: Vec<Option<u32>> = children.iter().map(|c| c.proc.id()).collect();
    append_line(
        &run.events(),
        &serde_json::json!({"event": "spawned", "time_s": unix_s(), "job": job, "pids": pids}),
    );
    let mut stop_requested = None;
    let result = supervise(
        cfg,
        opts,
        run,
        &port,
        &mut children,
        &mode,
        &mut stop_requested,
        signals,
    )
    .await;
    // A failure while stopping on the user's request is reported, but never restarted.
    let result = match (stop_requested, result) {
        (Some((signal, _)), Attempt::Failed(e)) => Attempt::Interrupted {
            signal,
            checkpoint: None,
            failure: Some(e),
        },
        (_, r) => r,
    };
    kill_all(&mut children).await;
    drop(port);
    cleanup(&job);
    result
}

/// Makes the kernel send SIGTERM to the worker when the coordinator dies (Linux
/// `PR_SET_PDEATHSIG`; the worker's heartbeat thread then leaves the job and exits at once). The
/// signal follows the thread that spawned the child: the coordinator spawns from the thread that
/// runs the whole supervision (a current-thread runtime), which lives as long as the job. A
/// coordinator already gone when the child starts makes the spawn fail. Elsewhere the workers'
/// parent-pid poll is the only check.
fn set_parent_death_signal(cmd: &mut tokio::process::Command) {
    #[cfg(target_os = "linux")]
    {
        let coordinator = std::process::id();
        // SAFETY: the closure runs between fork and exec and only calls async-signal-safe
        // functions (prctl, getppid), allocating nothing.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() as u32 != coordinator {
                    return Err(std::io::Error::other("the coordinator exited"));
                }
                Ok(())
            });
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = cmd;
}

async fn kill_all(children: &mut [Child]) {
    for c in children.iter_mut() {
        if c.exited.is_none() {
            let _ = c.proc.start_kill();
        }
    }
    for c in children.iter_mut() {
        if c.exited.is_none() {
            let _ = tokio::time::timeout(Duration::from_secs(10), c.proc.wait()).await;
        }
    }
}

fn cleanup(job: &str) {
    if let Err(e) = momad_worker::collective::cleanup_job(job) {
        tracing::warn!(job, error = %e, "could not remove the job's iceoryx2 resources");
    }
}

fn exit_cause(status: &std::process::ExitStatus) -> String {
    match (status.signal(), status.code()) {
        (Some(sig), _) => format!("signal {sig}"),
        (None, Some(code)) => format!("exit code {code}"),
        _ => "unknown exit".into(),
    }
}

/// Watches one launch's workers until it ends: each tick takes the signals and worker events,
/// then runs the [`Supervisor`]'s checks in order.
#[allow(clippy::too_many_arguments)]
async fn supervise(
    cfg: &crate::config::JobConfig,
    opts: &TrainOptions,
    run: &RunDir,
    port: &CoordinatorPort,
    children: &mut [Child],
    mode: &Mode,
    stop_requested: &mut StopRequest,
    signals: &mut StopSignals,
) -> Attempt {
    let first = children.first().map_or(0, |c| c.rank);
    let mut s = Supervisor::new(cfg, opts, run, port, (first, children.len()), mode);
    let eval = s.eval_frames.is_some();
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = signals.int.recv() => request_stop(port, stop_requested, "SIGINT", s.bar.as_ref(), eval),
            _ = signals.term.recv() => request_stop(port, stop_requested, "SIGTERM", s.bar.as_ref(), eval),
        }
        if let (true, Some((signal, _))) = (eval, *stop_requested) {
            // Evaluation has nothing to save: stop its workers now.
            return Attempt::Interrupted {
                signal,
                checkpoint: None,
                failure: Some(TrainError::Setup(format!(
                    "evaluation interrupted by {signal}; its results were not written"
                ))),
            };
        }
        while let Some(ev) = port.try_recv() {
            if let Some(end) = s.on_event(ev) {
                return end;
            }
        }
        let end = match s.start_when_ready(*stop_requested) {
            Some(end) => Some(end),
            None => s.check_children(children, *stop_requested).await,
        };
        if let Some(end) = end
            .or_else(|| s.outcome_when_all_exited(children, *stop_requested))
            .or_else(|| s.check_health(children))
            .or_else(|| s.check_stop_deadline(*stop_requested))
        {
            return end;
        }
    }
}

/// Forwards a stop request to the workers (once; they agree on the step in the all-reduce).
fn request_stop(
    port: &CoordinatorPort,
    stop_requested: &mut StopRequest,
    signal: &'static str,
    bar: Option<&indicatif::ProgressBar>,
    eval: bool,
) {
    if stop_requested.is_some() {
        return;
    }
    *stop_requested = Some((signal, Instant::now()));
    let msg = if eval {
        format!("momad: {signal}: stopping the evaluation")
    } else {
        format!("momad: {signal}: stopping after the current step with a checkpoint")
    };
    match bar {
        Some(b) => b.suspend(|| eprintln!("{msg}")),
        None => eprintln!("{msg}"),
    }
    if let Err(e) = port.send(Command::Stop) {
        eprintln!("momad: cannot send the stop command: {e}");
    }
}

/// Median of the recent step times (s), `None` before the first.
fn median_s(times: &std::collections::VecDeque<f64>) -> Option<f64> {
    if times.is_empty() {
        return None;
    }
    let mut v: Vec<f64> = times.iter().copied().collect();
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

fn record_step(run: &RunDir, r: &StepReport, samples_per_s: f64) {
    let line = MetricsLine {
        step: r.step + 1,
        loss: r.loss.is_finite().then_some(r.loss),
        lr: r.lr,
        grad_norm: r.grad_norm.is_finite().then_some(r.grad_norm),
        skipped: r.skipped,
        samples: r.samples,
        samples_per_s,
        terms: r
            .terms
            .iter()
            .map(|(k, v)| (k.as_str(), v.is_finite().then_some(*v)))
            .collect(),
        step_ms: r.timings.step_ms,
        data_wait_ms: r.timings.data_wait_ms,
        forward_ms: r.timings.forward_ms,
        backward_ms: r.timings.backward_ms,
        allreduce_ms: r.timings.allreduce_ms,
        optim_ms: r.timings.optim_ms,
        host_copy_ms: r.timings.host_copy_ms,
        time_s: unix_s(),
    };
    append_line(&run.metrics(), &line);
}
