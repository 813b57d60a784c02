//! [`IceoryxCollective`]: the intra-host [`Collective`] over iceoryx2 shared memory.
//!
//! # Design
//! Per job and rank `r` there are four services (names carry the job id, see
//! `job_resources.rs`):
//! * `momad/<job>/grad/<r>`: `[f32]` samples of `n_floats`, user header = step. Rank `r`
//!   publishes its send buffer; **every** rank subscribes, `r` included, so that `r` can read its
//!   own buffer back after `send` consumed it (no copy, only a pointer passes).
//! * `momad/<job>/red/<r>`: rank `r`'s reduced chunk `r`, also subscribed by every rank.
//! * `momad/<job>/ctl/<r>`: small control messages for [`Collective::barrier`] and
//!   [`Collective::all_gather_u64`].
//! * `momad/<job>/wake/<r>`: an event service; rank `r` owns the one listener, every peer a
//!   notifier. Peers notify it after each send.
//!
//! An all-reduce is a reduce-scatter whose result stays in shared memory ("rsshared"): the send
//! buffer was loaned from shared memory before the caller wrote into it, so it is sent without a
//! copy; rank `r` sums chunk `r` of all `N` buffers in rank order, reading them in place, into a
//! loaned sample of `red/<r>`; then every rank receives the `N` reduced chunks and the caller reads
//! them in place through [`Reduced`]. Memory traffic per rank: one read of `n_floats` and one write
//! of `n_floats / N` (non-temporal stores for large chunks, see
//! [`STREAMING_MIN_FLOATS`](super::STREAMING_MIN_FLOATS)); about one `memcpy` of the buffer in wall
//! time when the ranks run on their own cores.
//!
//! Flow control needs no extra messages: a rank sends its step `k+1` buffer only after it received
//! every reduced chunk of step `k`, and every rank dropped its step-`k` inputs before publishing its
//! chunk, so each publisher has at most two samples in flight and each subscriber queue at most one.
//!
//! # Waiting and failure detection
//! A waiting rank polls its subscribers for [`JobSpec::spin`] (default 30 µs), then blocks on its
//! listener in slices of at most [`JobSpec::liveness_interval`] (default 100 ms). At every slice
//! boundary it lists the job's iceoryx2 nodes (`Node::list`): a peer whose node is `Dead` (iceoryx2
//! sees the process's file lock released) fails the call with [`CollectiveError::PeerDead`], a
//! peer whose node vanished with [`CollectiveError::PeerLeft`]. A peer that is alive but silent
//! (SIGSTOP, a hang) fails it with [`CollectiveError::Timeout`] after [`JobSpec::timeout`].
//! Publishers have a back-pressure handler that gives up after the same timeout, so a blocked
//! `send` can never hang either (iceoryx2 alone would retry forever).
//!
//! # Threads
//! The ports use `ipc::Service`, whose ports are `!Send` (no locking on the hot path), so an
//! `IceoryxCollective` is `!Send`: create it on the thread that runs the training step and keep it
//! there.
//!
//! # Exit
//! Drop it before the process exits (`std::process::exit` skips `Drop`, which to iceoryx2 looks
//! like a crash). The coordinator removes the job's files with [`cleanup_job`](super::cleanup_job)
//! once every rank is gone.

mod job_ports;
mod shm_space;

use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use super::Collective;
use super::chunk_layout::ChunkLayout;
use super::error::{CollectiveError, CollectiveOp};
use super::inter_host::{InterHost, SingleHost};
use super::job_resources::SHM_DIR;
use super::job_resources::{STALE_JOB_GRACE, cleanup_stale_jobs, job_config, node_name};
use super::job_spec::{JobSpec, ensure_private_runtime_dir};
use super::reduce_kernel::reduce_into;
use super::reduced::Reduced;
use job_ports::{
    ControlMessage, ControlPublisher, ControlSubscriber, DataPublisher, DataSample, DataSampleMut,
    DataSubscriber, Ipc, JobServices, ServiceOpener, op_code, op_from_code,
};
use shm_space::check_shm_space;

/// The iceoryx2 implementation of [`Collective`] for the ranks of one job on one host.
/// See the module documentation for the protocol.
pub struct IceoryxCollective {
    // Fields drop in declaration order: samples, then ports, then services, then the node.
    reduced: Vec<DataSample>,
    loaned: Option<DataSampleMut>,
    grad_subs: Vec<DataSubscriber>,
    red_subs: Vec<DataSubscriber>,
    ctl_subs: Vec<ControlSubscriber>,
    notifiers: Vec<Notifier<Ipc>>,
    grad_pub: DataPublisher,
    red_pub: DataPublisher,
    ctl_pub: ControlPublisher,
    listener: Listener<Ipc>,
    _services: JobServices,
    /// iceoryx2 node id of every rank (this one included), for the liveness check.
    peers: Vec<UniqueNodeId>,
    node: Node<Ipc>,
    config: Config,
    spec: JobSpec,
    layout: ChunkLayout,
    /// The leg between hosts ([`SingleHost`] on one host).
    inter_host: Box<dyn InterHost>,
    /// The message of the first failed collective; later calls fail with `Unusable`.
    failure: Option<String>,
    /// Step of the last collective, for error messages from `send_buffer`.
    last_step: Option<u64>,
}

impl std::fmt::Debug for IceoryxCollective {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IceoryxCollective")
            .field("spec", &self.spec)
            .field("node", &self.node.name().as_str())
            .field("failure", &self.failure)
            .finish_non_exhaustive()
    }
}

impl IceoryxCollective {
    /// Joins the job described by `spec`: creates this rank's iceoryx2 node and ports and blocks
    /// until every rank of the job has created its own (at most `spec.connect_timeout`).
    ///
    /// Rank 0 first removes the leftovers of abandoned jobs under `spec.runtime_dir`
    /// ([`cleanup_stale_jobs`](super::cleanup_stale_jobs)); the dead nodes of an earlier run with
    /// the same job id are removed by iceoryx2 itself when the node is created.
    ///
    /// # Errors
    /// [`CollectiveError::InvalidSpec`], [`CollectiveError::Setup`],
    /// [`CollectiveError::JobInUse`] (another job with this id is running),
    /// [`CollectiveError::ShapeMismatch`] (ranks disagree on `world_size`/`n_floats`),
    /// [`CollectiveError::RendezvousTimeout`] naming the ranks that never appeared.
    pub fn connect(spec: JobSpec) -> Result<Self, CollectiveError> {
        Self::connect_across_hosts(spec, Box::new(SingleHost))
    }

    /// Joins the job of this host described by `spec` (its ranks are the host's local ranks) as
    /// one host of a hierarchical all-reduce over `inter_host.hosts()` hosts of
    /// `spec.world_size` ranks each (`docs/multi_host.md`): local rank `l` sums chunk `l` of the
    /// host's buffers over shared memory, `inter_host` sums that chunk over the hosts in host
    /// order and scales it, and every local rank reads the result in place. Barriers and
    /// all-gathers span every host; [`Collective::rank`] and [`Collective::world_size`] are the
    /// global ones, `host · spec.world_size + spec.rank` and `hosts · spec.world_size`.
    ///
    /// With one host ([`SingleHost`]) this is [`connect`](Self::connect), bit for bit. With
    /// `H` hosts of one rank each the result is that of one host with `H` ranks, bit for bit;
    /// with several ranks per host the additions are associated per host, so it equals a
    /// one-host run within float reassociation.
    ///
    /// # Errors
    /// As [`connect`](Self::connect), and [`CollectiveError::InvalidSpec`] when `inter_host`
    /// names a host outside `0..hosts`.
    pub fn connect_across_hosts(
        spec: JobSpec,
        inter_host: Box<dyn InterHost>,
    ) -> Result<Self, CollectiveError> {
        if inter_host.hosts() == 0 || inter_host.host() >= inter_host.hosts() {
            return Err(CollectiveError::InvalidSpec {
                rank: spec.rank,
                reason: super::job_spec::SpecError::HostOutOfRange {
                    host: inter_host.host(),
                    hosts: inter_host.hosts(),
                },
            });
        }
        spec.validate()?;
        set_log_level_from_env_or(LogLevel::Error);
        if spec.rank == 0
            && let Err(err) = cleanup_stale_jobs(&spec.runtime_dir, STALE_JOB_GRACE)
        {
            tracing::warn!(%err, "could not scan for stale jobs");
        }
        let setup = |action: String, detail: String| CollectiveError::Setup {
            rank: spec.rank,
            job_id: spec.job_id.clone(),
            action,
            detail,
        };
        ensure_private_runtime_dir(&spec.runtime_dir)
            .map_err(|e| setup("use its runtime directory".into(), e.to_string()))?;
        let root = spec.root_dir();
        std::fs::create_dir_all(&root).map_err(|e| {
            setup(
                format!("create its root directory {}", root.display()),
                e.to_string(),
            )
        })?;
        let config = job_config(&spec.runtime_dir, &spec.job_id).map_err(|reason| {
            CollectiveError::InvalidSpec {
                rank: spec.rank,
                reason,
            }
        })?;
        let name = node_name(&spec.job_id, spec.rank);
        let node_label = NodeName::new(&name)
            .map_err(|e| setup(format!("name its node {name:?}"), format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_label)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| setup(format!("create its node {name:?}"), format!("{e:?}")))?;

        let layout = ChunkLayout::new(spec.n_floats, spec.world_size);
        check_shm_space(Path::new(SHM_DIR), &layout, &spec)
            .map_err(|e| setup("reserve its shared memory".into(), e.to_string()))?;
        let opener = ServiceOpener {
            node: &node,
            spec: &spec,
        };
        let services = opener.open_all()?;
        let ports = opener.create_ports(&services, &layout)?;
        let peers = opener.rendezvous(&services)?;
        opener.attach(&ports)?;

        Ok(Self {
            reduced: Vec::with_capacity(spec.world_size),
            loaned: None,
            grad_subs: ports.grad_subs,
            red_subs: ports.red_subs,
            ctl_subs: ports.ctl_subs,
            notifiers: ports.notifiers,
            grad_pub: ports.grad_pub,
            red_pub: ports.red_pub,
            ctl_pub: ports.ctl_pub,
            listener: ports.listener,
            _services: services,
            peers,
            node,
            config,
            layout,
            spec,
            inter_host,
            failure: None,
            last_step: None,
        })
    }

    /// The spec this rank joined with.
    pub fn spec(&self) -> &JobSpec {
        &self.spec
    }

    /// The chunk layout of the reduce-scatter.
    pub fn layout(&self) -> &ChunkLayout {
        &self.layout
    }

    fn ensure_usable(&self, op: CollectiveOp, step: u64) -> Result<(), CollectiveError> {
        match &self.failure {
            Some(cause) => Err(CollectiveError::Unusable {
                rank: self.spec.rank,
                step,
                op,
                cause: cause.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Records the first failure so later calls refuse to run.
    fn remember<T>(&mut self, result: Result<T, CollectiveError>) -> Result<T, CollectiveError> {
        if let Err(err) = &result
            && self.failure.is_none()
        {
            self.failure = Some(err.to_string());
        }
        result
    }

    fn transport(
        &self,
        op: CollectiveOp,
        step: u64,
        action: &'static str,
        detail: impl std::fmt::Debug,
    ) -> CollectiveError {
        CollectiveError::Transport {
            rank: self.spec.rank,
            step,
            op,
            action,
            detail: format!("{detail:?}"),
        }
    }

    fn loan_send_buffer(&self, step: u64) -> Result<DataSampleMut, CollectiveError> {
        let sample = self
            .grad_pub
            .loan_slice_uninit(self.spec.n_floats)
            .map_err(|e| {
                self.transport(CollectiveOp::AllReduce, step, "loan its send buffer", e)
            })?;
        // SAFETY: the payload is `f32`, for which every bit pattern is valid, and it lies in a
        // shared-memory mapping whose bytes the OS always defines (zero-filled tmpfs pages, or
        // floats left by an earlier step). The contents are documented as unspecified.
        Ok(unsafe { sample.assume_init() })
    }

    /// Wakes every peer after a send. A failed notification only delays the peer by at most one
    /// liveness interval (it re-polls on its own), so it is logged, not returned.
    fn notify_peers(&self) {
        for notifier in &self.notifiers {
            if let Err(err) = notifier.notify() {
                tracing::debug!(
                    ?err,
                    "notify failed; the peer will poll after its wait slice"
                );
            }
        }
    }

    /// Polls `poll(rank)` for every rank until each returned `Some`, spinning first and then
    /// blocking on the listener, with liveness checks, and failing with `Timeout` once
    /// `spec.timeout` has passed since `call_start` (the start of the collective call, so one
    /// call never waits longer than the timeout in total). Returns the values in rank order.
    fn wait_all<T>(
        &self,
        op: CollectiveOp,
        step: u64,
        call_start: Instant,
        mut poll: impl FnMut(usize) -> Result<Option<T>, CollectiveError>,
    ) -> Result<Vec<T>, CollectiveError> {
        let world = self.spec.world_size;
        let mut got: Vec<Option<T>> = (0..world).map(|_| None).collect();
        let mut missing = world;
        let start = Instant::now();
        let deadline = call_start + self.spec.timeout;
        let mut next_check = start + self.spec.liveness_interval;
        loop {
            for (rank, slot) in got.iter_mut().enumerate() {
                if slot.is_none()
                    && let Some(value) = poll(rank)?
                {
                    *slot = Some(value);
                    missing -= 1;
                }
            }
            if missing == 0 {
                return Ok(got.into_iter().flatten().collect());
            }
            let now = Instant::now();
            if now.duration_since(start) < self.spec.spin {
                std::hint::spin_loop();
                continue;
            }
            if now >= next_check {
                self.check_peers(op, step)?;
                next_check = now + self.spec.liveness_interval;
            }
            if now >= deadline {
                self.check_peers(op, step)?;
                let ranks = got
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_none())
                    .map(|(r, _)| r)
                    .collect();
                return Err(CollectiveError::Timeout {
                    ranks,
                    observer: self.spec.rank,
                    step,
                    op,
                    waited: now.duration_since(call_start),
                });
            }
            let slice = next_check
                .min(deadline)
                .saturating_duration_since(now)
                .max(Duration::from_micros(100));
            self.listener
                .timed_wait(|_| {}, slice)
                .map_err(|e| self.transport(op, step, "wait on its event listener", e))?;
        }
    }

    /// Fails with `PeerDead`/`PeerLeft` for the lowest rank whose node is dead or gone.
    fn check_peers(&self, op: CollectiveOp, step: u64) -> Result<(), CollectiveError> {
        let world = self.spec.world_size;
        let mut seen = vec![false; world];
        let mut dead = vec![false; world];
        let listed = Node::<Ipc>::list(&self.config, |state| {
            let id = *state.node_id();
            if let Some(rank) = self.peers.iter().position(|p| *p == id) {
                seen[rank] = true;
                dead[rank] = matches!(state, NodeState::Dead(_));
            }
            CallbackProgression::Continue
        });
        if let Err(err) = listed {
            // Cannot judge this round; the next check or the timeout decides.
            tracing::debug!(?err, "listing the job's nodes failed");
            return Ok(());
        }
        let observer = self.spec.rank;
        if let Some(rank) = dead.iter().position(|d| *d) {
            return Err(CollectiveError::PeerDead {
                rank,
                observer,
                step,
                op,
            });
        }
        if let Some(rank) = seen.iter().position(|s| !*s) {
            return Err(CollectiveError::PeerLeft {
                rank,
                observer,
                step,
                op,
            });
        }
        Ok(())
    }

    /// Receives rank `rank`'s next data sample, checking its step and length.
    fn receive_data(
        &self,
        subscriber: &DataSubscriber,
        rank: usize,
        step: u64,
        expected_len: usize,
        op: CollectiveOp,
    ) -> Result<Option<DataSample>, CollectiveError> {
        let sample = subscriber
            .receive()
            .map_err(|e| self.transport(op, step, "receive from a peer", e))?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let observer = self.spec.rank;
        let peer_step = *sample.user_header();
        if peer_step != step {
            return Err(CollectiveError::StepMismatch {
                rank,
                observer,
                step,
                peer_step,
                op,
            });
        }
        let got = sample.payload().len();
        if got != expected_len {
            return Err(CollectiveError::LengthMismatch {
                rank,
                observer,
                step,
                op,
                expected: expected_len,
                got,
            });
        }
        Ok(Some(sample))
    }

    fn all_reduce_inner(&mut self, step: u64, scale: f32) -> Result<(), CollectiveError> {
        let call_start = Instant::now();
        let op = CollectiveOp::AllReduce;
        let rank = self.spec.rank;
        let Some(mut mine) = self.loaned.take() else {
            return Err(CollectiveError::NoSendBuffer { rank, step });
        };
        *mine.user_header_mut() = step;
        mine.send()
            .map_err(|e| self.transport(op, step, "send its buffer", e))?;
        self.notify_peers();

        // Reduce-scatter: sum chunk `rank` of every buffer, in place, in rank order.
        let n_floats = self.spec.n_floats;
        let inputs = self.wait_all(op, step, call_start, |s| {
            self.receive_data(&self.grad_subs[s], s, step, n_floats, op)
        })?;
        let chunk = self.layout.chunk(rank);
        // Across hosts the local sum is not scaled: the leg between hosts scales the total once.
        let hierarchical = self.inter_host.hosts() > 1;
        let local_scale = if hierarchical { 1.0 } else { scale };
        let mut out = self
            .red_pub
            .loan_slice_uninit(chunk.len())
            .map_err(|e| self.transport(op, step, "loan its reduced chunk", e))?;
        {
            let views: Vec<&[f32]> = inputs
                .iter()
                .map(|sample| &sample.payload()[chunk.clone()])
                .collect();
            reduce_into(out.payload_mut(), &views, local_scale);
        }
        // SAFETY: reduce_into wrote every element of the payload.
        let mut out = unsafe { out.assume_init() };
        *out.user_header_mut() = step;
        // Release the inputs before publishing: a peer that receives this chunk may reuse its
        // buffer sample right away.
        drop(inputs);
        if hierarchical {
            self.inter_host
                .reduce_chunk(step, out.payload_mut(), scale)?;
        }
        out.send()
            .map_err(|e| self.transport(op, step, "send its reduced chunk", e))?;
        self.notify_peers();

        // Gather: receive every reduced chunk; the caller reads them in place.
        let reduced = self.wait_all(op, step, call_start, |s| {
            let len = self.layout.chunk(s).len();
            self.receive_data(&self.red_subs[s], s, step, len, op)
        })?;
        self.reduced = reduced;
        Ok(())
    }

    fn exchange(
        &mut self,
        op: CollectiveOp,
        step: u64,
        value: u64,
    ) -> Result<Vec<u64>, CollectiveError> {
        self.ensure_usable(op, step)?;
        self.reduced.clear();
        self.last_step = Some(step);
        let result = self.exchange_inner(op, step, value).and_then(|local| {
            if self.inter_host.hosts() > 1 {
                self.inter_host.all_gather_u64(step, &local)
            } else {
                Ok(local)
            }
        });
        self.remember(result)
    }

    fn exchange_inner(
        &mut self,
        op: CollectiveOp,
        step: u64,
        value: u64,
    ) -> Result<Vec<u64>, CollectiveError> {
        let call_start = Instant::now();
        let message = ControlMessage {
            step,
            op: op_code(op),
            value,
        };
        self.ctl_pub
            .send_copy(message)
            .map_err(|e| self.transport(op, step, "send a control message", e))?;
        self.notify_peers();
        let observer = self.spec.rank;
        self.wait_all(op, step, call_start, |s| {
            let sample = self.ctl_subs[s]
                .receive()
                .map_err(|e| self.transport(op, step, "receive from a peer", e))?;
            let Some(sample) = sample else {
                return Ok(None);
            };
            let message = *sample.payload();
            match op_from_code(message.op) {
                Some(peer_op) if peer_op != op => Err(CollectiveError::OpMismatch {
                    rank: s,
                    observer,
                    step,
                    op,
                    peer_op,
                    peer_step: message.step,
                }),
                _ if message.step != step => Err(CollectiveError::StepMismatch {
                    rank: s,
                    observer,
                    step,
                    peer_step: message.step,
                    op,
                }),
                Some(_) => Ok(Some(message.value)),
                None => Err(self.transport(op, step, "decode a control message", message)),
            }
        })
    }
}

impl Collective for IceoryxCollective {
    fn rank(&self) -> usize {
        self.inter_host.host() * self.spec.world_size + self.spec.rank
    }

    fn world_size(&self) -> usize {
        self.inter_host.hosts() * self.spec.world_size
    }

    fn n_floats(&self) -> usize {
        self.spec.n_floats
    }

    fn send_buffer(&mut self) -> Result<&mut [f32], CollectiveError> {
        let step = self.last_step.map_or(0, |s| s.wrapping_add(1));
        self.ensure_usable(CollectiveOp::AllReduce, step)?;
        self.reduced.clear();
        let sample = match self.loaned.take() {
            Some(sample) => sample,
            None => {
                let loaned = self.loan_send_buffer(step);
                self.remember(loaned)?
            }
        };
        Ok(self.loaned.insert(sample).payload_mut())
    }

    fn all_reduce(&mut self, step: u64, scale: f32) -> Result<Reduced<'_>, CollectiveError> {
        self.ensure_usable(CollectiveOp::AllReduce, step)?;
        self.reduced.clear();
        self.last_step = Some(step);
        let result = self.all_reduce_inner(step, scale);
        self.remember(result)?;
        let chunks = self
            .reduced
            .iter()
            .enumerate()
            .map(|(s, sample)| (self.layout.chunk(s).start, sample.payload()))
            .collect();
        Ok(Reduced::new(step, chunks))
    }

    fn barrier(&mut self, step: u64) -> Result<(), CollectiveError> {
        self.exchange(CollectiveOp::Barrier, step, 0).map(|_| ())
    }

    fn all_gather_u64(&mut self, step: u64, value: u64) -> Result<Vec<u64>, CollectiveError> {
        self.exchange(CollectiveOp::AllGather, step, value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique_job(tag: &str) -> String {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        format!(
            "u{tag}{}-{}",
            std::process::id(),
            COUNTER.fetch_add(1, Ordering::Relaxed)
        )
    }

    fn spec(job: &str, rank: usize, world: usize, n: usize) -> JobSpec {
        JobSpec {
            timeout: Duration::from_secs(20),
            connect_timeout: Duration::from_secs(20),
            ..JobSpec::new(job, rank, world, n)
        }
    }

    #[test]
    fn a_single_rank_reduces_onto_itself_with_the_scale() {
        let job = unique_job("one");
        {
            let mut coll = IceoryxCollective::connect(spec(&job, 0, 1, 37)).unwrap();
            for step in 0..3u64 {
                let buf = coll.send_buffer().unwrap();
                assert_eq!(
                    buf.as_ptr() as usize % 64,
                    0,
                    "send buffers are cache-line aligned"
                );
                for (i, x) in buf.iter_mut().enumerate() {
                    *x = (i as f32) + step as f32;
                }
                let reduced = coll.all_reduce(step, 0.5).unwrap();
                assert_eq!(reduced.len(), 37);
                let expected: Vec<f32> = (0..37).map(|i| (i as f32 + step as f32) * 0.5).collect();
                assert_eq!(reduced.to_vec(), expected);
            }
            assert_eq!(coll.all_gather_u64(3, 99).unwrap(), vec![99]);
            coll.barrier(4).unwrap();
        }
        crate::collective::cleanup_job(&job).unwrap();
        assert!(crate::collective::job_shm_files(&job).is_empty());
    }

    /// Runs `body(rank, collective)` on one thread per rank of a fresh job; returns the results.
    fn on_threads<T: Send + 'static>(
        tag: &str,
        world: usize,
        n: usize,
        body: impl Fn(usize, &mut IceoryxCollective) -> T + Send + Sync + 'static,
    ) -> Vec<T> {
        let job = unique_job(tag);
        let body = std::sync::Arc::new(body);
        let handles: Vec<_> = (0..world)
            .map(|rank| {
                let (job, body) = (job.clone(), body.clone());
                std::thread::spawn(move || {
                    let mut coll = IceoryxCollective::connect(spec(&job, rank, world, n)).unwrap();
                    body(rank, &mut coll)
                })
            })
            .collect();
        let results = handles.into_iter().map(|h| h.join().unwrap()).collect();
        crate::collective::cleanup_job(&job).unwrap();
        results
    }

    #[test]
    fn ranks_in_different_steps_are_told_so() {
        let errors = on_threads("step", 2, 64, |rank, coll| {
            coll.send_buffer().unwrap().fill(1.0);
            let err = coll
                .all_reduce(3 + rank as u64, 1.0)
                .map(|_| ())
                .unwrap_err();
            err.to_string()
        });
        assert_eq!(
            errors[0],
            "rank 1 sent data for step 4 while rank 0 was in the all-reduce of step 3; the ranks are out \
             of step (one skipped or repeated a collective)"
        );
        assert!(errors[1].starts_with(
            "rank 0 sent data for step 3 while rank 1 was in the all-reduce of step 4"
        ));
    }

    #[test]
    fn ranks_in_different_collectives_are_told_so() {
        let errors = on_threads("op", 2, 8, |rank, coll| {
            let result = if rank == 0 {
                coll.barrier(5)
            } else {
                coll.all_gather_u64(5, 7).map(|_| ())
            };
            result.unwrap_err().to_string()
        });
        assert!(
            errors[0].starts_with(
                "rank 1 is in the all-gather of step 5 while rank 0 is in the barrier of step 5"
            ),
            "{}",
            errors[0]
        );
        assert!(
            errors[1].starts_with(
                "rank 0 is in the barrier of step 5 while rank 1 is in the all-gather of step 5"
            ),
            "{}",
            errors[1]
        );
    }

    #[test]
    fn reduced_chunks_are_aligned_and_tile_the_buffer() {
        let n = 1000;
        let views = on_threads("tile", 3, n, move |rank, coll| {
            coll.send_buffer().unwrap().fill(rank as f32);
            let reduced = coll.all_reduce(0, 1.0).unwrap();
            let chunks: Vec<(usize, usize, usize)> = reduced
                .chunks()
                .map(|(offset, data)| (offset, data.len(), data.as_ptr() as usize % 64))
                .collect();
            (chunks, reduced.to_vec())
        });
        for (chunks, values) in &views {
            assert_eq!(
                chunks.iter().map(|c| (c.0, c.1)).collect::<Vec<_>>(),
                vec![(0, 336), (336, 336), (672, 328)]
            );
            assert!(
                chunks.iter().all(|c| c.2 == 0),
                "reduced chunks are cache-line aligned: {chunks:?}"
            );
            assert!(values.iter().all(|v| *v == 3.0));
        }
    }

    #[test]
    fn a_rank_that_leaves_right_after_the_first_collective_does_not_fail_its_peers() {
        // Regression: before the subscribers were attached at connect time, a rank that sent its
        // reduced chunk and dropped its collective before a peer first received from it took
        // the chunk with it, and the peer failed with PeerLeft. The race needs no delay to show
        // up, so run it a few times.
        for _ in 0..10 {
            let results = on_threads("leave", 3, 64, |rank, coll| {
                coll.send_buffer().unwrap().fill(rank as f32);
                let sum = coll.all_reduce(0, 1.0).map(|r| r.to_vec());
                sum.map_err(|e| e.to_string())
            });
            for result in results {
                assert_eq!(result, Ok(vec![3.0; 64]));
            }
        }
    }

    #[test]
    fn all_reduce_without_a_send_buffer_is_an_error_and_poisons() {
        let job = unique_job("nobuf");
        {
            let mut coll = IceoryxCollective::connect(spec(&job, 0, 1, 4)).unwrap();
            let err = coll.all_reduce(0, 1.0).unwrap_err();
            assert!(
                matches!(err, CollectiveError::NoSendBuffer { rank: 0, step: 0 }),
                "{err}"
            );
            let err = coll.barrier(1).unwrap_err();
            assert!(matches!(err, CollectiveError::Unusable { .. }), "{err}");
        }
        crate::collective::cleanup_job(&job).unwrap();
    }

    #[test]
    fn three_ranks_on_threads_agree_bit_for_bit() {
        let job = unique_job("thr");
        let n = 1000;
        let world = 3;
        let input = |rank: usize, step: u64, i: usize| {
            ((i * 7 + rank * 13 + step as usize) % 101) as f32 * 0.37 - 11.0
        };
        let handles: Vec<_> = (0..world)
            .map(|rank| {
                let job = job.clone();
                std::thread::spawn(move || {
                    let mut coll = IceoryxCollective::connect(spec(&job, rank, world, n)).unwrap();
                    let mut results = Vec::new();
                    for step in 0..4u64 {
                        let buf = coll.send_buffer().unwrap();
                        for (i, x) in buf.iter_mut().enumerate() {
                            *x = input(rank, step, i);
                        }
                        let reduced = coll.all_reduce(step, 0.25).unwrap();
                        results.push(reduced.to_vec());
                    }
                    coll.verify_identical_u64(9, 1234).unwrap();
                    let err = coll.verify_identical_u64(10, rank as u64 / 2).unwrap_err();
                    assert!(matches!(&err, CollectiveError::Diverged { differing, .. } if *differing == vec![2]), "{err}");
                    results
                })
            })
            .collect();
        let results: Vec<Vec<Vec<f32>>> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        for (step, got) in results[0].iter().enumerate() {
            for (i, g) in got.iter().enumerate() {
                let expected = ((input(0, step as u64, i) + input(1, step as u64, i))
                    + input(2, step as u64, i))
                    * 0.25;
                assert_eq!(g.to_bits(), expected.to_bits(), "step {step} index {i}");
            }
        }
        for other in &results[1..] {
            let same = other
                .iter()
                .flatten()
                .map(|x| x.to_bits())
                .eq(results[0].iter().flatten().map(|x| x.to_bits()));
            assert!(same, "every rank must hold the same bits");
        }
        crate::collective::cleanup_job(&job).unwrap();
    }

    /// Runs `body(global rank, collective)` on one thread per rank of `hosts` simulated hosts
    /// of `local` ranks each (one shm job per host, [`ThreadHosts`] between them).
    fn on_hosts<T: Send + 'static>(
        tag: &str,
        hosts: usize,
        local: usize,
        n: usize,
        body: impl Fn(usize, &mut IceoryxCollective) -> T + Send + Sync + 'static,
    ) -> Vec<T> {
        use crate::collective::thread_hosts::ThreadHosts;
        let jobs: Vec<String> = (0..hosts).map(|_| unique_job(tag)).collect();
        let mut ends: Vec<Vec<ThreadHosts>> =
            (0..local).map(|_| ThreadHosts::group(hosts)).collect();
        let body = std::sync::Arc::new(body);
        let mut handles = Vec::new();
        for (h, job) in jobs.iter().enumerate() {
            for (l, group) in ends.iter_mut().enumerate() {
                let end = group.remove(0);
                assert_eq!(end.host(), h);
                let (job, body) = (job.clone(), body.clone());
                handles.push(std::thread::spawn(move || {
                    let mut coll = IceoryxCollective::connect_across_hosts(
                        spec(&job, l, local, n),
                        Box::new(end),
                    )
                    .unwrap();
                    body(h * local + l, &mut coll)
                }));
            }
        }
        let results = handles.into_iter().map(|h| h.join().unwrap()).collect();
        for job in &jobs {
            crate::collective::cleanup_job(job).unwrap();
        }
        results
    }

    /// Inputs whose sums depend on the order of the additions: rank 0 is large (ulp 8), the
    /// others are small.
    fn skewed(rank: usize, step: u64, i: usize) -> f32 {
        if rank == 0 {
            1.0e8 + (i % 3) as f32 * 8.0
        } else {
            ((i * 7 + rank * 13 + step as usize) % 101) as f32 * 0.37 - 3.3
        }
    }

    #[test]
    fn hosts_of_one_rank_equal_one_host_of_as_many_ranks_bit_for_bit() {
        let n = 1000;
        let run = |hosts: usize, local: usize| {
            on_hosts("h1", hosts, local, n, move |g, coll| {
                assert_eq!((coll.rank(), coll.world_size()), (g, hosts * local));
                let mut out = Vec::new();
                for step in 0..3u64 {
                    let buf = coll.send_buffer().unwrap();
                    for (i, x) in buf.iter_mut().enumerate() {
                        *x = skewed(g, step, i);
                    }
                    out.push(coll.all_reduce(step, 0.25).unwrap().to_vec());
                }
                let gathered = coll.all_gather_u64(3, 10 + g as u64).unwrap();
                coll.barrier(4).unwrap();
                (out, gathered)
            })
        };
        let across = run(3, 1);
        let one_host = run(1, 3);
        for (rank, (got, gathered)) in across.iter().enumerate() {
            assert_eq!(
                gathered,
                &vec![10, 11, 12],
                "rank {rank} gathers in global rank order"
            );
            let same = got.iter().flatten().map(|x| x.to_bits()).eq(one_host[0]
                .0
                .iter()
                .flatten()
                .map(|x| x.to_bits()));
            assert!(
                same,
                "rank {rank}: 3 hosts × 1 must equal 1 host × 3 bit for bit"
            );
        }
    }

    #[test]
    fn two_hosts_of_two_ranks_add_per_host_then_in_host_order() {
        let n = 700;
        let results = on_hosts("h2", 2, 2, n, move |g, coll| {
            let buf = coll.send_buffer().unwrap();
            for (i, x) in buf.iter_mut().enumerate() {
                *x = skewed(g, 0, i);
            }
            let reduced = coll.all_reduce(0, 0.5).unwrap().to_vec();
            // rank 3 disagrees: verification names it from every host
            let err = coll.verify_identical_u64(1, u64::from(g == 3)).unwrap_err();
            assert!(
                matches!(&err, CollectiveError::Diverged { differing, .. } if *differing == vec![3]),
                "{err}"
            );
            reduced
        });
        let x = |r: usize, i: usize| skewed(r, 0, i);
        let mut reassociated = 0;
        for (i, _) in results[0].iter().enumerate() {
            let per_host = ((x(0, i) + x(1, i)) + (x(2, i) + x(3, i))) * 0.5;
            let flat = (((x(0, i) + x(1, i)) + x(2, i)) + x(3, i)) * 0.5;
            for (rank, r) in results.iter().enumerate() {
                assert_eq!(r[i].to_bits(), per_host.to_bits(), "rank {rank} index {i}");
            }
            assert!(
                (per_host - flat).abs() <= 8.0,
                "index {i}: {per_host} vs {flat}"
            );
            reassociated += usize::from(per_host.to_bits() != flat.to_bits());
        }
        assert!(
            reassociated > 0,
            "the inputs must make the association visible"
        );
    }

    #[test]
    fn a_host_outside_the_hosts_is_refused() {
        use crate::collective::thread_hosts::ThreadHosts;
        let mut end = ThreadHosts::group(1).remove(0);
        end.host_override(3);
        let err = IceoryxCollective::connect_across_hosts(
            spec(&unique_job("bad"), 0, 1, 4),
            Box::new(end),
        )
        .unwrap_err();
        assert!(
            err.to_string()
                .contains("host must be below the number of hosts 1, got 3"),
            "{err}"
        );
    }

    #[test]
    fn a_missing_rank_is_named_after_the_connect_timeout() {
        let job = unique_job("miss");
        let spec = JobSpec {
            connect_timeout: Duration::from_millis(300),
            ..spec(&job, 0, 3, 8)
        };
        let err = IceoryxCollective::connect(spec).unwrap_err();
        assert!(
            matches!(&err, CollectiveError::RendezvousTimeout { missing, .. } if *missing == vec![1, 2]),
            "{err}"
        );
        assert!(err.to_string().contains("rank(s) 1 and 2"), "{err}");
        crate::collective::cleanup_job(&job).unwrap();
    }

    #[test]
    fn ranks_with_different_buffer_lengths_are_rejected() {
        let job = unique_job("shape");
        let attempts: Vec<_> = [8usize, 9]
            .into_iter()
            .enumerate()
            .map(|(rank, n)| {
                let job = job.clone();
                std::thread::spawn(move || {
                    let spec = JobSpec {
                        connect_timeout: Duration::from_secs(2),
                        ..spec(&job, rank, 2, n)
                    };
                    IceoryxCollective::connect(spec).map(|_| ()).unwrap_err()
                })
            })
            .collect();
        let errors: Vec<CollectiveError> =
            attempts.into_iter().map(|h| h.join().unwrap()).collect();
        let mismatches = errors
            .iter()
            .filter(|e| matches!(e, CollectiveError::ShapeMismatch { .. }))
            .count();
        assert_eq!(
            mismatches, 1,
            "the later rank must see the mismatch: {errors:?}"
        );
        let msg = errors
            .iter()
            .find(|e| matches!(e, CollectiveError::ShapeMismatch { .. }))
            .unwrap()
            .to_string();
        assert!(
            msg.contains("created with a different world_size or buffer length"),
            "{msg}"
        );
        crate::collective::cleanup_job(&job).unwrap();
    }
}
