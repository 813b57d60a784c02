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
use crate::loss::{stage_one_loss, stage_two_loss};
use crate::model_input::ModelInput;
use crate::momad_model::MomadModelConfig;
use crate::perception::PerceptionConfig;
use crate::planner::PlannerConfig;
use crate::stage_two_targets::{AgentFutures, EgoTarget, StageTwoTargets};
use crate::targets::{DetTargets, MapTargets, StageOneTargets};
use crate::temporal::SlotState;

/// What to benchmark.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    /// Model section.
    pub model: ModelConfig,
    /// Training stage: 1 (perception) or 2 (perception, motion and planning with the planner
    /// preset matching the model, [`PlannerConfig::for_model`]).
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
    /// Loss of every timed step (a sanity check that training moves).
    pub losses: Vec<f32>,
    /// Inference (forward without autodiff, temporal state carried), median s/sample.
    pub inference_s: f64,
}

/// Errors of a benchmark run.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The stage is not implemented.
    #[error("bench stage {0} does not exist (stages 1 and 2)")]
    Stage(u32),
    /// The config is invalid.
    #[error(transparent)]
    Config(#[from] crate::error::ConfigValueError),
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
        depth_focal: None,
    };
    (
        input,
        StageOneTargets {
            det,
            map,
            depth: Vec::new(),
            center: Vec::new(),
        },
    )
}

/// Stage-2 targets for a [`synthetic_batch`]: every box moves straight along its heading at
/// 2 m per step (12 valid steps), the ego drives 2 m per step along lidar +y (all steps valid)
/// with command straight and a forward speed of 4 m/s.
pub fn synthetic_stage_two_targets(
    stage_one: StageOneTargets,
    planner: &PlannerConfig,
) -> StageTwoTargets {
    let agents = stage_one
        .det
        .iter()
        .map(|t| AgentFutures {
            offsets: t
                .boxes
                .iter()
                .map(|b| vec![[2.0 * b[7], 2.0 * b[6]]; planner.agent_future_steps])
                .collect(),
            masks: t
                .boxes
                .iter()
                .map(|_| vec![true; planner.agent_future_steps])
                .collect(),
        })
        .collect();
    let ego = stage_one
        .det
        .iter()
        .map(|_| EgoTarget {
            offsets: vec![[0.0, 2.0]; planner.ego_future_steps],
            mask: vec![true; planner.ego_future_steps],
            command: 2,
            ego_status: vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0],
        })
        .collect();
    StageTwoTargets {
        stage_one,
        agents,
        ego,
    }
}

/// Which head's aggregation [`bench_aggregation`] measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AggregationHead {
    /// Box key points of the detection head.
    Det,
    /// Polyline key points of the map head.
    Map,
}

/// Figures of one deformable-aggregation layer, forward + backward, batch 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AggregationReport {
    /// Valid (anchor, key point, camera) entries E.
    pub entries: usize,
    /// Elements of the dense `A·P·N·L·D` sampled tensor the composition avoids.
    pub dense_elements: u64,
    /// Elements of the gathered corner features the sparse path keeps (`E·L·4·D`).
    pub gathered_elements: u64,
    /// Forward time (s), median.
    pub forward_s: f64,
    /// Backward time (s), median.
    pub backward_s: f64,
    /// Largest RSS rise over one forward + backward (bytes), `None` off Linux.
    pub peak_bytes: Option<u64>,
    /// The same with the dense grid-sample reference (`None` unless requested).
    pub dense_peak_bytes: Option<u64>,
}

/// Measures one deformable-aggregation layer (key points, projection, weights, sampling,
/// projection back) of the given head at the config's sizes, with random features, the
/// synthetic rig and the default anchors, on an autodiff version of `device`. With `dense` the
/// dense reference is measured too (it materialises `A·P·N·L·D` values several times).
pub fn bench_aggregation(
    config: &ModelConfig,
    head: AggregationHead,
    reps: usize,
    dense: bool,
    device: &Device,
) -> AggregationReport {
    let device = device.clone().autodiff();
    device.seed(0);
    let layer = AggregationLayer::new(config, head, &device);
    let (mut fwd, mut bwd) = (Vec::new(), Vec::new());
    let (mut peak, mut dense_peak) = (None::<u64>, None::<u64>);
    let mut entries = 0;
    for rep in 0..reps.max(1) + usize::from(dense) {
        let use_dense = dense && rep == reps.max(1);
        let m = layer.measure(use_dense, &device);
        if use_dense {
            dense_peak = m.rise;
        } else {
            entries = m.entries;
            fwd.push(m.forward_s);
            bwd.push(m.backward_s);
            if let Some(r) = m.rise {
                peak = Some(peak.map_or(r, |p| p.max(r)));
            }
        }
    }
    let (n, d) = (config.num_cameras, config.embed_dims);
    let l = layer.levels.len() as u64;
    AggregationReport {
        entries,
        dense_elements: (layer.anchors * layer.points * n * d) as u64 * l,
        gathered_elements: entries as u64 * l * 4 * d as u64,
        forward_s: median(&mut fwd),
        backward_s: median(&mut bwd),
        peak_bytes: peak,
        dense_peak_bytes: dense_peak,
    }
}

/// One deformable-aggregation layer of a head with its inputs' geometry, as
/// [`bench_aggregation`] measures it.
struct AggregationLayer {
    head: AggregationHead,
    /// `(H, W)` of every FPN level.
    levels: Vec<(usize, usize)>,
    /// Anchors A, key points P per anchor, cameras N, embedding D.
    anchors: usize,
    points: usize,
    cameras_n: usize,
    dims: usize,
    /// The default anchors, `A · S` values.
    anchor: Vec<f32>,
    cameras: crate::dfa::CameraGeometry,
    dfa: crate::dfa::DeformableAggregation,
    box_kp: crate::dfa::BoxKeyPoints,
    line_kp: crate::dfa::PolylineKeyPoints,
}

/// Figures of one forward + backward of an [`AggregationLayer`].
struct AggregationRep {
    forward_s: f64,
    backward_s: f64,
    /// Peak RSS rise (bytes), `None` off Linux.
    rise: Option<u64>,
    /// Sampling-plan entries (0 for the dense reference).
    entries: usize,
}

impl AggregationLayer {
    fn new(config: &ModelConfig, head: AggregationHead, device: &Device) -> Self {
        use crate::anchor_set::AnchorSet;
        use crate::dfa::{
            BoxKeyPointsConfig, CameraGeometry, DeformableAggregationConfig,
            PolylineKeyPointsConfig,
        };
        let (n, d) = (config.num_cameras, config.embed_dims);
        let levels: Vec<(usize, usize)> = (config.fpn.first_stage..4)
            .map(|s| {
                let stride = 4usize << s;
                (
                    config.image_height.div_ceil(stride),
                    config.image_width.div_ceil(stride),
                )
            })
            .collect();
        let anchors = AnchorSet::default_for(config);
        let (a, anchor, points) = match head {
            AggregationHead::Det => (
                config.det.num_anchors,
                anchors.det.data,
                config.det_key_points(),
            ),
            AggregationHead::Map => (
                config.map.num_anchors,
                anchors.map.data,
                config.map_key_points(),
            ),
        };
        let rig = surround_projections(n, config.image_width, config.image_height);
        let cameras = CameraGeometry {
            projection: Tensor::from_data(
                TensorData::new(
                    rig.iter()
                        .flatten()
                        .flatten()
                        .copied()
                        .collect::<Vec<f32>>(),
                    [1, n, 4, 4],
                ),
                device,
            ),
            image_wh: [config.image_width as f32, config.image_height as f32],
        };
        let dfa = DeformableAggregationConfig::new(d, config.num_heads, levels.len(), points)
            .init(device);
        let box_kp = BoxKeyPointsConfig::new(d, config.det.num_learnable_points).init(device);
        let line_kp = PolylineKeyPointsConfig::new(
            d,
            config.map.num_points,
            config.map.num_learnable_points,
            config.map.heights.clone(),
            config.map.ground_height,
        )
        .init(device);
        Self {
            head,
            levels,
            anchors: a,
            points,
            cameras_n: n,
            dims: d,
            anchor,
            cameras,
            dfa,
            box_kp,
            line_kp,
        }
    }

    /// One forward + backward on fresh random features (the dense reference with `dense`).
    fn measure(&self, dense: bool, device: &Device) -> AggregationRep {
        use crate::dfa::{FeatureMaps, aggregate_dense, project_points};
        let (n, d, a, points) = (self.cameras_n, self.dims, self.anchors, self.points);
        let s = self.anchor.len() / a;
        let maps = self
            .levels
            .iter()
            .map(|&(h, w)| {
                Tensor::<4>::random([n, d, h, w], Distribution::Normal(0.0, 1.0), device)
                    .require_grad()
            })
            .collect();
        let maps = FeatureMaps::new(maps, 1, n);
        let feature =
            Tensor::<3>::random([1, a, d], Distribution::Normal(0.0, 1.0), device).require_grad();
        let anchor_t =
            Tensor::<3>::from_data(TensorData::new(self.anchor.clone(), [1, a, s]), device)
                .require_grad();
        let before = status_kib("VmRSS:");
        let can_peak = reset_peak();
        let mut entries = 0;
        let t0 = Instant::now();
        let key_points = match self.head {
            AggregationHead::Det => self.box_kp.forward(anchor_t.clone(), feature.clone()),
            AggregationHead::Map => self.line_kp.forward(anchor_t.clone(), feature.clone()),
        };
        let cameras = &self.cameras;
        let out = if dense {
            let weights = self.dfa.attention_weights(
                feature.clone(),
                feature.clone(),
                cameras.projection.clone(),
            );
            let uv = project_points(key_points, cameras.projection.clone(), cameras.image_wh);
            aggregate_dense(&maps, uv, weights)
        } else {
            let uv = project_points(
                key_points.clone(),
                cameras.projection.clone(),
                cameras.image_wh,
            );
            let host = crate::host::to_f32(uv.detach());
            entries = crate::dfa::SamplingPlan::new(&host, 1, a, points, &maps).len();
            self.dfa.forward(crate::dfa::DeformableAggregationInput {
                instance_feature: feature.clone(),
                anchor_embed: feature.clone(),
                key_points,
                features: &maps,
                cameras,
                dropout_seeds: None,
            })
        };
        let loss = out.powi_scalar(2).mean();
        device.sync().ok();
        let t1 = Instant::now();
        let _grads = loss.backward();
        device.sync().ok();
        let t2 = Instant::now();
        let rise = match (can_peak, status_kib("VmHWM:"), before) {
            (true, Some(h), Some(b)) => Some(h.saturating_sub(b) * 1024),
            _ => None,
        };
        AggregationRep {
            forward_s: t1.duration_since(t0).as_secs_f64(),
            backward_s: t2.duration_since(t1).as_secs_f64(),
            rise,
            entries,
        }
    }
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
    let planner = match config.stage {
        1 => None,
        2 => Some(PlannerConfig::for_model(&config.model)),
        other => return Err(BenchError::Stage(other)),
    };
    config.model.validate()?;
    if let Some(p) = &planner {
        p.validate()?;
        p.check_fits(&config.model)?;
    }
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
    let model = MomadModelConfig {
        perception,
        planner: planner.clone(),
    }
    .init(&device);
    let parameters = count_trainable(&model);
    let (model, mut t) = timed_training(config, planner.as_ref(), model, &device)?;
    let mut infer = timed_inference(config, &model, &device)?;
    Ok(BenchReport {
        inference_s: median(&mut infer),
        batch_size: config.batch_size.max(1),
        parameters,
        forward_s: median(&mut t.fwd),
        loss_s: median(&mut t.loss_t),
        backward_s: median(&mut t.bwd),
        optimizer_s: median(&mut t.opt),
        step_s: median(&mut t.step),
        peak_bytes_per_sample: t.peak,
        peak_rss_bytes: t.peak_abs,
        losses: t.losses,
    })
}

/// Per-sample times (s) of every timed training step, by phase, and the memory peaks.
#[derive(Default)]
struct StepTimes {
    fwd: Vec<f64>,
    loss_t: Vec<f64>,
    bwd: Vec<f64>,
    opt: Vec<f64>,
    step: Vec<f64>,
    peak: Option<u64>,
    peak_abs: Option<u64>,
    losses: Vec<f32>,
}

/// `warmup + reps` AdamW steps of `model` on synthetic batches on the autodiff `device`, the
/// last `reps` timed; returns the trained model and the times.
fn timed_training(
    config: &BenchConfig,
    planner: Option<&PlannerConfig>,
    mut model: crate::momad_model::MomadModel,
    device: &Device,
) -> Result<(crate::momad_model::MomadModel, StepTimes), BenchError> {
    let mut optim = AdamWConfig::new().with_weight_decay(1e-3).init();
    let b = config.batch_size.max(1);
    let mut states = vec![SlotState::new_group(); b];
    let mut t = StepTimes::default();
    for it in 0..config.warmup + config.reps {
        let (input, targets) = synthetic_batch(&config.model, b, it, config.seed, device);
        let timed = it >= config.warmup;
        let rss_before = status_kib("VmRSS:");
        let can_peak = timed && reset_peak();
        let t0 = Instant::now();
        let out = model.forward(&input, &states)?;
        device.sync().ok();
        let t1 = Instant::now();
        let loss = match planner {
            None => stage_one_loss(&out.perception, &targets, &config.model, None)?.total,
            Some(p) => {
                let targets = synthetic_stage_two_targets(targets, p);
                stage_two_loss(&out, &targets, &config.model, p, None)?.total
            }
        };
        device.sync().ok();
        let t2 = Instant::now();
        let grads = loss.clone().backward();
        let grads = GradientsParams::from_grads(grads, &model);
        device.sync().ok();
        let t3 = Instant::now();
        model = optim.step(1e-4, model, grads);
        device.sync().ok();
        let t4 = Instant::now();
        states = out.states;
        if timed {
            let per = |a: Instant, z: Instant| z.duration_since(a).as_secs_f64() / b as f64;
            t.fwd.push(per(t0, t1));
            t.loss_t.push(per(t1, t2));
            t.bwd.push(per(t2, t3));
            t.opt.push(per(t3, t4));
            t.step.push(per(t0, t4));
            t.losses.push(crate::host::to_f32(loss.detach())[0]);
            if can_peak && let (Some(hwm), Some(before)) = (status_kib("VmHWM:"), rss_before) {
                let rise = hwm.saturating_sub(before) * 1024 / b as u64;
                t.peak = Some(t.peak.map_or(rise, |p| p.max(rise)));
                t.peak_abs = Some(t.peak_abs.map_or(hwm * 1024, |p| p.max(hwm * 1024)));
            }
        }
    }
    Ok((model, t))
}

/// Per-sample inference times (s): the trained replica without autodiff, on consecutive
/// frames with the temporal state carried, the last `reps` of `warmup + reps` timed.
fn timed_inference(
    config: &BenchConfig,
    model: &crate::momad_model::MomadModel,
    device: &Device,
) -> Result<Vec<f64>, BenchError> {
    let b = config.batch_size.max(1);
    let plain = device.clone().inner();
    let eval_model = model.valid();
    let mut states = vec![SlotState::new_group(); b];
    let mut infer = Vec::new();
    for it in 0..config.warmup + config.reps {
        let (input, _) = synthetic_batch(&config.model, b, it, config.seed, &plain);
        plain.sync().ok();
        let t0 = Instant::now();
        let out = eval_model.forward(&input, &states)?;
        plain.sync().ok();
        if it >= config.warmup {
            infer.push(t0.elapsed().as_secs_f64() / b as f64);
        }
        states = out.states;
    }
    Ok(infer)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    #[test]
    fn the_aggregation_bench_counts_what_it_samples() {
        let _rng = crate::rng_lock();
        let config = ModelConfig::preset(Preset::Tiny);
        let r = bench_aggregation(&config, AggregationHead::Det, 1, true, &Device::flex());
        let (a, p, n, d) = (
            config.det.num_anchors,
            config.det_key_points(),
            config.num_cameras,
            config.embed_dims,
        );
        let l = config.num_levels();
        assert_eq!(r.dense_elements, (a * p * n * d * l) as u64);
        assert!(
            r.entries > 0 && r.entries <= a * p * n,
            "{} sampled (anchor, point, camera) entries of {}",
            r.entries,
            a * p * n
        );
        assert_eq!(r.gathered_elements, (r.entries * l * 4 * d) as u64);
        assert!(r.forward_s > 0.0 && r.backward_s > 0.0, "{r:?}");
        if cfg!(target_os = "linux") {
            assert!(
                r.peak_bytes.is_some() && r.dense_peak_bytes.is_some(),
                "{r:?}"
            );
        }
    }

    #[test]
    fn the_model_bench_times_every_phase_of_real_steps() {
        let _rng = crate::rng_lock();
        let config = BenchConfig {
            model: ModelConfig::preset(Preset::Tiny),
            stage: 2,
            batch_size: 1,
            warmup: 1,
            reps: 2,
            seed: 3,
            gradient_checkpointing: false,
        };
        let r = bench_model(&config, &Device::flex()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.losses.len(), 2, "one loss per timed step");
        assert!(
            r.losses.iter().all(|l| l.is_finite() && *l > 0.0),
            "{:?}",
            r.losses
        );
        assert_ne!(r.losses[0], r.losses[1], "the optimizer moves the model");
        let phases = r.forward_s + r.loss_s + r.backward_s + r.optimizer_s;
        assert!(
            r.forward_s > 0.0 && r.backward_s > 0.0 && r.inference_s > 0.0,
            "{r:?}"
        );
        // medians of the phases need not add up to the median step, but they are of its size
        assert!(r.step_s > 0.3 * phases && r.step_s < 3.0 * phases, "{r:?}");
        assert!(r.parameters > 0);
        let stage_three = BenchConfig { stage: 3, ..config };
        assert!(matches!(
            bench_model(&stage_three, &Device::flex()),
            Err(BenchError::Stage(3))
        ));
    }
}
