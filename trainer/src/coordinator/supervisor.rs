//! [`Supervisor`]: what the coordinator knows about the workers of one launch, and the checks it
//! runs every tick: events in ([`Supervisor::on_event`]), the start command, exited children,
//! completion, health (step and heartbeat timeouts) and the stop deadline.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use momad_worker::control::{Command, CoordinatorPort, Phase, StepReport, WorkerEvent};

use super::{
    Attempt, Child, Mode, TrainError, TrainOptions, TrainOutcome, append_line, exit_cause,
    last_error_line, median_s, record_step, unix_s,
};
use crate::config::JobConfig;
use crate::run_dir::RunDir;

/// A pending stop request: the signal and when it came.
pub(super) type StopRequest = Option<(&'static str, Instant)>;

/// The state of one launch's workers as the coordinator sees it.
pub(super) struct Supervisor<'a> {
    cfg: &'a JobConfig,
    run: &'a RunDir,
    port: &'a CoordinatorPort,
    /// Workers of this launch (this host's).
    world: usize,
    /// Global rank of the first of them (0 on one host): events name global ranks.
    first: usize,
    /// Whether other hosts take part (`momad train --launcher mpi`).
    multi_host: bool,
    /// Frames to evaluate over all ranks; `None` in training.
    pub(super) eval_frames: Option<usize>,
    /// Steps (training) or frames (evaluation) of this launch.
    total: u64,
    hb_timeout: Duration,
    start_timeout: Duration,
    launched: Instant,
    ready: Vec<bool>,
    /// Final parameter hash of each rank that finished.
    done: Vec<Option<u64>>,
    last_seen: Vec<Instant>,
    step_of: Vec<u64>,
    phase_of: Vec<Phase>,
    frames_done: Vec<usize>,
    started: bool,
    start_step: u64,
    skipped: u64,
    last_ckpt: Option<PathBuf>,
    last_progress: Instant,
    /// Recent step times of rank 0 (s), for the step timeout.
    step_times: VecDeque<f64>,
    /// The progress bar (with `opts.progress`).
    pub(super) bar: Option<indicatif::ProgressBar>,
    last_line: Instant,
    last_step_time: Instant,
}

impl<'a> Supervisor<'a> {
    /// A supervisor for `world` freshly launched workers, global ranks `first..first + world`.
    pub(super) fn new(
        cfg: &'a JobConfig,
        opts: &TrainOptions,
        run: &'a RunDir,
        port: &'a CoordinatorPort,
        (first, world): (usize, usize),
        mode: &Mode,
    ) -> Self {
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
        let bar = opts.progress.then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} step {pos}/{len} [{bar:30}] loss {msg} · {per_sec} · ETA {eta}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            b
        });
        Self {
            cfg,
            run,
            port,
            world,
            first,
            multi_host: opts.host.as_ref().is_some_and(|h| h.hosts > 1),
            eval_frames,
            total,
            hb_timeout: Duration::from_secs_f64(cfg.comm.heartbeat_timeout_s),
            start_timeout: Duration::from_secs_f64(cfg.comm.startup_timeout_s),
            launched: Instant::now(),
            ready: vec![false; world],
            done: vec![None; world],
            last_seen: vec![Instant::now(); world],
            step_of: vec![0; world],
            phase_of: vec![Phase::Compute; world],
            frames_done: vec![0; world],
            started: false,
            start_step: 0,
            skipped: 0,
            last_ckpt: None,
            last_progress: Instant::now(),
            step_times: VecDeque::new(),
            bar,
            last_line: Instant::now(),
            last_step_time: Instant::now(),
        }
    }

    fn abandon_bar(&self) {
        if let Some(b) = &self.bar {
            b.abandon();
        }
    }

    /// The index of global rank `rank` among this launch's workers (`world` or more when it is
    /// not one of them).
    fn local(&self, rank: usize) -> usize {
        rank.checked_sub(self.first).unwrap_or(usize::MAX)
    }

    /// Takes in one worker event; `Some` ends the launch (a worker reported a failure).
    pub(super) fn on_event(&mut self, ev: WorkerEvent) -> Option<Attempt> {
        let world = self.world;
        match ev {
            WorkerEvent::Ready {
                rank,
                start_step: s,
                ..
            } if self.local(rank) < world => {
                let i = self.local(rank);
                self.ready[i] = true;
                self.last_seen[i] = Instant::now();
                self.start_step = s;
                self.step_of[i] = s;
            }
            WorkerEvent::Heartbeat { rank, step, phase } if self.local(rank) < world => {
                let i = self.local(rank);
                self.last_seen[i] = Instant::now();
                self.step_of[i] = self.step_of[i].max(step);
                self.phase_of[i] = phase;
            }
            WorkerEvent::Warning { rank, message } => {
                if let Some(b) = &self.bar {
                    b.suspend(|| eprintln!("momad: warning (rank {rank}): {message}"));
                } else {
                    eprintln!("momad: warning (rank {rank}): {message}");
                }
                append_line(
                    &self.run.events(),
                    &serde_json::json!({"event": "warning", "time_s": unix_s(), "rank": rank, "message": message}),
                );
            }
            WorkerEvent::Step { rank, report } if self.local(rank) < world => {
                let i = self.local(rank);
                self.last_seen[i] = Instant::now();
                self.step_of[i] = report.step + 1;
                self.last_progress = Instant::now();
                if i == 0 {
                    self.on_first_rank_step(&report, rank == 0);
                }
            }
            WorkerEvent::Checkpoint { dir, .. } => {
                self.last_ckpt = Some(PathBuf::from(dir));
                self.last_progress = Instant::now();
            }
            WorkerEvent::Progress { rank, done: d, .. } if self.local(rank) < world => {
                let i = self.local(rank);
                self.last_seen[i] = Instant::now();
                self.frames_done[i] = d;
                let sum: usize = self.frames_done.iter().sum();
                if let Some(b) = &self.bar {
                    b.set_position(sum as u64);
                } else if self.last_line.elapsed() > Duration::from_secs(5) {
                    self.last_line = Instant::now();
                    eprintln!("momad: evaluated {sum}/{} frames", self.total);
                }
            }
            WorkerEvent::Failed {
                rank,
                step,
                message,
            } => {
                self.abandon_bar();
                return Some(Attempt::Failed(TrainError::Failed {
                    rank,
                    step: step + 1,
                    message,
                }));
            }
            WorkerEvent::Done {
                rank,
                step,
                params_hash,
            } if self.local(rank) < world => {
                let i = self.local(rank);
                self.done[i] = Some(params_hash);
                self.step_of[i] = step;
            }
            _ => {}
        }
        None
    }

    /// The step of this launch's first rank: its timing, progress, and (`record`: global rank
    /// 0) its line in `metrics.jsonl`.
    fn on_first_rank_step(&mut self, report: &StepReport, record: bool) {
        self.step_times.push_back(report.timings.step_ms / 1e3);
        if self.step_times.len() > 200 {
            self.step_times.pop_front();
        }
        if report.skipped {
            self.skipped += 1;
        }
        let dt = self.last_step_time.elapsed().as_secs_f64().max(1e-9);
        self.last_step_time = Instant::now();
        if record {
            record_step(self.run, report, report.samples as f64 / dt);
        }
        if let Some(b) = &self.bar {
            b.set_position(report.step + 1);
            b.set_message(format!("{:.4}", report.loss));
        } else if record
            && (self.last_line.elapsed() > Duration::from_secs(5) || report.step + 1 == self.total)
        {
            self.last_line = Instant::now();
            eprintln!(
                "momad: step {}/{} loss {:.4} lr {:.2e} {:.1} samples/s",
                report.step + 1,
                self.total,
                report.loss,
                report.lr,
                report.samples as f64 / dt
            );
        }
    }

    /// Once every worker is ready, sends the start command (or repeats a stop that came while
    /// they were starting: it may have reached none of them, they subscribe late).
    pub(super) fn start_when_ready(&mut self, stop_requested: StopRequest) -> Option<Attempt> {
        if self.started || !self.ready.iter().all(|r| *r) {
            return None;
        }
        let cmd = if stop_requested.is_some() {
            Command::Stop
        } else {
            Command::Start
        };
        if let Err(e) = self.port.send(cmd) {
            return Some(Attempt::Failed(TrainError::Setup(e.to_string())));
        }
        self.started = true;
        self.last_step_time = Instant::now();
        self.last_progress = Instant::now();
        if let Some(b) = &self.bar {
            b.set_position(self.start_step);
            b.reset_eta();
        }
        for t in self.last_seen.iter_mut() {
            *t = Instant::now();
        }
        None
    }

    /// Notes exited children; one that exited before finishing (and not on a stop) ends the
    /// launch, with the failure its rank reported if it did, else its exit cause and log.
    pub(super) async fn check_children(
        &mut self,
        children: &mut [Child],
        stop_requested: StopRequest,
    ) -> Option<Attempt> {
        for c in children.iter_mut() {
            if c.exited.is_some() {
                continue;
            }
            let Ok(Some(status)) = c.proc.try_wait() else {
                continue;
            };
            c.exited = Some(status);
            let finished = self.done[self.local(c.rank)].is_some() && status.success();
            let stopping = stop_requested.is_some() && status.success();
            if finished || stopping {
                continue;
            }
            self.abandon_bar();
            // A peer that reported a failure explains this exit better; give it a moment.
            tokio::time::sleep(Duration::from_millis(300)).await;
            while let Some(ev) = self.port.try_recv() {
                if let WorkerEvent::Failed {
                    rank,
                    step,
                    message,
                } = ev
                    && rank == c.rank
                {
                    return Some(Attempt::Failed(TrainError::Failed {
                        rank,
                        step: step + 1,
                        message,
                    }));
                }
            }
            let log = self.run.rank_log(c.rank);
            return Some(Attempt::Failed(TrainError::Died {
                rank: c.rank,
                cause: exit_cause(&status),
                step: self.step_of[self.local(c.rank)] + 1,
                last_error: last_error_line(&log),
                log: log.display().to_string(),
            }));
        }
        None
    }

    /// When every child has exited: the launch's outcome (finished with one parameter hash,
    /// interrupted, or failed).
    pub(super) fn outcome_when_all_exited(
        &self,
        children: &[Child],
        stop_requested: StopRequest,
    ) -> Option<Attempt> {
        if !children.iter().all(|c| c.exited.is_some()) {
            return None;
        }
        let hashes: Vec<u64> = self.done.iter().flatten().copied().collect();
        // A stop that arrived after the last step changes nothing: the run finished.
        if let Some((signal, _)) = stop_requested
            && hashes.len() < self.world
        {
            self.abandon_bar();
            return Some(Attempt::Interrupted {
                signal,
                checkpoint: self.last_ckpt.clone(),
                failure: None,
            });
        }
        if let Some(b) = &self.bar {
            b.finish();
        }
        if self.eval_frames.is_some() {
            if hashes.len() == self.world {
                return Some(Attempt::Finished(TrainOutcome {
                    steps: self.total,
                    params_hash: 0,
                    restarts: 0,
                    skipped_steps: 0,
                    checkpoint: None,
                }));
            }
            return Some(Attempt::Failed(TrainError::Setup(
                "an evaluation worker exited without finishing".into(),
            )));
        }
        if hashes.len() == self.world && hashes.iter().all(|h| *h == hashes[0]) {
            return Some(Attempt::Finished(TrainOutcome {
                steps: self.total,
                params_hash: hashes[0],
                restarts: 0,
                skipped_steps: self.skipped,
                checkpoint: self
                    .last_ckpt
                    .clone()
                    .or_else(|| momad_worker::checkpoint::latest(self.run.root()).map(|(_, p)| p)),
            }));
        }
        Some(Attempt::Failed(TrainError::Setup(format!(
            "ranks finished with different parameter hashes: {hashes:x?}"
        ))))
    }

    /// Startup, step and heartbeat timeouts.
    pub(super) fn check_health(&self, children: &[Child]) -> Option<Attempt> {
        if !self.started {
            if self.launched.elapsed() > self.start_timeout
                && let Some(i) = self.ready.iter().position(|r| !r)
            {
                let rank = self.first + i;
                return Some(Attempt::Failed(TrainError::StartTimeout {
                    rank,
                    timeout_s: self.start_timeout.as_secs_f64(),
                    log: self.run.rank_log(rank).display().to_string(),
                }));
            }
            return None;
        }
        if let Some(a) = self.check_step_timeout(children) {
            return Some(a);
        }
        for i in 0..self.world {
            if children[i].exited.is_none()
                && self.done[i].is_none()
                && self.last_seen[i].elapsed() > self.hb_timeout
            {
                self.abandon_bar();
                return Some(Attempt::Failed(TrainError::Hung {
                    rank: self.first + i,
                    silent_s: self.last_seen[i].elapsed().as_secs_f64(),
                    step: self.step_of[i] + 1,
                }));
            }
        }
        None
    }

    /// No step finished for longer than the step timeout: names the pending ranks that are not
    /// waiting in the collective (the ones holding the others up), else all pending ones.
    fn check_step_timeout(&self, children: &[Child]) -> Option<Attempt> {
        let mut step_timeout = self.cfg.comm.step_timeout(median_s(&self.step_times));
        if self.eval_frames.is_some()
            || self.done.iter().all(Option::is_some)
            || self.last_progress.elapsed().as_secs_f64() <= step_timeout
        {
            return None;
        }
        let pending: Vec<usize> = (0..self.world)
            .filter(|&r| self.done[r].is_none() && children[r].exited.is_none())
            .collect();
        let busy: Vec<usize> = pending
            .iter()
            .copied()
            .filter(|&r| self.phase_of[r] != Phase::Collective)
            .collect();
        // With other hosts, workers that all wait in the collective are held up by another
        // host: give that host's coordinator time to name its rank first (it aborts the job).
        if self.multi_host && busy.is_empty() {
            step_timeout *= 2.0;
            if self.last_progress.elapsed().as_secs_f64() <= step_timeout {
                return None;
            }
        }
        self.abandon_bar();
        let named = if busy.is_empty() { pending } else { busy };
        Some(Attempt::Failed(TrainError::StepTimeout {
            timeout_s: step_timeout,
            ranks: named
                .into_iter()
                .map(|r| {
                    (
                        self.first + r,
                        self.step_of[r] + 1,
                        self.phase_of[r].describe(),
                        self.run.rank_log(self.first + r).display().to_string(),
                    )
                })
                .collect(),
        }))
    }

    /// Workers that did not stop within the collective timeout (+30 s) of a stop request are
    /// given up on.
    pub(super) fn check_stop_deadline(&self, stop_requested: StopRequest) -> Option<Attempt> {
        let (signal, at) = stop_requested?;
        (at.elapsed() > Duration::from_secs_f64(self.cfg.comm.collective_timeout_s + 30.0)).then(
            || Attempt::Interrupted {
                signal,
                checkpoint: None,
                failure: Some(TrainError::Setup(format!(
                    "interrupted by {signal}, but the workers did not stop within {:.0} s; they were killed without a stop checkpoint",
                    at.elapsed().as_secs_f64()
                ))),
            },
        )
    }
}
