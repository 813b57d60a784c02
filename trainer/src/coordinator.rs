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

use momad_worker::control::{Command, CoordinatorPort, StepReport, WorkerEvent};
use serde::Serialize;

use crate::config::ResolvedConfig;
use crate::run_dir::RunDir;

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
    /// The run was interrupted by a signal (after the workers checkpointed, when they could).
    #[error("interrupted by {0}; resume with `momad train --resume <run dir>`")]
    Interrupted(&'static str),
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
    Interrupted(&'static str),
}

/// Trains: launches, supervises, restarts, and returns when all steps are done.
///
/// # Errors
/// [`TrainError`]: the first failure that could not be recovered.
pub fn train(resolved: &ResolvedConfig, opts: &TrainOptions) -> Result<TrainOutcome, TrainError> {
    let cfg = &resolved.config;
    let run = RunDir::new(&opts.run_dir);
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
    let mut restarts = 0usize;
    let mut resume = opts.resume;
    loop {
        let attempt = rt.block_on(run_attempt(
            resolved,
            opts,
            &run,
            Mode::Train { resume },
            restarts,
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
            Attempt::Interrupted(sig) => return Err(TrainError::Interrupted(sig)),
            Attempt::Failed(e) => {
                append_line(
                    &run.events(),
                    &serde_json::json!({"event": "failed", "time_s": unix_s(), "error": e.to_string(), "restarts": restarts}),
                );
                if restarts >= cfg.train.max_restarts || matches!(e, TrainError::Setup(_)) {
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
    let run = RunDir::new(&opts.run_dir);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| TrainError::Setup(format!("cannot start the tokio runtime: {e}")))?;
    match rt.block_on(run_attempt(
        resolved,
        opts,
        &run,
        Mode::Eval {
            plan: plan_file.to_path_buf(),
            frames,
        },
        0,
    )) {
        Attempt::Finished(_) => Ok(()),
        Attempt::Failed(e) => Err(e),
        Attempt::Interrupted(sig) => Err(TrainError::Interrupted(sig)),
    }
}

async fn run_attempt(
    resolved: &ResolvedConfig,
    opts: &TrainOptions,
    run: &RunDir,
    mode: Mode,
    restarts: usize,
) -> Attempt {
    let cfg = &resolved.config;
    let world = cfg.train.world_size;
    let job = new_job_id();
    let runtime_dir = Path::new(momad_worker::collective::DEFAULT_RUNTIME_DIR);
    let iox = match momad_worker::collective::job_config(runtime_dir, &job) {
        Ok(c) => c,
        Err(e) => {
            return Attempt::Failed(TrainError::Setup(format!(
                "iceoryx2 config of job {job}: {e}"
            )));
        }
    };
    let port = match CoordinatorPort::create(&iox, &job, world) {
        Ok(p) => p,
        Err(e) => return Attempt::Failed(TrainError::Setup(e.to_string())),
    };
    append_line(
        &run.events(),
        &serde_json::json!({"event": "launch", "time_s": unix_s(), "job": job, "world_size": world, "resume": matches!(mode, Mode::Train { resume: true }), "eval": matches!(mode, Mode::Eval { .. }), "restarts": restarts}),
    );
    let mut children = Vec::with_capacity(world);
    for rank in 0..world {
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
        let mut cmd = tokio::process::Command::new(&opts.exe);
        cmd.arg("worker")
            .arg("--run-dir")
            .arg(run.root())
            .arg("--rank")
            .arg(rank.to_string())
            .arg("--world-size")
            .arg(world.to_string())
            .arg("--job-id")
            .arg(&job)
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
            cmd.env("RAYON_NUM_THREADS", (cores / world).max(1).to_string());
        }
        match &mode {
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
    let result = supervise(cfg, opts, run, &port, &mut children, &mode).await;
    kill_all(&mut children).await;
    drop(port);
    cleanup(&job);
    result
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

#[allow(clippy::too_many_lines)]
async fn supervise(
    cfg: &crate::config::JobConfig,
    opts: &TrainOptions,
    run: &RunDir,
    port: &CoordinatorPort,
    children: &mut [Child],
    mode: &Mode,
) -> Attempt {
    use tokio::signal::unix::{SignalKind, signal};
    let world = children.len();
    let eval_frames = match mode {
        Mode::Eval { frames, .. } => Some(*frames),
        Mode::Train { .. } => None,
    };
    let total = match eval_frames {
        Some(f) => f as u64,
        None => opts
            .stop_after
            .map_or(cfg.train.steps, |s| s.min(cfg.train.steps)),
    };
    let mut frames_done = vec![0usize; world];
    let hb_timeout = Duration::from_secs_f64(cfg.comm.heartbeat_timeout_s);
    let start_timeout = Duration::from_secs_f64(cfg.comm.startup_timeout_s);
    let launched = Instant::now();
    let mut ready = vec![false; world];
    let mut done: Vec<Option<u64>> = vec![None; world];
    let mut last_seen = vec![Instant::now(); world];
    let mut step_of = vec![0u64; world];
    let mut started = false;
    let mut start_step = 0u64;
    let mut skipped = 0u64;
    let mut last_ckpt: Option<PathBuf> = None;
    let mut stop_requested: Option<(&'static str, Instant)> = None;
    let (Ok(mut sigint), Ok(mut sigterm)) = (
        signal(SignalKind::interrupt()),
        signal(SignalKind::terminate()),
    ) else {
        return Attempt::Failed(TrainError::Setup("cannot install signal handlers".into()));
    };
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} step {pos}/{len} [{bar:30}] loss {msg} · {per_sec} · ETA {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        Some(b)
    } else {
        None
    };
    let mut last_line = Instant::now();
    let mut last_step_time = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = sigint.recv() => { let _ = port.send(Command::Stop); stop_requested.get_or_insert(("SIGINT", Instant::now())); }
            _ = sigterm.recv() => { let _ = port.send(Command::Stop); stop_requested.get_or_insert(("SIGTERM", Instant::now())); }
        }
        while let Some(ev) = port.try_recv() {
            match ev {
                WorkerEvent::Ready {
                    rank,
                    start_step: s,
                    ..
                } if rank < world => {
                    ready[rank] = true;
                    last_seen[rank] = Instant::now();
                    start_step = s;
                    step_of[rank] = s;
                }
                WorkerEvent::Heartbeat { rank, step } if rank < world => {
                    last_seen[rank] = Instant::now();
                    step_of[rank] = step_of[rank].max(step);
                }
                WorkerEvent::Step { rank, report } if rank < world => {
                    last_seen[rank] = Instant::now();
                    step_of[rank] = report.step + 1;
                    if rank == 0 {
                        if report.skipped {
                            skipped += 1;
                        }
                        let dt = last_step_time.elapsed().as_secs_f64().max(1e-9);
                        last_step_time = Instant::now();
                        record_step(run, &report, report.samples as f64 / dt);
                        if let Some(b) = &bar {
                            b.set_position(report.step + 1);
                            b.set_message(format!("{:.4}", report.loss));
                        } else if last_line.elapsed() > Duration::from_secs(5)
                            || report.step + 1 == total
                        {
                            last_line = Instant::now();
                            eprintln!(
                                "momad: step {}/{} loss {:.4} lr {:.2e} {:.1} samples/s",
                                report.step + 1,
                                total,
                                report.loss,
                                report.lr,
                                report.samples as f64 / dt
                            );
                        }
                    }
                }
                WorkerEvent::Checkpoint { dir, .. } => last_ckpt = Some(PathBuf::from(dir)),
                WorkerEvent::Progress { rank, done: d, .. } if rank < world => {
                    last_seen[rank] = Instant::now();
                    frames_done[rank] = d;
                    let sum: usize = frames_done.iter().sum();
                    if let Some(b) = &bar {
                        b.set_position(sum as u64);
                    } else if last_line.elapsed() > Duration::from_secs(5) {
                        last_line = Instant::now();
                        eprintln!("momad: evaluated {sum}/{total} frames");
                    }
                }
                WorkerEvent::Failed {
                    rank,
                    step,
                    message,
                } => {
                    if let Some(b) = &bar {
                        b.abandon();
                    }
                    return Attempt::Failed(TrainError::Failed {
                        rank,
                        step: step + 1,
                        message,
                    });
                }
                WorkerEvent::Done {
                    rank,
                    step,
                    params_hash,
                } if rank < world => {
                    done[rank] = Some(params_hash);
                    step_of[rank] = step;
                }
                _ => {}
            }
        }
        if !started && ready.iter().all(|r| *r) {
            if let Err(e) = port.send(Command::Start) {
                return Attempt::Failed(TrainError::Setup(e.to_string()));
            }
            started = true;
            last_step_time = Instant::now();
            if let Some(b) = &bar {
                b.set_position(start_step);
                b.reset_eta();
            }
            for t in last_seen.iter_mut() {
                *t = Instant::now();
            }
        }
        for c in children.iter_mut() {
            if c.exited.is_some() {
                continue;
            }
            if let Ok(Some(status)) = c.proc.try_wait() {
                c.exited = Some(status);
                let finished = done[c.rank].is_some() && status.success();
                let stopping = stop_requested.is_some() && status.success();
                if !finished && !stopping {
                    if let Some(b) = &bar {
                        b.abandon();
                    }
                    // A peer that reported a failure explains this exit better; give it a moment.
                    tokio::time::sleep(Duration::from_millis(300)).await;
                    while let Some(ev) = port.try_recv() {
                        if let WorkerEvent::Failed {
                            rank,
                            step,
                            message,
                        } = ev
                            && rank == c.rank
                        {
                            return Attempt::Failed(TrainError::Failed {
                                rank,
                                step: step + 1,
                                message,
                            });
                        }
                    }
                    let log = run.rank_log(c.rank);
                    return Attempt::Failed(TrainError::Died {
                        rank: c.rank,
                        cause: exit_cause(&status),
                        step: step_of[c.rank] + 1,
                        last_error: last_error_line(&log),
                        log: log.display().to_string(),
                    });
                }
            }
        }
        if children.iter().all(|c| c.exited.is_some()) {
            if let Some((sig, _)) = stop_requested {
                if let Some(b) = &bar {
                    b.abandon();
                }
                return Attempt::Interrupted(sig);
            }
            let hashes: Vec<u64> = done.iter().flatten().copied().collect();
            if let Some(b) = &bar {
                b.finish();
            }
            if eval_frames.is_some() {
                if hashes.len() == world {
                    return Attempt::Finished(TrainOutcome {
                        steps: total,
                        params_hash: 0,
                        restarts: 0,
                        skipped_steps: 0,
                        checkpoint: None,
                    });
                }
                return Attempt::Failed(TrainError::Setup(
                    "an evaluation worker exited without finishing".into(),
                ));
            }
            if hashes.len() == world && hashes.iter().all(|h| *h == hashes[0]) {
                return Attempt::Finished(TrainOutcome {
                    steps: total,
                    params_hash: hashes[0],
                    restarts: 0,
                    skipped_steps: skipped,
                    checkpoint: last_ckpt
                        .or_else(|| momad_worker::checkpoint::latest(run.root()).map(|(_, p)| p)),
                });
            }
            return Attempt::Failed(TrainError::Setup(format!(
                "ranks finished with different parameter hashes: {hashes:x?}"
            )));
        }
        if !started {
            if launched.elapsed() > start_timeout
                && let Some(rank) = ready.iter().position(|r| !r)
            {
                return Attempt::Failed(TrainError::StartTimeout {
                    rank,
                    timeout_s: start_timeout.as_secs_f64(),
                    log: run.rank_log(rank).display().to_string(),
                });
            }
        } else {
            for rank in 0..world {
                if children[rank].exited.is_none()
                    && done[rank].is_none()
                    && last_seen[rank].elapsed() > hb_timeout
                {
                    if let Some(b) = &bar {
                        b.abandon();
                    }
                    return Attempt::Failed(TrainError::Hung {
                        rank,
                        silent_s: last_seen[rank].elapsed().as_secs_f64(),
                        step: step_of[rank] + 1,
                    });
                }
            }
        }
        if let Some((sig, at)) = stop_requested
            && at.elapsed() > Duration::from_secs_f64(cfg.comm.collective_timeout_s + 30.0)
        {
            return Attempt::Interrupted(sig);
        }
    }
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
        time_s: unix_s(),
    };
    append_line(&run.metrics(), &line);
}
