//! The iceoryx2 services and ports of one rank of a job, and the rendezvous that waits for all
//! ranks to create theirs. Used by [`IceoryxCollective::connect`](super::IceoryxCollective::connect).

use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{
    BackpressureAction, BackpressureInfo, DegradationAction, DegradationCause, DegradationInfo,
};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::event::PortFactory as EventService;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;

use crate::collective::chunk_layout::ChunkLayout;
use crate::collective::error::{CollectiveError, CollectiveOp};
use crate::collective::job_resources::service_name;
use crate::collective::job_spec::JobSpec;

pub(super) type Ipc = ipc::Service;
pub(super) type DataService = PubSubService<Ipc, [f32], u64>;
pub(super) type DataPublisher = Publisher<Ipc, [f32], u64>;
pub(super) type DataSubscriber = Subscriber<Ipc, [f32], u64>;
pub(super) type DataSample = Sample<Ipc, [f32], u64>;
pub(super) type DataSampleMut = SampleMut<Ipc, [f32], u64>;
pub(super) type ControlService = PubSubService<Ipc, ControlMessage, ()>;
pub(super) type ControlPublisher = Publisher<Ipc, ControlMessage, ()>;
pub(super) type ControlSubscriber = Subscriber<Ipc, ControlMessage, ()>;

/// Alignment of every payload (one cache line; iceoryx2's default for `[f32]` is 4 bytes).
pub(super) const PAYLOAD_ALIGNMENT: usize = 64;
/// Samples preallocated per data publisher: two are in flight at most (see the module docs),
/// one spare. The segment is a sparse file, so only chunks in use cost memory.
pub(super) const DATA_SAMPLES_PREALLOCATED: usize = 3;
/// Queue depth of the data subscribers (lock-step keeps at most one sample queued).
pub(super) const DATA_QUEUE: usize = 2;
/// Queue depth of the control subscribers (back-to-back barriers can queue two messages).
pub(super) const CONTROL_QUEUE: usize = 4;
/// How many times a service open that iceoryx2 calls transient (a service being torn down or
/// created by someone else) is retried, 10 ms apart.
pub(super) const OPEN_RETRIES: usize = 100;

/// A barrier or all-gather message.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("MomadCollectiveControl")]
pub(super) struct ControlMessage {
    pub(super) step: u64,
    pub(super) op: u64,
    pub(super) value: u64,
}

pub(super) fn op_code(op: CollectiveOp) -> u64 {
    match op {
        CollectiveOp::AllReduce => 0,
        CollectiveOp::Barrier => 1,
        CollectiveOp::AllGather => 2,
    }
}

pub(super) fn op_from_code(code: u64) -> Option<CollectiveOp> {
    match code {
        0 => Some(CollectiveOp::AllReduce),
        1 => Some(CollectiveOp::Barrier),
        2 => Some(CollectiveOp::AllGather),
        _ => None,
    }
}

/// The services of every rank of the job, indexed by rank.
pub(super) struct JobServices {
    pub(super) grad: Vec<DataService>,
    pub(super) red: Vec<DataService>,
    pub(super) ctl: Vec<ControlService>,
    pub(super) wake: Vec<EventService<Ipc>>,
}

/// This rank's ports.
pub(super) struct JobPorts {
    pub(super) grad_subs: Vec<DataSubscriber>,
    pub(super) red_subs: Vec<DataSubscriber>,
    pub(super) ctl_subs: Vec<ControlSubscriber>,
    pub(super) notifiers: Vec<Notifier<Ipc>>,
    pub(super) grad_pub: DataPublisher,
    pub(super) red_pub: DataPublisher,
    pub(super) ctl_pub: ControlPublisher,
    pub(super) listener: Listener<Ipc>,
}

/// Opens the job's services and creates this rank's ports; used only by `connect`.
pub(super) struct ServiceOpener<'a> {
    pub(super) node: &'a Node<Ipc>,
    pub(super) spec: &'a JobSpec,
}

impl ServiceOpener<'_> {
    fn setup(&self, action: String, detail: String) -> CollectiveError {
        CollectiveError::Setup {
            rank: self.spec.rank,
            job_id: self.spec.job_id.clone(),
            action,
            detail,
        }
    }

    /// Classifies an iceoryx2 failure on service `name`: a full service means another job holds
    /// this id, incompatible attributes or limits mean the ranks disagree on the job's shape.
    fn classify(&self, name: &str, action: String, detail: String) -> CollectiveError {
        let spec = self.spec;
        if detail.contains("Exceeds") {
            CollectiveError::JobInUse {
                rank: spec.rank,
                job_id: spec.job_id.clone(),
                service: name.to_string(),
                detail,
            }
        } else if detail.contains("IncompatibleAttributes")
            || detail.contains("DoesNotSupportRequested")
        {
            CollectiveError::ShapeMismatch {
                rank: spec.rank,
                job_id: spec.job_id.clone(),
                service: name.to_string(),
                world_size: spec.world_size,
                n_floats: spec.n_floats,
            }
        } else {
            self.setup(action, detail)
        }
    }

    fn open_error(&self, name: &str, err: impl std::fmt::Debug) -> CollectiveError {
        self.classify(name, format!("open service {name}"), format!("{err:?}"))
    }

    /// Retries `open` while iceoryx2 reports a transient state.
    fn open_with_retry<T, E: std::fmt::Debug>(
        &self,
        name: &str,
        mut open: impl FnMut() -> Result<T, E>,
    ) -> Result<T, CollectiveError> {
        let mut attempt = 0;
        loop {
            match open() {
                Ok(service) => return Ok(service),
                Err(err) => {
                    let detail = format!("{err:?}");
                    let transient = [
                        "IsMarkedForDestruction",
                        "SystemInFlux",
                        "HangsInCreation",
                        "IsBeingCreated",
                    ]
                    .iter()
                    .any(|k| detail.contains(k));
                    if !transient || attempt >= OPEN_RETRIES {
                        return Err(self.open_error(name, err));
                    }
                    attempt += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
        }
    }

    fn service_label(&self, name: &str) -> Result<ServiceName, CollectiveError> {
        ServiceName::new(name)
            .map_err(|e| self.setup(format!("name service {name:?}"), format!("{e:?}")))
    }

    fn attributes(&self) -> Result<AttributeVerifier, CollectiveError> {
        let world = self.spec.world_size.to_string();
        let floats = self.spec.n_floats.to_string();
        let define = |v: AttributeVerifier,
                      key: &str,
                      value: &str|
         -> Result<AttributeVerifier, CollectiveError> {
            let bad = |e: &dyn std::fmt::Debug| {
                self.setup(format!("define service attribute {key}"), format!("{e:?}"))
            };
            let key_label = key.try_into().map_err(|e| bad(&e))?;
            let value_label = value.try_into().map_err(|e| bad(&e))?;
            v.require(&key_label, &value_label).map_err(|e| bad(&e))
        };
        let verifier = define(AttributeVerifier::new(), "momad.world_size", &world)?;
        define(verifier, "momad.n_floats", &floats)
    }

    fn open_data(
        &self,
        kind: &str,
        rank: usize,
        verifier: &AttributeVerifier,
    ) -> Result<DataService, CollectiveError> {
        let name = service_name(&self.spec.job_id, kind, rank);
        let label = self.service_label(&name)?;
        let world = self.spec.world_size;
        let alignment = Alignment::new(PAYLOAD_ALIGNMENT).ok_or_else(|| {
            self.setup(
                format!("align the payload of {name}"),
                format!("{PAYLOAD_ALIGNMENT} is not a power of two"),
            )
        })?;
        self.open_with_retry(&name, || {
            self.node
                .service_builder(&label)
                .publish_subscribe::<[f32]>()
                .user_header::<u64>()
                .max_publishers(1)
                .max_subscribers(world)
                .max_nodes(world)
                .subscriber_max_buffer_size(DATA_QUEUE)
                .subscriber_max_borrowed_samples(DATA_QUEUE)
                .history_size(0)
                .enable_safe_overflow(false)
                .payload_alignment(alignment)
                .open_or_create_with_attributes(verifier)
        })
    }

    fn open_control(
        &self,
        rank: usize,
        verifier: &AttributeVerifier,
    ) -> Result<ControlService, CollectiveError> {
        let name = service_name(&self.spec.job_id, "ctl", rank);
        let label = self.service_label(&name)?;
        let world = self.spec.world_size;
        self.open_with_retry(&name, || {
            self.node
                .service_builder(&label)
                .publish_subscribe::<ControlMessage>()
                .max_publishers(1)
                .max_subscribers(world)
                .max_nodes(world)
                .subscriber_max_buffer_size(CONTROL_QUEUE)
                .subscriber_max_borrowed_samples(2)
                .history_size(0)
                .enable_safe_overflow(false)
                .open_or_create_with_attributes(verifier)
        })
    }

    fn open_wake(
        &self,
        rank: usize,
        verifier: &AttributeVerifier,
    ) -> Result<EventService<Ipc>, CollectiveError> {
        let name = service_name(&self.spec.job_id, "wake", rank);
        let label = self.service_label(&name)?;
        let world = self.spec.world_size;
        self.open_with_retry(&name, || {
            self.node
                .service_builder(&label)
                .event()
                .max_listeners(1)
                .max_notifiers((world - 1).max(1))
                .max_nodes(world)
                .open_or_create_with_attributes(verifier)
        })
    }

    pub(super) fn open_all(&self) -> Result<JobServices, CollectiveError> {
        let verifier = self.attributes()?;
        let world = self.spec.world_size;
        let mut services = JobServices {
            grad: Vec::new(),
            red: Vec::new(),
            ctl: Vec::new(),
            wake: Vec::new(),
        };
        for s in 0..world {
            services.grad.push(self.open_data("grad", s, &verifier)?);
            services.red.push(self.open_data("red", s, &verifier)?);
            services.ctl.push(self.open_control(s, &verifier)?);
            services.wake.push(self.open_wake(s, &verifier)?);
        }
        Ok(services)
    }

    /// Creates the subscribers and notifiers first and this rank's own publishers and listener
    /// last, so that "rank s has its publishers" implies "rank s has all its ports".
    pub(super) fn create_ports(
        &self,
        services: &JobServices,
        layout: &ChunkLayout,
    ) -> Result<JobPorts, CollectiveError> {
        let world = self.spec.world_size;
        let rank = self.spec.rank;
        let port_err =
            |port: &str, kind: &str, s: usize, e: &dyn std::fmt::Debug| -> CollectiveError {
                let name = service_name(&self.spec.job_id, kind, s);
                self.classify(
                    &name,
                    format!("create its {port} on service {name}"),
                    format!("{e:?}"),
                )
            };
        let degrade = |_: DegradationCause, _: &DegradationInfo| DegradationAction::DegradeAndFail;

        let mut grad_subs = Vec::with_capacity(world);
        let mut red_subs = Vec::with_capacity(world);
        let mut ctl_subs = Vec::with_capacity(world);
        let mut notifiers = Vec::with_capacity(world.saturating_sub(1));
        for s in 0..world {
            grad_subs.push(
                services.grad[s]
                    .subscriber_builder()
                    .buffer_size(DATA_QUEUE)
                    .set_degradation_handler(degrade)
                    .create()
                    .map_err(|e| port_err("subscriber", "grad", s, &e))?,
            );
            red_subs.push(
                services.red[s]
                    .subscriber_builder()
                    .buffer_size(DATA_QUEUE)
                    .set_degradation_handler(degrade)
                    .create()
                    .map_err(|e| port_err("subscriber", "red", s, &e))?,
            );
            ctl_subs.push(
                services.ctl[s]
                    .subscriber_builder()
                    .buffer_size(CONTROL_QUEUE)
                    .create()
                    .map_err(|e| port_err("subscriber", "ctl", s, &e))?,
            );
            if s != rank {
                notifiers.push(
                    services.wake[s]
                        .notifier_builder()
                        .create()
                        .map_err(|e| port_err("notifier", "wake", s, &e))?,
                );
            }
        }

        let timeout = self.spec.timeout;
        let give_up_after_timeout = move |info: &BackpressureInfo| {
            if info.elapsed_time > timeout {
                BackpressureAction::DiscardDataAndFail
            } else {
                BackpressureAction::Retry
            }
        };
        let data_publisher = |service: &DataService, max_len: usize, kind: &str| {
            service
                .publisher_builder()
                .initial_max_slice_len(max_len.max(1))
                .allocation_strategy(AllocationStrategy::Static)
                .max_loaned_samples(1)
                .override_sample_preallocation(|_| DATA_SAMPLES_PREALLOCATED)
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(give_up_after_timeout)
                .set_degradation_handler(degrade)
                .create()
                .map_err(|e| port_err("publisher", kind, rank, &e))
        };
        let grad_pub = data_publisher(&services.grad[rank], self.spec.n_floats, "grad")?;
        let red_pub = data_publisher(&services.red[rank], layout.max_chunk_len(), "red")?;
        let ctl_pub = services.ctl[rank]
            .publisher_builder()
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(give_up_after_timeout)
            .create()
            .map_err(|e| port_err("publisher", "ctl", rank, &e))?;
        let listener = services.wake[rank]
            .listener_builder()
            .create()
            .map_err(|e| port_err("listener", "wake", rank, &e))?;
        Ok(JobPorts {
            grad_subs,
            red_subs,
            ctl_subs,
            notifiers,
            grad_pub,
            red_pub,
            ctl_pub,
            listener,
        })
    }

    /// Attaches every subscriber to its publisher (mapping the publisher's data segment) and
    /// every notifier to its listener, right after the rendezvous.
    ///
    /// iceoryx2 attaches a subscriber lazily, on its first `receive`. A rank that sends its last
    /// message and exits before a peer first received from it would then take the message with it
    /// (the publisher's segment is gone before the peer maps it). Attached up front, the peer keeps
    /// the connection and its undelivered data after the publisher left.
    pub(super) fn attach(&self, ports: &JobPorts) -> Result<(), CollectiveError> {
        let world = self.spec.world_size;
        let failed = |kind: &str, s: usize, e: &dyn std::fmt::Debug| {
            let name = service_name(&self.spec.job_id, kind, s);
            self.setup(
                format!("attach to the publisher of service {name}"),
                format!("{e:?}"),
            )
        };
        for s in 0..world {
            ports.grad_subs[s]
                .update_connections()
                .map_err(|e| failed("grad", s, &e))?;
            ports.red_subs[s]
                .update_connections()
                .map_err(|e| failed("red", s, &e))?;
            ports.ctl_subs[s]
                .update_connections()
                .map_err(|e| failed("ctl", s, &e))?;
        }
        for notifier in &ports.notifiers {
            notifier
                .update_connections()
                .map_err(|e| failed("wake", self.spec.rank, &e))?;
        }
        Ok(())
    }

    /// Waits until every rank has created its publishers and listener; returns every rank's
    /// node id (from the publisher of its `grad` service).
    pub(super) fn rendezvous(
        &self,
        services: &JobServices,
    ) -> Result<Vec<UniqueNodeId>, CollectiveError> {
        let world = self.spec.world_size;
        let present = |s: usize| {
            services.grad[s].dynamic_config().number_of_publishers() == 1
                && services.red[s].dynamic_config().number_of_publishers() == 1
                && services.ctl[s].dynamic_config().number_of_publishers() == 1
                && services.wake[s].dynamic_config().number_of_listeners() == 1
        };
        let start = Instant::now();
        let mut pause = Duration::from_micros(200);
        loop {
            let missing: Vec<usize> = (0..world).filter(|s| !present(*s)).collect();
            if missing.is_empty() {
                break;
            }
            let waited = start.elapsed();
            if waited >= self.spec.connect_timeout {
                return Err(CollectiveError::RendezvousTimeout {
                    observer: self.spec.rank,
                    job_id: self.spec.job_id.clone(),
                    missing,
                    waited,
                });
            }
            std::thread::sleep(pause);
            pause = (pause * 2).min(Duration::from_millis(10));
        }
        let mut peers = Vec::with_capacity(world);
        for (s, service) in services.grad.iter().enumerate() {
            let mut id = None;
            service.dynamic_config().list_publishers(|details| {
                id = Some(details.node_id);
                CallbackProgression::Stop
            });
            peers.push(id.ok_or_else(|| {
                self.setup(
                    format!("find the node of rank {s}"),
                    "its publisher vanished".into(),
                )
            })?);
        }
        Ok(peers)
    }
}
