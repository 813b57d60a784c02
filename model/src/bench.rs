//! Step-time and memory benchmark of the model (for `momad bench model`): forward, loss
//! (matching included), backward and AdamW step on synthetic batches, timed per sample as the
//! median over a few repetitions after warm-up.
//!
//! Peak memory is the process's resident-set high-water mark on Linux: before each measured step
//! the mark is reset by writing `5` to `/proc/self/clear_refs`, and after it `VmHWM` is read from
//! `/proc/self/status`. The step's peak is `VmHWM − VmRSS(before)`; the report gives the largest
//! over the repetitions, divided by the batch size. It counts host memory only (on GPU backends it
//! measures the host side), and includes memory the allocator keeps cached within the step.

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Distribution;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::camera_rig::surround_projections;
use crate::config::ModelConfig;
use crate::describe::count_trainable;
use crate::error::InputError;
use crate::frame_meta::FrameMeta;
use crate::loss::stage_one_loss;
use crate::model_input::ModelInput;
use crate::momad_model::MomadModelConfig;
use crate::perception::PerceptionConfig;
use crate::targets::{DetTargets, MapTargets, StageOneTargets};
use crate::temporal::SlotState;

/// What to benchmark.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Model section.
    pub model: ModelConfig,
    /// Training stage (only 1 exists so far).
    pub stage: u32,
    /// Batch size.
    pub batch_size: usize,
    /// Untimed steps first.
    pub warmup: usize,
    /// Timed steps.
    pub reps: usize,
    /// Seed of weights and synthetic data.
    pub seed: u64,
    /// Use Burn's balanced gradient checkpointing (recomputes memory-bound ops such as the
    /// feature gathers of the deformable aggregation in the backward pass).
    pub gradient_checkpointing: bool,
}

/// Figures of one benchmark run (seconds and bytes per sample).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// Batch size used.
    pub batch_size: usize,
    /// Trainable parameters.
    pub parameters: usize,
    /// Model forward, median s/sample.
    pub forward_s: f64,
    /// Matching + loss, median s/sample.
    pub loss_s: f64,
    /// Backward, median s/sample.
    pub backward_s: f64,
    /// AdamW step, median s/sample.
    pub optimizer_s: f64,
    /// Whole step, median s/sample.
    pub step_s: f64,
    /// Largest step peak above the pre-step RSS, bytes/sample (`None` off Linux).
    pub peak_bytes_per_sample: Option<u64>,
    /// Largest absolute RSS high-water mark seen (bytes).
    pub peak_rss_bytes: Option<u64>,
    /// Stage-1 loss of every timed step (a sanity check that training moves).
    pub losses: Vec<f32>,
}

/// Errors of a benchmark run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The stage is not implemented.
    #[error("bench stage {0} is not implemented (stage 1 only)")]
    Stage(u32),
    /// The config is invalid.
    #[error(transparent)]
    Config(#[from] crate::error::ConfigError),
    /// The model rejected the synthetic batch.
    #[error(transparent)]
    Input(#[from] InputError),
}

fn status_kib(field: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// A synthetic batch for frame `frame` of a drive: random normal images, the surround rig,
/// the ego moving 2 m along lidar +y per 0.5 s, random boxes within 45 m and straight map
/// polylines inside the ROI. Slot `b` uses its own random stream.
pub fn synthetic_batch(
    config: &ModelConfig,
    batch: usize,
    frame: usize,
    seed: u64,
    device: &Device,
) -> (ModelInput, StageOneTargets) {
    let (n, h, w) = (config.num_cameras, config.image_height, config.image_width);
    let rig = surround_projections(n, w, h);
    let proj: Vec<f32> = (0..batch)
        .flat_map(|_| rig.iter().flatten().flatten().copied().collect::<Vec<_>>())
        .collect();
    let images = Tensor::<5>::random([batch, n, 3, h, w], Distribution::Normal(0.0, 1.0), device);
    let projection = Tensor::<4>::from_data(TensorData::new(proj, [batch, n, 4, 4]), device);
    let frames = (0..batch)
        .map(|_| {
            let mut f = FrameMeta::identity(1_000_000 + 500_000 * frame as i64);
            f.lidar2global[1][3] = 2.0 * frame as f64;
            f
        })
        .collect();
    let boxes_per_sample = (config.det.num_anchors / 10).clamp(1, 40);
    let lines_per_sample = (config.map.num_anchors / 3).clamp(1, 12);
    let mut det = Vec::with_capacity(batch);
    let mut map = Vec::with_capacity(batch);
    for b in 0..batch {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ ((frame as u64) << 32) ^ b as u64);
        let mut t = DetTargets::default();
        for k in 0..boxes_per_sample {
            let (r, a): (f32, f32) = (
                rng.random_range(3.0..45.0),
                rng.random_range(0.0..std::f32::consts::TAU),
            );
            let yaw: f32 = rng.random_range(-3.1..3.1);
            t.boxes.push([
                r * a.cos(),
                r * a.sin(),
                -1.0,
                1.4,
                0.6,
                0.5,
                yaw.sin(),
                yaw.cos(),
                0.0,
                0.0,
            ]);
            t.labels.push(k % 10);
            t.instance_tokens.push(format!("synthetic-{b}-{k}"));
        }
        let mut m = MapTargets::default();
        let pts = config.map.num_points;
        for k in 0..lines_per_sample {
            let x: f32 = rng.random_range(-12.0..12.0);
            m.polylines.push(
                (0..pts)
                    .map(|i| [x, -25.0 + 50.0 * i as f32 / (pts - 1) as f32])
                    .collect(),
            );
            m.labels.push(k % 3);
            m.closed.push(false);
        }
        det.push(t);
        map.push(m);
    }
    let input = ModelInput {
        images,
        projection,
        frames,
        commands: vec![2; batch],
        noise_seeds: Some((0..batch as u64).map(|b| seed + b).collect()),
    };
    (input, StageOneTargets { det, map })
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { v[v.len() / 2] }
}

/// Runs the benchmark on `device` (an autodiff device is made from it).
///
/// # Errors
/// [`BenchError`] for an unknown stage, an invalid config, or an input the model rejects.
pub fn bench_model(config: &BenchConfig, device: &Device) -> Result<BenchReport, BenchError> {
    if config.stage != 1 {
        return Err(BenchError::Stage(config.stage));
    }
    config.model.validate()?;
    let device = if config.gradient_checkpointing {
        device.clone().autodiff().gradient_checkpointing()
    } else {
        device.clone().autodiff()
    };
    device.seed(config.seed);
    let perception = match PerceptionConfig::new(config.model.clone(), None) {
        Ok(p) => p,
        Err(e) => unreachable!("default anchors always fit their config: {e}"),
    };
    let mut model = MomadModelConfig { perception }.init(&device);
    let parameters = count_trainable(&model);
    let mut optim = AdamWConfig::new().with_weight_decay(1e-3).init();
    let b = config.batch_size.max(1);
    let mut states = vec![SlotState::new_group(); b];
    let (mut fwd, mut loss_t, mut bwd, mut opt, mut step) =
        (vec![], vec![], vec![], vec![], vec![]);
    let mut peak = None::<u64>;
    let mut peak_abs = None::<u64>;
    let mut losses = Vec::new();
    for it in 0..config.warmup + config.reps {
        let (input, targets) = synthetic_batch(&config.model, b, it, config.seed, &device);
        let timed = it >= config.warmup;
        let rss_before = status_kib("VmRSS:");
        let can_peak = timed && reset_peak();
        let t0 = Instant::now();
        let out = model.forward(&input, &states)?;
        device.sync().ok();
        let t1 = Instant::now();
        let loss = stage_one_loss(&out.perception, &targets, &config.model, None)?;
        device.sync().ok();
        let t2 = Instant::now();
        let grads = loss.total.backward();
        let grads = GradientsParams::from_grads(grads, &model);
        device.sync().ok();
        let t3 = Instant::now();
        model = optim.step(1e-4, model, grads);
        device.sync().ok();
        let t4 = Instant::now();
        states = out.states;
        if timed {
            let per = |a: Instant, z: Instant| z.duration_since(a).as_secs_f64() / b as f64;
            fwd.push(per(t0, t1));
            loss_t.push(per(t1, t2));
            bwd.push(per(t2, t3));
            opt.push(per(t3, t4));
            step.push(per(t0, t4));
            losses.push(crate::host::to_f32(loss.total.detach())[0]);
            if can_peak {
                if let (Some(hwm), Some(before)) = (status_kib("VmHWM:"), rss_before) {
                    let rise = hwm.saturating_sub(before) * 1024 / b as u64;
                    peak = Some(peak.map_or(rise, |p| p.max(rise)));
                    peak_abs = Some(peak_abs.map_or(hwm * 1024, |p| p.max(hwm * 1024)));
                }
            }
        }
    }
    Ok(BenchReport {
        batch_size: b,
        parameters,
        forward_s: median(&mut fwd),
        loss_s: median(&mut loss_t),
        backward_s: median(&mut bwd),
        optimizer_s: median(&mut opt),
        step_s: median(&mut step),
        peak_bytes_per_sample: peak,
        peak_rss_bytes: peak_abs,
        losses,
    })
}
