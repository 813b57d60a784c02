//! The worker process (`momad worker …`, started by the coordinator): reads its inputs from the
//! run directory, builds the model replica, joins the control plane and the collective, and runs
//! the step loop. Exit codes: 0 finished or stopped, 1 failed (reported to the coordinator),
//! 3 the coordinator disappeared, 143 terminated by a user's SIGTERM.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use burn::prelude::*;
use momad_model::{AnchorSet, MomadModelConfig, PerceptionConfig};

use crate::backend_device::DeviceChoice;
use crate::checkpoint::{self, MissingParams};
use crate::collective::{
    BridgeInterHost, ChunkLayout, CollectiveError, IceoryxCollective, JobSpec, bridge_job_id,
    default_runtime_dir, job_config, launch_id,
};
use crate::config::WorkerConfig;
use crate::control::{Heartbeat, WorkerEvent, WorkerPort};
use crate::momad_workload::MomadWorkload;
use crate::params::assign_deterministic_ids;
use crate::plan::ShardPlan;
use crate::run_dir::RunDir;
use crate::runner::{self, WorkerContext, WorkerFailure};
use crate::worker_error::WorkerError;

/// How long a failing worker keeps its control port open after reporting the failure.
pub const FAILURE_LINGER: Duration = Duration::from_millis(500);

/// Command-line arguments of a worker.
#[derive(Debug, Clone)]
pub struct WorkerArgs {
    /// Run directory (holds `worker.json`, `plan.json`, `anchors.json`).
    pub run_dir: PathBuf,
    /// Rank (global: among the workers of every host).
    pub rank: usize,
    /// Workers in the job (on every host).
    pub world_size: usize,
    /// iceoryx2 job id of this host's workers.
    pub job_id: String,
    /// Hosts of the job (1 on one host; `momad train --launcher mpi` runs more): each holds
    /// `world_size / hosts` workers, and host `h` the ranks `h · L ..` of them.
    pub hosts: usize,
    /// This worker's host, `0..hosts`.
    pub host: usize,
    /// Resume from the newest checkpoint.
    pub resume: bool,
    /// Stop (with a checkpoint) after this many steps.
    pub stop_after: Option<u64>,
}

impl WorkerArgs {
    /// Workers on each host.
    pub fn local_size(&self) -> usize {
        self.world_size / self.hosts.max(1)
    }

    /// This worker's rank among its host's workers (its rank in the host's shared-memory job).
    pub fn local_rank(&self) -> usize {
        self.rank.saturating_sub(self.host * self.local_size())
    }

    /// Checks that the hosts split the job evenly and that this rank is on its host.
    ///
    /// # Errors
    /// [`WorkerError::Placement`] naming the numbers.
    pub fn check_placement(&self) -> Result<(), WorkerError> {
        let l = self.local_size();
        let ok = self.hosts >= 1
            && self.host < self.hosts
            && self.world_size % self.hosts == 0
            && (self.host * l..(self.host + 1) * l).contains(&self.rank);
        if ok {
            Ok(())
        } else {
            Err(WorkerError::Placement {
                rank: self.rank,
                world: self.world_size,
                host: self.host,
                hosts: self.hosts,
            })
        }
    }
}

/// Length of the job's all-reduce for `cfg`'s model at `world` workers: the flattened
/// parameters and the tail of loss terms and flags. The multi-host agent sizes its bridges with
/// it before any worker starts (the model is built on flex: the layout is the same on every
/// backend).
///
/// # Errors
/// When the model cannot be built from `cfg`.
pub fn collective_floats(
    cfg: &WorkerConfig,
    anchors: Option<&AnchorSet>,
    world: usize,
) -> Result<usize, WorkerError> {
    // With autodiff, as the workers build it: the layout holds the trainable parameters.
    let model = build_model(cfg, anchors, &Device::flex().autodiff())?;
    Ok(crate::params::ParamLayout::of(&model).total() + runner::tail_len(world))
}

/// Test hook: `MOMAD_INJECT_NONFINITE="step:rank,step:rank"` (1-based steps) replaces the local
/// loss of those ranks at those steps by NaN.
fn injected_faults() -> Vec<(u64, usize)> {
    std::env::var("MOMAD_INJECT_NONFINITE")
        .ok()
        .map(|v| {
            v.split(',')
                .filter_map(|p| {
                    let (s, r) = p.split_once(':')?;
                    Some((
                        s.trim().parse::<u64>().ok()?.checked_sub(1)?,
                        r.trim().parse().ok()?,
                    ))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Test hook: `MOMAD_INJECT_HANG="step:rank"` (1-based step) makes that rank's main thread hang
/// inside that step (the heartbeat thread keeps running), for the coordinator's step watchdog.
fn injected_hang() -> Option<(u64, usize)> {
    let v = std::env::var("MOMAD_INJECT_HANG").ok()?;
    let (s, r) = v.split_once(':')?;
    Some((
        s.trim().parse::<u64>().ok()?.checked_sub(1)?,
        r.trim().parse().ok()?,
    ))
}

/// Builds the model replica exactly as every rank does (seeded, deterministic parameter ids):
/// perception only for `train.stage = 1`, perception plus the motion–planning head of
/// `[planner]` for stage 2.
///
/// # Errors
/// A bad anchor set; on a backend other than flex, the copy of the flex initialisation.
pub fn build_model(
    cfg: &WorkerConfig,
    anchors: Option<&AnchorSet>,
    device: &Device,
) -> Result<momad_model::MomadModel, WorkerError> {
    let init = |device: &Device| -> Result<momad_model::MomadModel, WorkerError> {
        device.seed(cfg.train.seed);
        let perception = PerceptionConfig::new(cfg.model.clone(), anchors)?;
        let planner = cfg.stage()?.planner().cloned();
        Ok(assign_deterministic_ids(
            MomadModelConfig {
                perception,
                planner,
            }
            .init(device),
        ))
    };
    if cfg.train.device == DeviceChoice::Flex {
        return init(device);
    }
    // Other backends draw other random numbers: initialise on flex and copy the values over, so
    // that one seed gives the same initial weights on every backend.
    let host = checkpoint::named_params(&init(&Device::flex())?);
    let (model, _) = checkpoint::load_named(
        init(device)?,
        &host,
        MissingParams::Error,
        Path::new("the flex initialisation"),
    )?;
    Ok(model)
}

pub(crate) fn setup(
    args: &WorkerArgs,
) -> Result<(WorkerConfig, ShardPlan, Option<AnchorSet>), WorkerError> {
    args.check_placement()?;
    let (cfg, anchors) = read_inputs(&args.run_dir)?;
    let plan = ShardPlan::load(&args.run_dir)?;
    if plan.world_size != args.world_size {
        return Err(WorkerError::PlanWorldSize {
            plan: plan.world_size,
            job: args.world_size,
        });
    }
    Ok((cfg, plan, anchors))
}

/// Reads the run directory's `worker.json` and, when present, `anchors.json`.
///
/// # Errors
/// A missing or malformed file, naming it.
pub fn read_inputs(run_dir: &Path) -> Result<(WorkerConfig, Option<AnchorSet>), WorkerError> {
    let run = RunDir::new(run_dir);
    let cfg: WorkerConfig = checkpoint::read_json(&run.worker_config())?;
    let anchors_path = run.anchors();
    let anchors = if anchors_path.exists() {
        Some(AnchorSet::read(&anchors_path)?)
    } else {
        None
    };
    Ok((cfg, anchors))
}

/// The worker's control plane: its event port to the coordinator and its heartbeat. A failure is
/// logged, and once the port exists also reported on it (the coordinator otherwise sees only the
/// process exit); `None` then.
pub(crate) fn open_control(
    args: &WorkerArgs,
    heartbeat_interval_s: f64,
) -> Option<(WorkerPort, Heartbeat)> {
    let rank = args.rank;
    // Before any shared resource exists: a SIGTERM (the coordinator's death signal) must find
    // the handler that leaves the job cleanly.
    let sigterm = crate::control::register_sigterm()
        .map_err(|e| tracing::error!(rank, "cannot install the SIGTERM handler: {e}"))
        .ok()?;
    let iox = job_config(&default_runtime_dir(), &args.job_id)
        .map_err(|e| tracing::error!(rank, "iceoryx2 config: {e}"))
        .ok()?;
    let port = WorkerPort::open(&iox, &args.job_id, args.local_size(), rank)
        .map_err(|e| tracing::error!(rank, "{e}"))
        .ok()?;
    match Heartbeat::start(
        &iox,
        &args.job_id,
        args.local_size(),
        rank,
        args.local_rank(),
        Duration::from_secs_f64(heartbeat_interval_s),
        Duration::from_secs(5),
        sigterm,
    ) {
        Ok(heartbeat) => Some((port, heartbeat)),
        Err(e) => {
            tracing::error!(rank, "{e}");
            port.send_final(
                &WorkerEvent::Failed {
                    rank,
                    step: 0,
                    message: e.to_string(),
                },
                FAILURE_LINGER,
            );
            None
        }
    }
}

/// How the training loop joins the all-reduce: this host's shared-memory job, and with several
/// hosts the bridge to the agent that runs the leg between hosts
/// ([`crate::collective::BridgeInterHost`]).
fn connect_collective(
    args: &WorkerArgs,
    timeout_s: f64,
) -> impl FnOnce(usize) -> Result<IceoryxCollective, CollectiveError> {
    let (job, local, local_size) = (args.job_id.clone(), args.local_rank(), args.local_size());
    let (host, hosts) = (args.host, args.hosts);
    let timeout = Duration::from_secs_f64(timeout_s);
    move |n_floats: usize| {
        let with_timeouts = |mut spec: JobSpec| {
            spec.timeout = timeout;
            spec.connect_timeout = timeout.max(Duration::from_secs(60));
            spec
        };
        let spec = with_timeouts(JobSpec::new(job.clone(), local, local_size, n_floats));
        if hosts <= 1 {
            return IceoryxCollective::connect(spec);
        }
        let chunk = ChunkLayout::new(n_floats, local_size).chunk(local).len();
        let pair = with_timeouts(JobSpec::new(bridge_job_id(&job, local), 0, 2, chunk));
        let leg = BridgeInterHost::connect(&pair, host, hosts)?;
        IceoryxCollective::connect_across_hosts(spec, Box::new(leg))
    }
}

/// Runs a worker to the end; returns its exit code.
pub fn main(args: &WorkerArgs) -> ExitCode {
    let rank = args.rank;
    let (cfg, plan, anchors) = match setup(args) {
        Ok(x) => x,
        Err(e) => {
            tracing::error!(rank, "{e}");
            return ExitCode::from(1);
        }
    };
    let Some((port, heartbeat)) = open_control(args, cfg.comm.heartbeat_interval_s) else {
        return ExitCode::from(1);
    };
    let report = |step: u64, message: String| {
        tracing::error!(rank, step = step + 1, "{message}");
        port.send_final(
            &WorkerEvent::Failed {
                rank,
                step,
                message,
            },
            FAILURE_LINGER,
        );
        ExitCode::from(1)
    };
    let device = match cfg.train.device.device(rank, &cfg.train.gpus) {
        Ok(d) => d.autodiff(),
        Err(e) => return report(0, e.to_string()),
    };
    let source: Arc<dyn momad_dataloader::source::FrameSource> =
        match momad_dataloader::split_source::open_split(&cfg.data, &cfg.data.train_split) {
            Ok(s) => Arc::from(s),
            Err(source) => {
                let e = WorkerError::OpenSplit {
                    split: format!("{} (training)", cfg.data.train_split),
                    source,
                };
                return report(0, e.to_string());
            }
        };
    if let Err(e) = plan.check_samples(source.samples()) {
        return report(0, e.to_string());
    }
    let model = match build_model(&cfg, anchors.as_ref(), &device) {
        Ok(m) => m,
        Err(e) => return report(0, e.to_string()),
    };
    let planner = match cfg.stage() {
        Ok(stage) => stage.planner().cloned(),
        Err(e) => return report(0, WorkerError::from(e).to_string()),
    };
    let mut workload = MomadWorkload::new(
        cfg.model.clone(),
        planner,
        &cfg.data,
        source,
        plan.slots_of(rank),
        device.clone(),
        cfg.train.seed,
    );
    let ctx = WorkerContext {
        run_dir: args.run_dir.clone(),
        rank,
        train: &cfg.train,
        comm: &cfg.comm,
        plan: &plan,
        device,
        resume: args.resume,
        inject_nonfinite: injected_faults(),
        stop_after: args.stop_after,
        job_id: if args.hosts > 1 {
            launch_id(&args.job_id, args.host).to_string()
        } else {
            args.job_id.clone()
        },
        inject_hang: injected_hang(),
    };
    let connect = connect_collective(args, cfg.comm.collective_timeout_s);
    let result = runner::run(&ctx, &mut workload, model, connect, &port, &heartbeat);
    drop(workload);
    match result {
        Ok(hash) => {
            tracing::info!(rank, params_hash = format!("{hash:016x}"), "finished");
            ExitCode::SUCCESS
        }
        Err(WorkerFailure::Stopped(step)) => {
            tracing::info!(rank, step, "stopped by the coordinator");
            ExitCode::SUCCESS
        }
        Err(WorkerFailure::CoordinatorGone) => {
            tracing::error!(rank, "the coordinator is gone; exiting");
            ExitCode::from(3)
        }
        Err(WorkerFailure::Failed { step, error }) => report(step, error.to_string()),
    }
}
