//! Turning assembled [`Sample`]s and their processed camera images into the model's inputs
//! ([`ModelInput`]), stage-1 targets ([`StageOneTargets`]) and stage-2 targets
//! ([`StageTwoTargets`]: agent futures aligned with the detection targets, the ego future,
//! command and status).
//!
//! Conventions (docs/frames.md): the projection of camera `c` is `A_c · lidar2img_c`, where `A_c`
//! (the image pipeline's source-pixel → input-pixel affine) is embedded as the top-left 3×3 block
//! of a 4×4 matrix, so `u = u'/w'` lands in input pixels. Detection targets are the boxes of the
//! 10 classes within `model.det.gt_radius_m` (BEV) as `[x, y, z, ln l, ln w, ln h, sin ψ, cos ψ,
//! vx, vy]` (unknown velocity → 0, as the reference's pipeline). Map polylines are resampled
//! by arc length to `model.map.num_points`.

use burn::prelude::*;
use glam::{DMat4, DVec2};
use momad_dataloader::classes::DetClass;
use momad_dataloader::image_pipeline::ProcessedImage;
use momad_dataloader::sample::{GtBox, Sample};
use momad_model::config::BOX_TARGET_DIMS;
use momad_model::{
    AgentFutures, DepthTargets, DetTargets, EgoTarget, FrameMeta, MapTargets, ModelConfig,
    ModelInput, PlannerConfig, StageOneTargets, StageTwoTargets,
};

/// Ego steps of the 3 s horizon.
const STEPS_3S: usize = 6;

/// Errors building a batch.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BatchError {
    /// The number of image sets differs from the number of samples.
    #[error("{images} image sets for {samples} samples")]
    ImageSets {
        /// Samples.
        samples: usize,
        /// Image sets.
        images: usize,
    },
    /// A sample has the wrong number of cameras or images.
    #[error("sample {token}: {got} {what}, the model needs {expected} cameras")]
    Cameras {
        /// Sample token.
        token: String,
        /// `cameras` or `images`.
        what: &'static str,
        /// Count found.
        got: usize,
        /// `model.num_cameras`.
        expected: usize,
    },
    /// A processed image has the wrong size.
    #[error(
        "sample {token} camera {camera}: image holds {got} values, the model needs 3×{height}×{width}"
    )]
    ImageSize {
        /// Sample token.
        token: String,
        /// Camera index.
        camera: usize,
        /// Values found.
        got: usize,
        /// `model.image_height`.
        height: usize,
        /// `model.image_width`.
        width: usize,
    },
}

/// Row-major 4×4 `f64` of a rigid transform.
pub fn rows_f64(m: &DMat4) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m.col(c)[r];
        }
    }
    out
}

/// Time and lidar pose of a sample.
pub fn frame_meta(sample: &Sample) -> FrameMeta {
    FrameMeta {
        timestamp_us: sample.timestamp_us,
        lidar2global: rows_f64(&DMat4::from(sample.lidar2global())),
    }
}

/// `A · lidar2img` with the 3×3 image affine `A` embedded as the top-left block.
pub fn augmented_projection(lidar2img: &[[f32; 4]; 4], affine: &[[f64; 3]; 3]) -> [[f32; 4]; 4] {
    let mut a4 = [[0.0f64; 4]; 4];
    for r in 0..3 {
        a4[r][..3].copy_from_slice(&affine[r]);
    }
    a4[3][3] = 1.0;
    let mut out = [[0.0f32; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = (0..4)
                .map(|k| a4[r][k] * lidar2img[k][c] as f64)
                .sum::<f64>() as f32;
        }
    }
    out
}

/// Builds the model input of a batch. `images[b][c]` is camera `c` of sample `b` (camera order of
/// `Sample::cameras`), processed to the model's input size. `planner` (stage 2) picks the driving
/// command of each sample ([`plan_command`]: the 6 s command for 12-step models); without it the
/// 3 s command is used.
///
/// # Errors
/// [`BatchError`] naming the sample and camera when counts or sizes do not fit the model.
pub fn model_input(
    samples: &[&Sample],
    images: &[Vec<ProcessedImage>],
    noise_seeds: Option<Vec<u64>>,
    config: &ModelConfig,
    planner: Option<&PlannerConfig>,
    device: &Device,
) -> Result<ModelInput, BatchError> {
    if samples.len() != images.len() {
        return Err(BatchError::ImageSets {
            samples: samples.len(),
            images: images.len(),
        });
    }
    let (n, h, w) = (config.num_cameras, config.image_height, config.image_width);
    let b = samples.len();
    let mut pixels = Vec::with_capacity(b * n * 3 * h * w);
    let mut projection: Vec<f32> = Vec::with_capacity(b * n * 16);
    for (sample, imgs) in samples.iter().zip(images) {
        for (what, got) in [("cameras", sample.cameras.len()), ("images", imgs.len())] {
            if got != n {
                return Err(BatchError::Cameras {
                    token: sample.token.clone(),
                    what,
                    got,
                    expected: n,
                });
            }
        }
        for (c, (cam, img)) in sample.cameras.iter().zip(imgs).enumerate() {
            if img.chw.len() != 3 * h * w {
                return Err(BatchError::ImageSize {
                    token: sample.token.clone(),
                    camera: c,
                    got: img.chw.len(),
                    height: h,
                    width: w,
                });
            }
            pixels.extend_from_slice(&img.chw);
            projection.extend(
                augmented_projection(&cam.lidar2img, &img.affine)
                    .iter()
                    .flatten(),
            );
        }
    }
    let depth_focal = noise_seeds.as_ref().map(|_| {
        samples
            .iter()
            .zip(images)
            .flat_map(|(s, imgs)| s.cameras.iter().zip(imgs).map(|(c, i)| focal_x(c, i)))
            .collect()
    });
    Ok(ModelInput {
        images: Tensor::from_data(TensorData::new(pixels, [b, n, 3, h, w]), device),
        projection: Tensor::from_data(TensorData::new(projection, [b, n, 4, 4]), device),
        frames: samples.iter().map(|s| frame_meta(s)).collect(),
        commands: match planner {
            Some(planner) => plan_commands(samples, planner),
            None => samples.iter().map(|s| s.command.index()).collect(),
        },
        noise_seeds,
        depth_focal,
    })
}

/// Focal length `f_x` of a camera in input pixels: the intrinsic's scaled by the image affine.
pub(crate) fn focal_x(
    camera: &momad_dataloader::sample::CameraInfo,
    image: &ProcessedImage,
) -> f32 {
    let a = &image.affine;
    (camera.intrinsic[0][0] * a[0][0].hypot(a[1][0])) as f32
}

/// Size `(H_l, W_l)` of the feature map at stride `2^log2_stride` for an `h × w` input: every
/// stride-2 stage of the backbone rounds up (`⌈x / 2⌉`).
pub fn level_size(h: usize, w: usize, log2_stride: usize) -> (usize, usize) {
    (0..log2_stride).fold((h, w), |(h, w), _| (h.div_ceil(2), w.div_ceil(2)))
}

/// `(H_l, W_l, stride)` of the `levels` finest FPN levels of the model's input.
pub(crate) fn dense_levels(config: &ModelConfig, levels: usize) -> Vec<(usize, usize, usize)> {
    (0..levels)
        .map(|l| {
            let log2 = 2 + config.fpn.first_stage + l;
            let (lh, lw) = level_size(config.image_height, config.image_width, log2);
            (lh, lw, 1usize << log2)
        })
        .collect()
}

/// A lidar-frame point through an augmented projection: `(u, v, z)` in input pixels and metres,
/// `None` when it is nearer than `min_z` or outside the model's input image.
pub(crate) fn project_into_image(
    p: &[[f32; 4]; 4],
    q: &[f32; 3],
    min_z: f32,
    config: &ModelConfig,
) -> Option<(f32, f32, f32)> {
    let row = |r: usize| p[r][0] * q[0] + p[r][1] * q[1] + p[r][2] * q[2] + p[r][3];
    let z = row(2);
    if z < min_z {
        return None;
    }
    let (u, v) = (row(0) / z, row(1) / z);
    let (h, w) = (config.image_height as f32, config.image_width as f32);
    (u >= 0.0 && v >= 0.0 && u < w && v < h).then_some((u, v, z))
}

/// Dense depth targets of one sample (spec §5.3): its lidar `points` projected into every camera
/// with the augmented projection (the image affine included), per supervised FPN level the
/// nearest depth of the points landing in each cell, clipped to `[0.1, model.depth.max_depth_m]`,
/// `-1` where none lands.
pub fn depth_targets(
    sample: &Sample,
    images: &[ProcessedImage],
    points: &[[f32; 3]],
    config: &ModelConfig,
) -> DepthTargets {
    let max = config.depth.max_depth_m as f32;
    let sizes = dense_levels(config, config.depth.levels);
    let n = sample.cameras.len();
    let mut levels: Vec<Vec<f32>> = sizes
        .iter()
        .map(|(lh, lw, _)| vec![-1.0; n * lh * lw])
        .collect();
    for (c, (cam, img)) in sample.cameras.iter().zip(images).enumerate() {
        let p = augmented_projection(&cam.lidar2img, &img.affine);
        for q in points {
            let Some((u, v, depth)) = project_into_image(&p, q, 0.1, config) else {
                continue;
            };
            let d = depth.min(max);
            for ((lh, lw, stride), level) in sizes.iter().zip(levels.iter_mut()) {
                let (x, y) = (u as usize / stride, v as usize / stride);
                if x < *lw && y < *lh {
                    let cell = &mut level[(c * lh + y) * lw + x];
                    if *cell < 0.0 || d < *cell {
                        *cell = d;
                    }
                }
            }
        }
    }
    DepthTargets { levels }
}

/// The 10-d regression target of a box.
pub fn box_target(
    center: [f64; 3],
    size_lwh: [f32; 3],
    yaw: f32,
    velocity: Option<[f32; 2]>,
) -> [f32; BOX_TARGET_DIMS] {
    let v = velocity.unwrap_or([0.0, 0.0]);
    let ln = |s: f32| s.max(1e-3).ln();
    [
        center[0] as f32,
        center[1] as f32,
        center[2] as f32,
        ln(size_lwh[0]),
        ln(size_lwh[1]),
        ln(size_lwh[2]),
        yaw.sin(),
        yaw.cos(),
        if v[0].is_finite() { v[0] } else { 0.0 },
        if v[1].is_finite() { v[1] } else { 0.0 },
    ]
}

/// The boxes of a sample that are detection targets: the 10 classes within
/// `model.det.gt_radius_m` (BEV), in sample order.
pub fn target_boxes<'a>(
    sample: &'a Sample,
    config: &ModelConfig,
) -> impl Iterator<Item = (&'a GtBox, DetClass)> {
    let r2 = config.det.gt_radius_m * config.det.gt_radius_m;
    sample.boxes.iter().filter_map(move |gt| {
        let label = gt.label?;
        (gt.center[0] * gt.center[0] + gt.center[1] * gt.center[1] <= r2).then_some((gt, label))
    })
}

/// Detection targets of a sample: boxes of the 10 classes within `model.det.gt_radius_m`.
pub fn det_targets(sample: &Sample, config: &ModelConfig) -> DetTargets {
    let mut t = DetTargets::default();
    for (gt, label) in target_boxes(sample, config) {
        t.boxes
            .push(box_target(gt.center, gt.size_lwh, gt.yaw, gt.velocity));
        t.labels.push(DetClass::index(label));
        t.instance_tokens.push(gt.instance_token.clone());
    }
    t
}

/// Resamples a polyline to `n ≥ 2` points uniformly by arc length (first and last kept).
pub fn resample(points: &[[f32; 2]], n: usize) -> Vec<[f32; 2]> {
    let pts: Vec<DVec2> = points
        .iter()
        .map(|p| DVec2::new(p[0] as f64, p[1] as f64))
        .collect();
    momad_dataloader::geometry::resample_polyline(&pts, n.max(2))
        .into_iter()
        .map(|p| [p.x as f32, p.y as f32])
        .collect()
}

/// Map targets of a sample, resampled to `model.map.num_points`.
pub fn map_targets(sample: &Sample, config: &ModelConfig) -> MapTargets {
    let mut t = MapTargets::default();
    for el in sample.map.iter().filter(|e| e.points.len() >= 2) {
        t.polylines
            .push(resample(&el.points, config.map.num_points));
        t.labels.push(el.class.index());
        t.closed.push(el.closed);
    }
    t
}

/// Stage-1 targets of a batch.
pub fn stage_one_targets(samples: &[&Sample], config: &ModelConfig) -> StageOneTargets {
    StageOneTargets {
        det: samples.iter().map(|s| det_targets(s, config)).collect(),
        map: samples.iter().map(|s| map_targets(s, config)).collect(),
        depth: Vec::new(),
        center: Vec::new(),
    }
}

/// The driving command a planner supervises and selects for: the 3 s command
/// (`Sample::command`) for 6-step models, the 6 s command (`Sample::command_6s`) for 12-step
/// models (the reference's 6 s variant).
pub fn plan_command(sample: &Sample, planner: &PlannerConfig) -> usize {
    if planner.ego_future_steps > STEPS_3S {
        sample.command_6s.index()
    } else {
        sample.command.index()
    }
}

/// [`plan_command`] of every sample: what a stage-2 [`ModelInput::commands`] must hold.
pub fn plan_commands(samples: &[&Sample], planner: &PlannerConfig) -> Vec<usize> {
    samples.iter().map(|s| plan_command(s, planner)).collect()
}

/// Futures of a sample's detection targets (same boxes and order as [`det_targets`]), cut or
/// padded (invalid) to `planner.agent_future_steps`.
pub fn agent_futures(
    sample: &Sample,
    config: &ModelConfig,
    planner: &PlannerConfig,
) -> AgentFutures {
    let n = planner.agent_future_steps;
    let mut f = AgentFutures::default();
    for (gt, _) in target_boxes(sample, config) {
        let mut offsets = gt.future.offsets.clone();
        let mut mask = gt.future.mask.clone();
        offsets.resize(n, [0.0; 2]);
        mask.resize(n, false);
        f.offsets.push(offsets);
        f.masks.push(mask);
    }
    f
}

/// The ego target of a sample: the first `planner.ego_future_steps` steps of its future, its
/// [`plan_command`] and its ego status.
pub fn ego_target(sample: &Sample, planner: &PlannerConfig) -> EgoTarget {
    let n = planner.ego_future_steps;
    let mut offsets = sample.ego_future.offsets.clone();
    let mut mask = sample.ego_future.mask.clone();
    offsets.resize(n, [0.0; 2]);
    mask.resize(n, false);
    EgoTarget {
        offsets,
        mask,
        command: plan_command(sample, planner),
        ego_status: sample.ego_status.to_vec(),
    }
}

/// Stage-2 targets of a batch.
pub fn stage_two_targets(
    samples: &[&Sample],
    config: &ModelConfig,
    planner: &PlannerConfig,
) -> StageTwoTargets {
    StageTwoTargets {
        stage_one: stage_one_targets(samples, config),
        agents: samples
            .iter()
            .map(|s| agent_futures(s, config, planner))
            .collect(),
        ego: samples.iter().map(|s| ego_target(s, planner)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn affine_is_applied_in_pixel_space() {
        // lidar2img: pixel u' = 100·x/y + 50, v' = 100·(−z)/y + 40, w' = y
        let l2i = [
            [100.0f32, 50.0, 0.0, 0.0],
            [0.0, 40.0, -100.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        // resize by 0.5 then shift left by 10 px
        let a = [[0.5, 0.0, -10.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]];
        let p = augmented_projection(&l2i, &a);
        let (x, y, z) = (2.0f32, 10.0f32, -1.0f32);
        let h: Vec<f32> = (0..3)
            .map(|r| p[r][0] * x + p[r][1] * y + p[r][2] * z + p[r][3])
            .collect();
        let (u, v) = (h[0] / h[2], h[1] / h[2]);
        let (u0, v0) = (100.0 * x / y + 50.0, 100.0 * -z / y + 40.0);
        assert!((u - (0.5 * u0 - 10.0)).abs() < 1e-4, "{u}");
        assert!((v - 0.5 * v0).abs() < 1e-4, "{v}");
    }

    #[test]
    fn box_targets_and_resampling() {
        let t = box_target([1.0, 2.0, -1.0], [4.0, 2.0, 1.5], 0.3, None);
        assert!(
            (t[3] - 4f32.ln()).abs() < 1e-6 && (t[6] - 0.3f32.sin()).abs() < 1e-6 && t[8] == 0.0
        );
        let r = resample(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]], 5);
        assert_eq!(r.len(), 5);
        assert!((r[2][0] - 2.0).abs() < 1e-6 && r[2][1].abs() < 1e-6);
        let ring = resample(
            &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]],
            9,
        );
        assert_eq!(ring[0], ring[8]);
    }
}
