//! The control plane between the coordinator and its workers, over iceoryx2 publish-subscribe
//! services of the job (JSON messages in `[u8]` samples):
//! - `momad/<job>/ctl/events`: every worker (main thread and heartbeat thread) publishes, the
//!   coordinator subscribes — readiness, per-step reports, checkpoints, failures, heartbeats;
//! - `momad/<job>/ctl/commands`: the coordinator publishes, every worker subscribes — start, stop.
//!
//! Unread messages are never overwritten (`enable_safe_overflow(false)`); a full queue makes a
//! send fail after a timeout instead of blocking forever. The coordinator creates both services
//! before it spawns the workers, so nothing a worker sends is lost.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

type Ipc = ipc::Service;

/// Timings of one step (milliseconds).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepTimings {
    /// Waiting for the loader's batch.
    pub data_wait_ms: f64,
    /// Forward pass and loss.
    pub forward_ms: f64,
    /// Backward pass and gradient flattening.
    pub backward_ms: f64,
    /// All-reduce (including waiting for the slowest rank).
    pub allreduce_ms: f64,
    /// Clipping and the optimiser step.
    pub optim_ms: f64,
    /// The gradient's device → host copy into the shared-memory send buffer plus the reduced
    /// gradient's host → device copy (inside `backward_ms` and `optim_ms`; on flex both are
    /// memory copies).
    #[serde(default)]
    pub host_copy_ms: f64,
    /// Whole step.
    pub step_ms: f64,
}

/// JSON has no NaN: non-finite values travel as `null` and come back as NaN.
mod non_finite {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    pub mod terms {
        use serde::ser::SerializeSeq;
        use serde::{Deserialize, Deserializer, Serializer};

        pub fn serialize<S: Serializer>(v: &[(String, f64)], s: S) -> Result<S::Ok, S::Error> {
            let mut seq = s.serialize_seq(Some(v.len()))?;
            for (k, x) in v {
                seq.serialize_element(&(k, x.is_finite().then_some(*x)))?;
            }
            seq.end()
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(
            d: D,
        ) -> Result<Vec<(String, f64)>, D::Error> {
            let v = Vec::<(String, Option<f64>)>::deserialize(d)?;
            Ok(v.into_iter()
                .map(|(k, x)| (k, x.unwrap_or(f64::NAN)))
                .collect())
        }
    }
}

/// What a worker reports after a step. Loss terms are global means (over all ranks' samples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepReport {
    /// 0-based step index that just finished.
    pub step: u64,
    /// Total loss (global mean per sample; NaN when non-finite).
    #[serde(with = "non_finite")]
    pub loss: f64,
    /// Named loss terms (global means per sample), in the model's order.
    #[serde(with = "non_finite::terms")]
    pub terms: Vec<(String, f64)>,
    /// Learning rate used.
    pub lr: f64,
    /// Global gradient norm before clipping (NaN for a skipped step).
    #[serde(with = "non_finite")]
    pub grad_norm: f64,
    /// Whether the step was skipped because a loss or gradient was non-finite on some rank.
    pub skipped: bool,
    /// Samples processed by the whole job in this step.
    pub samples: usize,
    /// This rank's timings.
    pub timings: StepTimings,
}

/// Messages from workers to the coordinator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum WorkerEvent {
    /// The worker built its model, joined the collective and waits for `Start`.
    Ready {
        /// Rank.
        rank: usize,
        /// Trainable parameters.
        params: usize,
        /// First step it will run (0, or the resumed step).
        start_step: u64,
    },
    /// Liveness (sent from a separate thread every `comm.heartbeat_interval_s`).
    Heartbeat {
        /// Rank.
        rank: usize,
        /// Step the worker is in.
        step: u64,
        /// What the main thread is doing in that step.
        #[serde(default)]
        phase: Phase,
    },
    /// Something the user should see that does not stop the run (e.g. a checkpoint that could
    /// not be loaded and was skipped); rank 0 sends it, the coordinator prints it.
    Warning {
        /// Rank.
        rank: usize,
        /// The warning, as a sentence.
        message: String,
    },
    /// A finished step (rank 0 sends the loss terms; every rank sends its timings).
    Step {
        /// Rank.
        rank: usize,
        /// The report.
        report: StepReport,
    },
    /// A checkpoint was written (rank 0, after every rank wrote its part).
    Checkpoint {
        /// Step the checkpoint resumes at.
        step: u64,
        /// Folder.
        dir: String,
    },
    /// The worker failed and is exiting.
    Failed {
        /// Rank.
        rank: usize,
        /// Step it was in.
        step: u64,
        /// Why, as a sentence.
        message: String,
    },
    /// Progress of an evaluation worker.
    Progress {
        /// Rank.
        rank: usize,
        /// Frames done.
        done: usize,
        /// Frames assigned.
        total: usize,
    },
    /// The worker finished all steps.
    Done {
        /// Rank.
        rank: usize,
        /// Steps completed.
        step: u64,
        /// Hash of its final parameters.
        params_hash: u64,
    },
}

/// What a worker's main thread is doing, as its heartbeat reports it: the coordinator's step
/// watchdog names the ranks that are not waiting in a collective when a step takes too long.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Phase {
    /// Loading, forward, backward, optimiser: the rank's own work.
    #[default]
    Compute = 0,
    /// Waiting for the other ranks (all-reduce, barrier, parameter check).
    Collective = 1,
    /// Writing its part of a checkpoint.
    Checkpoint = 2,
}

impl Phase {
    fn from_u8(v: u8) -> Self {
        match v {
            1 => Phase::Collective,
            2 => Phase::Checkpoint,
            _ => Phase::Compute,
        }
    }

    /// A few words for messages.
    pub fn describe(self) -> &'static str {
        match self {
            Phase::Compute => "computing",
            Phase::Collective => "waiting in a collective",
            Phase::Checkpoint => "writing a checkpoint",
        }
    }
}

/// Messages from the coordinator to workers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Command {
    /// Every rank is ready: begin stepping.
    Start,
    /// Stop at a step boundary agreed by all ranks (the request travels in the all-reduce),
    /// write a checkpoint and exit.
    Stop,
}

/// Control-plane errors.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// iceoryx2 refused to create or open something (a second job with the same id, a full or
    /// unwritable runtime dir, …).
    #[error("control plane of job {job}: cannot {what}: {detail}")]
    Setup {
        /// Job id.
        job: String,
        /// What was attempted.
        what: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// Sending failed (the peer stopped reading for longer than the timeout, or is gone).
    #[error("control plane of job {job}: cannot send {what}: {detail}")]
    Send {
        /// Job id.
        job: String,
        /// The message kind.
        what: String,
        /// Why.
        detail: String,
    },
}

const MAX_MESSAGE: usize = 1 << 16;
const EVENT_QUEUE: usize = 1024;
const COMMAND_QUEUE: usize = 16;
const SEND_TIMEOUT: Duration = Duration::from_secs(5);

fn setup(job: &str, what: &str, e: impl std::fmt::Debug) -> ControlError {
    ControlError::Setup {
        job: job.into(),
        what: what.into(),
        detail: format!("{e:?}"),
    }
}

fn service_name(job: &str, kind: &str) -> String {
    format!("momad/{job}/ctl/{kind}")
}

fn node(config: &Config, job: &str, who: &str) -> Result<Node<Ipc>, ControlError> {
    let name = format!("momad-{job}-{who}");
    let node_name: NodeName = name
        .as_str()
        .try_into()
        .map_err(|e| setup(job, "name the node", e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| setup(job, "create its iceoryx2 node", e))
}

type Service = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, [u8], ()>;

fn open_service(
    node: &Node<Ipc>,
    job: &str,
    kind: &str,
    world: usize,
    buffer: usize,
) -> Result<Service, ControlError> {
    let name = service_name(job, kind);
    let sname: ServiceName = name
        .as_str()
        .try_into()
        .map_err(|e| setup(job, "name a service", e))?;
    node.service_builder(&sname)
        .publish_subscribe::<[u8]>()
        .max_publishers(2 * world + 1)
        .max_subscribers(world + 1)
        .max_nodes(2 * world + 2)
        .subscriber_max_buffer_size(buffer)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(false)
        .open_or_create()
        .map_err(|e| setup(job, &format!("open service {name}"), e))
}

fn publisher(service: &Service, job: &str) -> Result<Publisher<Ipc, [u8], ()>, ControlError> {
    service
        .publisher_builder()
        .initial_max_slice_len(MAX_MESSAGE)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .max_loaned_samples(1)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .set_backpressure_handler(|info: &BackpressureInfo| {
            if info.elapsed_time > SEND_TIMEOUT {
                BackpressureAction::DiscardDataAndFail
            } else {
                BackpressureAction::Retry
            }
        })
        .create()
        .map_err(|e| setup(job, "create a publisher", e))
}

fn send_json<T: Serialize>(
    p: &Publisher<Ipc, [u8], ()>,
    job: &str,
    what: &str,
    msg: &T,
) -> Result<(), ControlError> {
    let bytes = serde_json::to_vec(msg).map_err(|e| ControlError::Send {
        job: job.into(),
        what: what.into(),
        detail: e.to_string(),
    })?;
    let err = |d: String| ControlError::Send {
        job: job.into(),
        what: what.into(),
        detail: d,
    };
    let sample = p
        .loan_slice_uninit(bytes.len())
        .map_err(|e| err(format!("{e:?}")))?;
    sample
        .write_from_slice(&bytes)
        .send()
        .map_err(|e| err(format!("{e:?}")))?;
    Ok(())
}

fn recv_json<T: for<'de> Deserialize<'de>>(s: &Subscriber<Ipc, [u8], ()>) -> Option<T> {
    loop {
        match s.receive() {
            Ok(Some(sample)) => {
                if let Ok(v) = serde_json::from_slice(sample.payload()) {
                    return Some(v);
                }
                // A malformed message is dropped; the sender is ours, so this means a bug.
                tracing::warn!("dropping an unparsable control message");
            }
            _ => return None,
        }
    }
}

/// The coordinator's end.
pub struct CoordinatorPort {
    job: String,
    _node: Node<Ipc>,
    _events: Service,
    _commands: Service,
    events: Subscriber<Ipc, [u8], ()>,
    commands: Publisher<Ipc, [u8], ()>,
}

impl CoordinatorPort {
    /// Creates the job's control services (call before spawning workers).
    ///
    /// # Errors
    /// [`ControlError::Setup`] when iceoryx2 refuses (e.g. a live job with the same id).
    pub fn create(config: &Config, job: &str, world: usize) -> Result<Self, ControlError> {
        let node = node(config, job, "coordinator")?;
        let events_svc = open_service(&node, job, "events", world, EVENT_QUEUE)?;
        let commands_svc = open_service(&node, job, "commands", world, COMMAND_QUEUE)?;
        let events = events_svc
            .subscriber_builder()
            .buffer_size(EVENT_QUEUE)
            .create()
            .map_err(|e| setup(job, "subscribe to worker events", e))?;
        let commands = publisher(&commands_svc, job)?;
        Ok(Self {
            job: job.into(),
            _node: node,
            _events: events_svc,
            _commands: commands_svc,
            events,
            commands,
        })
    }

    /// The next pending worker event, if any.
    pub fn try_recv(&self) -> Option<WorkerEvent> {
        recv_json(&self.events)
    }

    /// Broadcasts a command to every worker.
    ///
    /// # Errors
    /// [`ControlError::Send`] when a worker stopped reading for longer than the timeout.
    pub fn send(&self, cmd: Command) -> Result<(), ControlError> {
        send_json(&self.commands, &self.job, "a command", &cmd)
    }

    /// Workers subscribed to the command service.
    pub fn connected_workers(&self) -> usize {
        self._commands.dynamic_config().number_of_subscribers()
    }
}

/// A worker's main-thread end.
pub struct WorkerPort {
    job: String,
    _node: Node<Ipc>,
    _events: Service,
    _commands: Service,
    events: Publisher<Ipc, [u8], ()>,
    commands: Subscriber<Ipc, [u8], ()>,
}

impl WorkerPort {
    /// Opens the job's control services as rank `rank`.
    ///
    /// # Errors
    /// [`ControlError::Setup`] when the services do not exist or refuse another port.
    pub fn open(
        config: &Config,
        job: &str,
        world: usize,
        rank: usize,
    ) -> Result<Self, ControlError> {
        let node = node(config, job, &format!("rank{rank}"))?;
        let events_svc = open_service(&node, job, "events", world, EVENT_QUEUE)?;
        let commands_svc = open_service(&node, job, "commands", world, COMMAND_QUEUE)?;
        let events = publisher(&events_svc, job)?;
        let commands = commands_svc
            .subscriber_builder()
            .buffer_size(COMMAND_QUEUE)
            .create()
            .map_err(|e| setup(job, "subscribe to commands", e))?;
        Ok(Self {
            job: job.into(),
            _node: node,
            _events: events_svc,
            _commands: commands_svc,
            events,
            commands,
        })
    }

    /// Sends an event to the coordinator.
    ///
    /// # Errors
    /// [`ControlError::Send`] when the coordinator stopped reading (it is probably gone).
    pub fn send(&self, ev: &WorkerEvent) -> Result<(), ControlError> {
        send_json(&self.events, &self.job, "an event", ev)
    }

    /// Sends a final event (`Failed`) and keeps the port open up to `linger` (or until a
    /// command arrives), so the coordinator receives it before this process exits: a
    /// subscriber that has not yet mapped a publisher's data segment loses samples published by
    /// a process that is already gone.
    pub fn send_final(&self, ev: &WorkerEvent, linger: Duration) {
        if self.send(ev).is_ok() {
            let _ = self.recv_timeout(linger);
        }
    }

    /// The next pending command, if any.
    pub fn try_recv(&self) -> Option<Command> {
        recv_json(&self.commands)
    }

    /// Waits up to `timeout` for a command.
    pub fn recv_timeout(&self, timeout: Duration) -> Option<Command> {
        let end = Instant::now() + timeout;
        loop {
            if let Some(c) = self.try_recv() {
                return Some(c);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// The heartbeat thread of a worker: sends `Heartbeat` every `interval` from its own iceoryx2
/// node, and watches the coordinator (the parent process).
///
/// - The coordinator's death is seen at once: the coordinator spawns workers with
///   `PR_SET_PDEATHSIG = SIGTERM` (Linux), and the parent pid changing is the portable fallback
///   (polled every 20 ms). A coordinator that is PID 1 (a container without `--init`) is a normal
///   parent. The worker then leaves the job ([`leave_job`](crate::collective::leave_job): the last
///   rank out removes the job's shared-memory files) and exits with status 3, wherever its main
///   thread is.
/// - A SIGTERM while the coordinator is alive (a user's `kill`) exits with status 143, as the
///   default action would.
/// - Heartbeats that cannot be sent (the coordinator stopped reading) set
///   [`Heartbeat::coordinator_gone`]; if that lasts `grace`, the process exits with status 3.
pub struct Heartbeat {
    stop: Arc<AtomicBool>,
    gone: Arc<AtomicBool>,
    step: Arc<AtomicU64>,
    phase: Arc<AtomicU8>,
    handle: Option<JoinHandle<()>>,
}

/// The SIGTERM flag of a worker process, registered before it creates any shared resource.
///
/// # Errors
/// When the handler cannot be installed.
pub fn register_sigterm() -> std::io::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGTERM, flag.clone())?;
    Ok(flag)
}

/// Exit status of a worker whose coordinator disappeared.
pub const EXIT_COORDINATOR_GONE: i32 = 3;

impl Heartbeat {
    /// Starts the thread. `sigterm` is the flag from [`register_sigterm`]. `rank` names the
    /// worker in its events (its global rank), `local_rank` is its rank in the host's job of
    /// `world` workers (the same on one host).
    ///
    /// # Errors
    /// When its node or publisher cannot be created.
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        config: &Config,
        job: &str,
        world: usize,
        rank: usize,
        local_rank: usize,
        interval: Duration,
        grace: Duration,
        sigterm: Arc<AtomicBool>,
    ) -> Result<Self, ControlError> {
        let stop = Arc::new(AtomicBool::new(false));
        let gone = Arc::new(AtomicBool::new(false));
        let step = Arc::new(AtomicU64::new(0));
        let phase = Arc::new(AtomicU8::new(Phase::Compute as u8));
        let parent = parent_pid();
        let (config, job_s) = (config.clone(), job.to_string());
        let (stop2, gone2, step2, phase2) =
            (stop.clone(), gone.clone(), step.clone(), phase.clone());
        let (tx, rx) = std::sync::mpsc::channel::<Result<(), ControlError>>();
        let handle = std::thread::Builder::new()
            .name(format!("momad-heartbeat-{rank}"))
            .spawn(move || {
                let ports = (|| {
                    let node = node(&config, &job_s, &format!("rank{rank}-hb"))?;
                    let svc = open_service(&node, &job_s, "events", world, EVENT_QUEUE)?;
                    let p = publisher(&svc, &job_s)?;
                    Ok::<_, ControlError>((node, svc, p))
                })();
                let (_node, _svc, p) = match ports {
                    Ok(x) => {
                        let _ = tx.send(Ok(()));
                        x
                    }
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                let watch = ParentWatch {
                    parent,
                    sigterm,
                    job: job_s.clone(),
                    rank,
                    local_rank,
                    world,
                };
                let mut unsent_since: Option<Instant> = None;
                while !stop2.load(Ordering::Relaxed) {
                    watch.check();
                    let ev = WorkerEvent::Heartbeat {
                        rank,
                        step: step2.load(Ordering::Relaxed),
                        phase: Phase::from_u8(phase2.load(Ordering::Relaxed)),
                    };
                    if send_json(&p, &job_s, "a heartbeat", &ev).is_err() {
                        gone2.store(true, Ordering::Relaxed);
                        let since = *unsent_since.get_or_insert_with(Instant::now);
                        if since.elapsed() > grace {
                            tracing::error!(
                                rank,
                                "the coordinator stopped reading heartbeats; exiting"
                            );
                            std::process::exit(EXIT_COORDINATOR_GONE);
                        }
                    } else {
                        unsent_since = None;
                    }
                    let t = Instant::now();
                    while t.elapsed() < interval && !stop2.load(Ordering::Relaxed) {
                        watch.check();
                        std::thread::sleep(Duration::from_millis(20).min(interval));
                    }
                }
            })
            .map_err(|e| setup(job, "spawn the heartbeat thread", e))?;
        match rx.recv() {
            Ok(Ok(())) => Ok(Self {
                stop,
                gone,
                step,
                phase,
                handle: Some(handle),
            }),
            Ok(Err(e)) => Err(e),
            Err(e) => Err(setup(job, "start the heartbeat thread", e)),
        }
    }

    /// Tells the thread which step the worker is in.
    pub fn set_step(&self, step: u64) {
        self.step.store(step, Ordering::Relaxed);
    }

    /// Tells the thread what the main thread is doing.
    pub fn set_phase(&self, phase: Phase) {
        self.phase.store(phase as u8, Ordering::Relaxed);
    }

    /// Whether the coordinator stopped reading.
    pub fn coordinator_gone(&self) -> bool {
        self.gone.load(Ordering::Relaxed)
    }
}

/// The coordinator-death check of the heartbeat thread.
struct ParentWatch {
    parent: u32,
    sigterm: Arc<AtomicBool>,
    job: String,
    rank: usize,
    /// Rank in the host's job (what [`crate::collective::leave_job`] counts).
    local_rank: usize,
    world: usize,
}

impl ParentWatch {
    /// Exits the process when the coordinator died or a SIGTERM arrived.
    fn check(&self) {
        let term = self.sigterm.load(Ordering::Relaxed);
        if !term && parent_pid() == self.parent {
            return;
        }
        // The kernel reparents before it sends the parent-death signal; a SIGTERM with the
        // parent still there is a user's.
        let t = Instant::now();
        while parent_pid() == self.parent && t.elapsed() < Duration::from_millis(100) {
            std::thread::sleep(Duration::from_millis(5));
        }
        if parent_pid() == self.parent {
            tracing::error!(rank = self.rank, "terminated by SIGTERM");
            std::process::exit(128 + 15);
        }
        tracing::error!(
            rank = self.rank,
            "the coordinator is gone; leaving the job and exiting"
        );
        match crate::collective::leave_job(&self.job, self.local_rank, self.world) {
            Ok(true) => tracing::info!(
                rank = self.rank,
                "last rank out: removed the job's shared-memory files"
            ),
            Ok(false) => {}
            Err(e) => tracing::warn!(rank = self.rank, "could not leave the job cleanly: {e}"),
        }
        std::process::exit(EXIT_COORDINATOR_GONE);
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn parent_pid() -> u32 {
    std::os::unix::process::parent_id()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_serialise_with_a_kind_tag() {
        let e = WorkerEvent::Failed {
            rank: 1,
            step: 7,
            message: "boom".into(),
        };
        let s = serde_json::to_string(&e).unwrap();
        assert!(s.starts_with(r#"{"kind":"failed""#), "{s}");
        assert_eq!(serde_json::from_str::<WorkerEvent>(&s).unwrap(), e);
        assert_eq!(
            serde_json::to_string(&Command::Stop).unwrap(),
            r#"{"kind":"stop"}"#
        );
        let r = StepReport {
            step: 3,
            loss: f64::NAN,
            terms: vec![("a".into(), 1.5), ("b".into(), f64::INFINITY)],
            lr: 1e-3,
            grad_norm: f64::NAN,
            skipped: true,
            samples: 2,
            timings: StepTimings::default(),
        };
        let back: StepReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert!(back.loss.is_nan() && back.grad_norm.is_nan() && back.terms[1].1.is_nan());
        assert_eq!(back.terms[0], ("a".to_string(), 1.5));
    }
}
