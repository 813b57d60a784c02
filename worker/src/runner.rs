//! The worker's step loop: stream sampler → forward/backward ([`Workload`]) → one all-reduce of
//! gradients, loss terms and per-rank non-finite flags → skip or clip → identical AdamW step →
//! report → periodic parameter-hash check and checkpoint. Every rank runs the same loop; they stay
//! bit-identical because they apply the same reduced buffer in the same order.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use burn::optim::GradientsParams;
use burn::prelude::*;
use momad_dataloader::stream::{StreamSampler, StreamState};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, MissingParams};
use crate::collective::{Collective, CollectiveError};
use crate::config::{CommConfig, TrainConfig};
use crate::control::{Command, Heartbeat, Phase, StepReport, StepTimings, WorkerEvent, WorkerPort};
use crate::optim::{GroupedAdamW, clip_global_norm, learning_rate};
use crate::params::{ParamLayout, params_hash};
use crate::plan::ShardPlan;
use crate::worker_error::WorkerError;
use crate::workload::{LocalLoss, Workload};

/// The run state stored in `state.json` of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Steps completed (the step the run resumes at).
    pub step: u64,
    /// Sampler position after those steps.
    pub stream: StreamState,
    /// Consecutive skipped steps at that point.
    pub nonfinite_streak: u32,
    /// Skipped steps so far.
    pub skipped_total: u64,
    /// Hash of the parameters at that point.
    pub params_hash: u64,
    /// Workers of the run that wrote it.
    pub world_size: usize,
    /// Slots per worker of that run.
    pub batch: usize,
    /// Training seed.
    pub seed: u64,
    /// Backend that wrote it (checkpoints load on any backend; older ones were all flex).
    #[serde(default)]
    pub device: crate::backend_device::DeviceChoice,
}

/// How a worker ended.
#[derive(Debug, thiserror::Error)]
pub enum WorkerFailure {
    /// Stopped by the coordinator (after writing a checkpoint).
    #[error("stopped by the coordinator at step {0}")]
    Stopped(u64),
    /// The coordinator disappeared.
    #[error("the coordinator is gone")]
    CoordinatorGone,
    /// Anything else.
    #[error("{error}")]
    Failed {
        /// Step it happened at (0-based index).
        step: u64,
        /// What happened.
        error: WorkerError,
    },
}

fn fail(step: u64, error: impl Into<WorkerError>) -> WorkerFailure {
    WorkerFailure::Failed {
        step,
        error: error.into(),
    }
}

/// Where and who this worker is.
pub struct WorkerContext<'a> {
    /// Run directory.
    pub run_dir: PathBuf,
    /// Rank.
    pub rank: usize,
    /// Training section.
    pub train: &'a TrainConfig,
    /// Communication section.
    pub comm: &'a CommConfig,
    /// The plan.
    pub plan: &'a ShardPlan,
    /// Device (autodiff).
    pub device: Device,
    /// Resume from the newest checkpoint.
    pub resume: bool,
    /// Test hook: `(step, rank)` pairs where the local loss is replaced by NaN.
    pub inject_nonfinite: Vec<(u64, usize)>,
    /// Stop (with a checkpoint) once this many steps are done, before `train.steps`.
    pub stop_after: Option<u64>,
    /// Id of this launch, the same on every host (names the checkpoint's temporary folder).
    pub job_id: String,
    /// Test hook: `(step, rank)` where the main thread hangs inside the step, for the
    /// coordinator's step watchdog.
    pub inject_hang: Option<(u64, usize)>,
}

/// Most named loss terms a workload may report per step.
pub const MAX_TERMS: usize = 128;

/// Number of floats after the gradients in the collective buffer: loss total, [`MAX_TERMS`]
/// term slots, one non-finite flag per rank, and the stop flag (non-zero when any rank received
/// a stop command before this step's all-reduce, so every rank stops after the same step).
pub fn tail_len(world: usize) -> usize {
    1 + MAX_TERMS + world + 1
}

/// Index of the stop flag in the tail.
fn stop_slot(world: usize) -> usize {
    1 + MAX_TERMS + world
}

/// Runs the training loop to the end (or until stopped/failed): per step, the controls, the
/// local forward/backward, one all-reduce, the update ([`apply_update`]), the report, then the
/// parameter check and checkpoint ([`end_of_step`]).
///
/// `connect` is called once with the buffer length to join the collective.
///
/// # Errors
/// [`WorkerFailure`]: the reason, to report to the coordinator.
pub fn run<W: Workload, C: Collective>(
    ctx: &WorkerContext<'_>,
    workload: &mut W,
    model: W::Model,
    connect: impl FnOnce(usize) -> Result<C, CollectiveError>,
    port: &WorkerPort,
    heartbeat: &Heartbeat,
) -> Result<u64, WorkerFailure> {
    let cfg = ctx.train;
    let world = ctx.plan.world_size;
    let rank = ctx.rank;
    let mut sampler: StreamSampler = ctx.plan.sampler().map_err(|e| fail(0, e))?;
    let layout = ParamLayout::of(&model);
    let (mut model, mut optim, mut state) =
        starting_point(ctx, workload, model, &mut sampler, port)?;
    let mut coll = connect(layout.total() + tail_len(world)).map_err(|e| fail(state.step, e))?;
    port.send(&WorkerEvent::Ready {
        rank,
        params: layout.total(),
        start_step: state.step,
    })
    .map_err(|e| fail(state.step, e))?;
    wait_for_start(ctx, port, heartbeat, state.step)?;

    workload.begin(&sampler);
    let slots = ctx.plan.slots_of(rank);
    let mut flat = vec![0.0f32; layout.total()];
    let end = ctx.stop_after.map_or(cfg.steps, |s| s.min(cfg.steps));
    let mut stop_requested = false;
    while state.step < end {
        let step = state.step;
        poll_controls(ctx, port, heartbeat, step, &mut stop_requested)?;
        let t_step = Instant::now();
        let frames = sampler.next_step();
        let (mut grads, loss, pass) = workload
            .forward_backward(&model, step, &frames, &frames[slots.clone()])
            .map_err(|e| fail(step, e))?;
        if loss.terms.len() > MAX_TERMS {
            return Err(fail(
                step,
                WorkerError::TooManyLossTerms {
                    terms: loss.terms.len(),
                    max: MAX_TERMS,
                },
            ));
        }
        let t_flat = Instant::now();
        let buf = coll.send_buffer().map_err(|e| fail(step, e))?;
        let flags = LocalFlags {
            rank,
            world,
            injected: ctx.inject_nonfinite.contains(&(step, rank)),
            stop_requested,
        };
        fill_send_buffer(buf, &layout, &mut grads, &loss, flags);
        let flatten_ms = t_flat.elapsed().as_secs_f64() * 1e3;
        let t_ar = Instant::now();
        heartbeat.set_phase(Phase::Collective);
        let tail = exchange(&mut coll, &layout, step, &mut flat, world)?;
        let allreduce_ms = t_ar.elapsed().as_secs_f64() * 1e3;
        heartbeat.set_phase(Phase::Compute);
        let t_opt = Instant::now();
        let (updated, update) = apply_update(
            ctx, step, model, &mut optim, &layout, &mut flat, &tail, &mut state,
        )?;
        model = updated;
        let optim_ms = t_opt.elapsed().as_secs_f64() * 1e3;
        state.step = step + 1;
        state.stream = sampler.state().clone();
        let timings = StepTimings {
            data_wait_ms: pass.data_wait_ms,
            forward_ms: pass.forward_ms,
            backward_ms: pass.backward_ms + flatten_ms,
            allreduce_ms,
            optim_ms,
            host_copy_ms: flatten_ms + update.upload_ms,
            step_ms: t_step.elapsed().as_secs_f64() * 1e3,
        };
        let report = step_report(step, &loss, &tail, &update, world * ctx.plan.batch, timings);
        port.send(&WorkerEvent::Step { rank, report })
            .map_err(|e| fail(step, e))?;
        let stop_agreed = tail[stop_slot(world)] != 0.0;
        let saved = SavedState {
            model: &model,
            optim: &optim,
            state: &mut state,
        };
        end_of_step(
            ctx,
            &mut coll,
            workload,
            saved,
            port,
            heartbeat,
            end,
            stop_agreed,
        )?;
    }
    let h = params_hash(&model);
    port.send(&WorkerEvent::Done {
        rank,
        step: state.step,
        params_hash: h,
    })
    .map_err(|e| fail(state.step, e))?;
    Ok(h)
}

/// Start of a step: marks it on the heartbeat, takes the coordinator's commands (a stop is
/// agreed with the other ranks through the next all-reduce) and runs the hang test hook.
///
/// # Errors
/// [`WorkerFailure::CoordinatorGone`] when the coordinator disappeared.
fn poll_controls(
    ctx: &WorkerContext<'_>,
    port: &WorkerPort,
    heartbeat: &Heartbeat,
    step: u64,
    stop_requested: &mut bool,
) -> Result<(), WorkerFailure> {
    heartbeat.set_step(step);
    heartbeat.set_phase(Phase::Compute);
    while let Some(c) = port.try_recv() {
        *stop_requested |= c == Command::Stop;
    }
    if heartbeat.coordinator_gone() {
        return Err(WorkerFailure::CoordinatorGone);
    }
    if ctx.inject_hang == Some((step, ctx.rank)) {
        tracing::warn!(
            rank = ctx.rank,
            step = step + 1,
            "test hook: hanging inside the step"
        );
        loop {
            std::thread::sleep(Duration::from_secs(3600));
        }
    }
    Ok(())
}

/// What this rank adds to the tail of the all-reduce besides its loss.
#[derive(Debug, Clone, Copy)]
struct LocalFlags {
    rank: usize,
    world: usize,
    /// Test hook: this rank's loss is replaced by NaN.
    injected: bool,
    /// The coordinator asked to stop.
    stop_requested: bool,
}

/// Writes this rank's part of the all-reduce: the flattened gradients, then the tail (loss
/// total, terms, one non-finite flag per rank, the stop flag; see [`tail_len`]).
fn fill_send_buffer(
    buf: &mut [f32],
    layout: &ParamLayout,
    grads: &mut GradientsParams,
    loss: &LocalLoss,
    flags: LocalFlags,
) {
    let LocalFlags {
        rank,
        world,
        injected,
        stop_requested,
    } = flags;
    let (grad_buf, t) = buf.split_at_mut(layout.total());
    layout.flatten_into(grads, grad_buf);
    let local_bad = injected
        || !loss.total.is_finite()
        || loss.terms.iter().any(|(_, v)| !v.is_finite())
        || grad_buf.iter().any(|v| !v.is_finite());
    t[0] = if injected {
        f32::NAN
    } else {
        loss.total as f32
    };
    t[1..=MAX_TERMS].fill(0.0);
    for (i, (_, v)) in loss.terms.iter().enumerate() {
        t[1 + i] = *v as f32;
    }
    for r in 0..world {
        t[1 + MAX_TERMS + r] = if r == rank && local_bad { 1.0 } else { 0.0 };
    }
    t[stop_slot(world)] = f32::from(u8::from(stop_requested));
}

/// The all-reduce: the summed gradients into `flat`, the summed tail returned.
fn exchange<C: Collective>(
    coll: &mut C,
    layout: &ParamLayout,
    step: u64,
    flat: &mut [f32],
    world: usize,
) -> Result<Vec<f32>, WorkerFailure> {
    let reduced = coll.all_reduce(step, 1.0).map_err(|e| fail(step, e))?;
    let mut tail = vec![0.0f32; tail_len(world)];
    reduced
        .copy_range_to(layout.total(), &mut tail)
        .map_err(|e| fail(step, e))?;
    reduced.copy_range_to(0, flat).map_err(|e| fail(step, e))?;
    Ok(tail)
}

/// The report of a step: the global loss and terms from the reduced tail.
fn step_report(
    step: u64,
    loss: &LocalLoss,
    tail: &[f32],
    update: &Update,
    samples: usize,
    timings: StepTimings,
) -> StepReport {
    StepReport {
        step,
        loss: f64::from(tail[0]),
        terms: loss
            .terms
            .iter()
            .map(|(k, _)| k.clone())
            .zip(tail[1..=MAX_TERMS].iter().map(|v| f64::from(*v)))
            .collect(),
        lr: update.lr,
        grad_norm: update.grad_norm,
        skipped: update.skipped,
        samples,
        timings,
    }
}

/// What [`apply_update`] did.
struct Update {
    lr: f64,
    /// Global gradient norm before clipping (NaN when skipped).
    grad_norm: f64,
    upload_ms: f64,
    skipped: bool,
}

/// Skips the step when any rank flagged a non-finite value (failing after
/// `train.max_consecutive_nonfinite` in a row), else clips the reduced gradients and applies
/// the AdamW step.
#[allow(clippy::too_many_arguments)]
fn apply_update<M: Module>(
    ctx: &WorkerContext<'_>,
    step: u64,
    model: M,
    optim: &mut GroupedAdamW,
    layout: &ParamLayout,
    flat: &mut [f32],
    tail: &[f32],
    state: &mut RunState,
) -> Result<(M, Update), WorkerFailure> {
    let cfg = ctx.train;
    let world = ctx.plan.world_size;
    let bad_ranks: Vec<usize> = (0..world)
        .filter(|r| tail[1 + MAX_TERMS + r] != 0.0)
        .collect();
    let mut update = Update {
        lr: learning_rate(cfg, step),
        grad_norm: f64::NAN,
        upload_ms: 0.0,
        skipped: !bad_ranks.is_empty() || flat.iter().any(|v| !v.is_finite()),
    };
    if update.skipped {
        state.nonfinite_streak += 1;
        state.skipped_total += 1;
        tracing::warn!(
            step,
            ?bad_ranks,
            streak = state.nonfinite_streak,
            "skipping a step with non-finite loss or gradients"
        );
        if state.nonfinite_streak >= cfg.max_consecutive_nonfinite {
            return Err(fail(
                step,
                WorkerError::NonFiniteStreak {
                    streak: state.nonfinite_streak,
                    ranks: bad_ranks,
                },
            ));
        }
        return Ok((model, update));
    }
    state.nonfinite_streak = 0;
    update.grad_norm = clip_global_norm(flat, cfg.grad_clip);
    let t_up = Instant::now();
    let grads = optim.upload(layout, flat, &ctx.device);
    update.upload_ms = t_up.elapsed().as_secs_f64() * 1e3;
    Ok((optim.apply(cfg, step, model, grads), update))
}

/// The model, optimiser and run state a checkpoint stores.
struct SavedState<'a, M> {
    model: &'a M,
    optim: &'a GroupedAdamW,
    state: &'a mut RunState,
}

/// End of a step: the periodic cross-rank parameter check, then a checkpoint at the last
/// step, every `train.checkpoint_every` steps and on an agreed stop.
///
/// # Errors
/// [`WorkerFailure::Stopped`] after the checkpoint of an agreed stop before the end.
#[allow(clippy::too_many_arguments)]
fn end_of_step<W: Workload, C: Collective>(
    ctx: &WorkerContext<'_>,
    coll: &mut C,
    workload: &W,
    saved: SavedState<'_, W::Model>,
    port: &WorkerPort,
    heartbeat: &Heartbeat,
    end: u64,
    stop_agreed: bool,
) -> Result<(), WorkerFailure> {
    let cfg = ctx.train;
    let done = saved.state.step;
    let step = done - 1;
    if cfg.param_hash_every > 0 && done % cfg.param_hash_every == 0 {
        heartbeat.set_phase(Phase::Collective);
        coll.verify_identical_u64(step, params_hash(saved.model))
            .map_err(|e| fail(step, WorkerError::ParameterCheck(e)))?;
    }
    let last = done == end;
    let periodic = cfg.checkpoint_every > 0 && done % cfg.checkpoint_every == 0;
    if last || periodic || stop_agreed {
        heartbeat.set_phase(Phase::Checkpoint);
        saved.state.params_hash = params_hash(saved.model);
        let dir = write_checkpoint(ctx, coll, workload, saved.model, saved.optim, saved.state)?;
        if ctx.rank == 0 {
            port.send(&WorkerEvent::Checkpoint {
                step: done,
                dir: dir.display().to_string(),
            })
            .map_err(|e| fail(step, e))?;
        }
    }
    if stop_agreed && !last {
        return Err(WorkerFailure::Stopped(done));
    }
    Ok(())
}

/// Where this launch starts: the newest usable checkpoint when resuming, else fresh weights
/// (or `train.init_from`'s), a new optimiser and step 0.
#[allow(clippy::type_complexity)]
fn starting_point<W: Workload>(
    ctx: &WorkerContext<'_>,
    workload: &mut W,
    mut model: W::Model,
    sampler: &mut StreamSampler,
    port: &WorkerPort,
) -> Result<(W::Model, GroupedAdamW, RunState), WorkerFailure> {
    let cfg = ctx.train;
    let (world, rank) = (ctx.plan.world_size, ctx.rank);
    let mut optim = GroupedAdamW::new(cfg, &workload.backbone_prefixes());
    let mut state = RunState {
        step: 0,
        stream: sampler.state().clone(),
        nonfinite_streak: 0,
        skipped_total: 0,
        params_hash: 0,
        world_size: world,
        batch: ctx.plan.batch,
        seed: cfg.seed,
        device: cfg.device,
    };
    if ctx.resume {
        if let Some(resumed) = resume(ctx, workload, &model, sampler, port)? {
            (model, optim, state) = resumed;
            if state.device != cfg.device && rank == 0 {
                let message = format!(
                    "resuming on {} from a checkpoint of step {} written on {}: the weights and \
                     optimiser state are the same values, the arithmetic from here on is {}'s",
                    cfg.device, state.step, state.device, cfg.device
                );
                tracing::warn!("{message}");
                let _ = port.send(&WorkerEvent::Warning { rank, message });
            }
            state.device = cfg.device;
        }
    } else if let Some(init) = &cfg.init_from {
        let file = resolve_init(init).map_err(|e| fail(0, e))?;
        let (m, report) = checkpoint::load_weights(model, &file, MissingParams::KeepInitial)
            .map_err(|e| fail(0, e))?;
        model = m;
        tracing::info!(loaded = report.loaded, missing = report.missing.len(), unused = report.unused.len(), file = %file.display(), "initialised from a checkpoint");
    }

    Ok((model, optim, state))
}

/// Waits for the coordinator's start command (every rank is connected by then).
fn wait_for_start(
    ctx: &WorkerContext<'_>,
    port: &WorkerPort,
    heartbeat: &Heartbeat,
    step: u64,
) -> Result<(), WorkerFailure> {
    let startup = Duration::from_secs_f64(ctx.comm.startup_timeout_s);
    let t_wait = Instant::now();
    loop {
        match port.recv_timeout(Duration::from_millis(100)) {
            Some(Command::Start) => break,
            Some(Command::Stop) => return Err(WorkerFailure::Stopped(step)),
            None if heartbeat.coordinator_gone() => return Err(WorkerFailure::CoordinatorGone),
            None if t_wait.elapsed() > startup => {
                return Err(fail(step, WorkerError::NoStartCommand));
            }
            None => {}
        }
    }
    Ok(())
}

/// Loads the newest usable checkpoint of the run: a checkpoint that cannot be read (a truncated
/// weights file, a missing optimiser file, a hash mismatch) is skipped with a warning naming the
/// file, and the next older one is tried. `Ok(None)` when the run has no checkpoint yet.
///
/// # Errors
/// A checkpoint of another global batch (a config error, not damage), or no usable checkpoint
/// while some exist.
#[allow(clippy::type_complexity)]
fn resume<W: Workload>(
    ctx: &WorkerContext<'_>,
    workload: &mut W,
    model: &W::Model,
    sampler: &mut StreamSampler,
    port: &WorkerPort,
) -> Result<Option<(W::Model, GroupedAdamW, RunState)>, WorkerFailure> {
    let world = ctx.plan.world_size;
    let candidates = checkpoint::list(&ctx.run_dir);
    if candidates.is_empty() {
        return Ok(None);
    }
    let prefixes = workload.backbone_prefixes();
    let mut skipped = Vec::new();
    for (step, dir) in candidates.into_iter().rev() {
        let saved: Result<RunState, WorkerError> =
            checkpoint::read_json(&dir.join("state.json")).map_err(WorkerError::from);
        if let Ok(saved) = &saved
            && saved.world_size * saved.batch != world * ctx.plan.batch
        {
            return Err(fail(
                step,
                WorkerError::CheckpointBatch {
                    dir: dir.clone(),
                    saved_world: saved.world_size,
                    saved_batch: saved.batch,
                    world,
                    batch: ctx.plan.batch,
                },
            ));
        }
        let part = |what: String| WorkerError::CheckpointPart {
            dir: dir.clone(),
            what,
        };
        let loaded = saved.and_then(|saved| {
            let (m, _) = checkpoint::load_weights(
                model.clone(),
                &checkpoint::weights_file(&dir),
                MissingParams::Error,
            )?;
            let read = |name: &str| {
                let p = dir.join(name);
                std::fs::read(&p).map_err(WorkerError::io(p))
            };
            let (a, b) = (read("optimizer-backbone.bin")?, read("optimizer-rest.bin")?);
            let o = GroupedAdamW::new(ctx.train, &prefixes)
                .load_bytes(a, b)
                .map_err(|e| part(e.to_string()))?;
            sampler
                .restore(saved.stream.clone())
                .map_err(|e| part(format!("sampler state: {e}")))?;
            workload.load_slots(&dir)?;
            if params_hash(&m) != saved.params_hash {
                return Err(part(
                    "parameters do not match their recorded hash".to_string(),
                ));
            }
            Ok((m, o, saved))
        });
        match loaded {
            Ok(x) => {
                if !skipped.is_empty() && ctx.rank == 0 {
                    let message = format!(
                        "resuming from the checkpoint of step {step}; skipped newer unusable checkpoint(s): {}",
                        skipped.join("; ")
                    );
                    tracing::warn!("{message}");
                    let _ = port.send(&WorkerEvent::Warning {
                        rank: ctx.rank,
                        message,
                    });
                }
                return Ok(Some(x));
            }
            Err(e) => {
                tracing::warn!(rank = ctx.rank, "skipping checkpoint of step {step}: {e}");
                skipped.push(e.to_string());
            }
        }
    }
    Err(fail(
        0,
        WorkerError::NoUsableCheckpoint {
            dir: checkpoint::checkpoints_dir(&ctx.run_dir),
            skipped,
        },
    ))
}

/// `init_from` may name a run directory (its newest checkpoint), a checkpoint folder or a
/// weights file.
fn resolve_init(p: &Path) -> Result<PathBuf, WorkerError> {
    if p.is_file() {
        return Ok(p.to_path_buf());
    }
    if checkpoint::weights_file(p).is_file() {
        return Ok(checkpoint::weights_file(p));
    }
    if let Some((_, dir)) = checkpoint::latest(p) {
        return Ok(checkpoint::weights_file(&dir));
    }
    Err(WorkerError::InitFrom {
        path: p.to_path_buf(),
    })
}

/// Writes a checkpoint: rank 0 prepares the folder and writes weights, optimiser and run state;
/// every rank writes its slots' temporal state; rank 0 renames the folder once all are done.
fn write_checkpoint<W: Workload, C: Collective>(
    ctx: &WorkerContext<'_>,
    coll: &mut C,
    workload: &W,
    model: &W::Model,
    optim: &GroupedAdamW,
    state: &RunState,
) -> Result<PathBuf, WorkerFailure> {
    let step = state.step;
    let barrier_id = |k: u64| (1u64 << 62) | (step << 2) | k;
    if ctx.rank == 0 {
        checkpoint::begin(&ctx.run_dir, step, &ctx.job_id).map_err(|e| fail(step, e))?;
    }
    coll.barrier(barrier_id(0)).map_err(|e| fail(step, e))?;
    let tmp = checkpoint::tmp_dir(&ctx.run_dir, step, &ctx.job_id);
    if ctx.rank == 0 {
        checkpoint::save_weights(model, &checkpoint::weights_file(&tmp))
            .map_err(|e| fail(step, e))?;
        let (a, b) = optim.to_bytes().map_err(|e| fail(step, e))?;
        checkpoint::write_synced(&tmp.join("optimizer-backbone.bin"), &a)
            .map_err(|e| fail(step, e))?;
        checkpoint::write_synced(&tmp.join("optimizer-rest.bin"), &b).map_err(|e| fail(step, e))?;
        let mut st = state.clone();
        st.params_hash = params_hash(model);
        checkpoint::write_json(&tmp.join("state.json"), &st).map_err(|e| fail(step, e))?;
    }
    workload.save_slots(&tmp).map_err(|e| fail(step, e))?;
    coll.barrier(barrier_id(1)).map_err(|e| fail(step, e))?;
    let dst = if ctx.rank == 0 {
        checkpoint::finish(&ctx.run_dir, step, &ctx.job_id, ctx.train.keep_checkpoints)
            .map_err(|e| fail(step, e))?
    } else {
        checkpoint::checkpoints_dir(&ctx.run_dir).join(checkpoint::step_dir_name(step))
    };
    coll.barrier(barrier_id(2)).map_err(|e| fail(step, e))?;
    Ok(dst)
}
