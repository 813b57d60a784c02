//! The dense auxiliary targets of a real synthetic frame. Depth: the lidar points read back
//! through the tree source land in every camera, at the sizes of the model's own FPN levels, with
//! depths inside the clip range that grow with the image row towards the horizon (ground
//! points), and the depth branch's loss on them is finite, positive and has a gradient. Centre
//! heatmaps (`model.center`): every box in front of a camera peaks in its class's plane at the
//! cell its centre projects to, at the head's output sizes, and the loss trains the backbone.

mod overfit_support;

use std::sync::Arc;

use burn::prelude::*;
use momad_dataloader::image_pipeline::{AugConfig, ImageConfig, ImagePipeline};
use momad_dataloader::source::{FrameSource, TreeSource};
use momad_model::config::NUM_DET_CLASSES;
use momad_model::loss::center_loss::center_loss;
use momad_model::loss::stage_one_loss;
use momad_model::{ModelConfig, Perception, PerceptionConfig, PerceptionOutput, SlotState};
use momad_worker::batch::{augmented_projection, depth_targets, model_input, stage_one_targets};
use momad_worker::center_targets::center_targets;
use overfit_support::{load_images, synthetic_frames};

/// A freshly initialised perception (seed 3) and its training forward pass on one sample.
fn training_forward(
    config: &ModelConfig,
    sample: &momad_dataloader::sample::Sample,
    images: &[momad_dataloader::image_pipeline::ProcessedImage],
) -> (Perception, PerceptionOutput) {
    let device = Device::flex().autodiff();
    device.seed(3);
    let perception = PerceptionConfig::new(config.clone(), None)
        .unwrap()
        .init(&device);
    let input = model_input(
        &[sample],
        &[images.to_vec()],
        Some(vec![1]),
        config,
        None,
        &device,
    )
    .unwrap();
    let (out, _) = perception
        .forward(&input, &[SlotState::new_group()])
        .unwrap();
    (perception, out)
}

#[test]
fn depth_targets_fit_the_model_and_train_it() {
    let (dir, samples) = synthetic_frames("depth", 1, 1, 5);
    let source: Arc<dyn FrameSource> = Arc::new(TreeSource::new(&dir.0, samples.clone()));
    let points = source
        .lidar_points(0)
        .expect("the lidar file reads")
        .expect("a tree source has lidar");
    assert!(points.len() > 1000, "{} points", points.len());

    let config = ModelConfig::default();
    let mut image_cfg = ImageConfig::new(config.image_width as u32, config.image_height as u32);
    image_cfg.aug = AugConfig::none();
    let pipeline = ImagePipeline::new(image_cfg);
    let sample = &source.samples()[0];
    let images = load_images(&dir.0, sample, &pipeline);
    let t = depth_targets(sample, &images, &points, &config);
    assert_eq!(t.levels.len(), config.depth.levels);

    // the sizes are those of the model's FPN levels
    let (perception, out) = training_forward(&config, sample, &images);
    let depth = out.depth.as_ref().expect("training runs the depth branch");
    for (l, (pred, target)) in depth.iter().zip(&t.levels).enumerate() {
        let [bn, one, h, w] = pred.dims();
        assert_eq!((bn, one), (6, 1));
        assert_eq!(target.len(), bn * h * w, "level {l}");
        let valid: Vec<f32> = target.iter().copied().filter(|d| *d > 0.0).collect();
        assert!(
            valid.iter().all(|d| (0.1..=60.0).contains(d)),
            "level {l}: depths outside the clip range"
        );
        assert!(
            valid.len() * 10 > target.len(),
            "level {l}: only {} of {} cells have a point",
            valid.len(),
            target.len()
        );
        if l == 0 {
            // front camera: the nearest ground is at the bottom row, farther up the image
            let row_mean = |y: usize| {
                let v: Vec<f32> = (0..w)
                    .map(|x| target[y * w + x])
                    .filter(|d| *d > 0.0)
                    .collect();
                v.iter().sum::<f32>() / v.len().max(1) as f32
            };
            assert!(
                row_mean(h - 1) < row_mean(h / 2),
                "bottom {} vs middle {}",
                row_mean(h - 1),
                row_mean(h / 2)
            );
        }
    }

    // the loss term exists, is finite and positive, and reaches the backbone
    let mut targets = stage_one_targets(&[sample], &config);
    targets.depth = vec![Some(t)];
    let loss = stage_one_loss(&out, &targets, &config, None).unwrap();
    let values = loss.values();
    let (_, d) = values
        .iter()
        .find(|(n, _)| n == "depth_loss")
        .expect("a depth_loss term");
    assert!(d.is_finite() && *d > 0.0, "depth loss {d}");
    let grads = loss.total.backward();
    let conv = &perception.depth.as_ref().unwrap().convs[0];
    let g = conv.weight.val().grad(&grads).expect("depth conv gradient");
    let norm: f32 = g.abs().sum().into_scalar();
    assert!(norm > 0.0);
}

#[test]
fn center_targets_peak_at_the_projected_box_centres_and_train_the_backbone() {
    let (dir, samples) = synthetic_frames("center", 1, 1, 5);
    let source: Arc<dyn FrameSource> = Arc::new(TreeSource::new(&dir.0, samples.clone()));
    let mut config = ModelConfig::default();
    config.center.enabled = true;
    config.center.levels = 2;
    let mut image_cfg = ImageConfig::new(config.image_width as u32, config.image_height as u32);
    image_cfg.aug = AugConfig::none();
    let pipeline = ImagePipeline::new(image_cfg);
    let sample = &source.samples()[0];
    let images = load_images(&dir.0, sample, &pipeline);
    let mut targets = stage_one_targets(&[sample], &config);
    let det = &targets.det[0];
    assert!(det.labels.len() >= 3, "{} boxes", det.labels.len());
    let t = center_targets(sample, &images, det, &config);
    assert_eq!(t.levels.len(), 2);

    // every box whose centre is in front of a camera and inside its image peaks there, in its
    // class's plane; the normaliser counts exactly those
    let (h, w) = (config.image_height as f32, config.image_width as f32);
    let mut expected = 0;
    for (c, (cam, img)) in sample.cameras.iter().zip(&images).enumerate() {
        let p = augmented_projection(&cam.lidar2img, &img.affine);
        for (b, &label) in det.boxes.iter().zip(&det.labels) {
            let row = |r: usize| p[r][0] * b[0] + p[r][1] * b[1] + p[r][2] * b[2] + p[r][3];
            let z = row(2);
            let (u, v) = (row(0) / z, row(1) / z);
            if z < 0.5 || !(u >= 0.0 && v >= 0.0 && u < w && v < h) {
                continue;
            }
            expected += 1;
            for (l, level) in t.levels.iter().enumerate() {
                let stride = (1usize << (2 + config.fpn.first_stage + l)) as f32;
                let (lh, lw) = ((h / stride).ceil() as usize, (w / stride).ceil() as usize);
                let (x, y) = ((u / stride) as usize, (v / stride) as usize);
                let cell = level[((c * NUM_DET_CLASSES + label) * lh + y) * lw + x];
                assert_eq!(cell, 1.0, "camera {c}, class {label}, level {l}");
            }
        }
    }
    assert!(expected >= 3, "only {expected} centres in view");
    assert_eq!(t.centres, vec![expected; 2]);
    for level in &t.levels {
        assert!(level.iter().all(|v| (0.0..=1.0).contains(v)));
        let peaks = level.iter().filter(|v| **v == 1.0).count();
        assert!(
            peaks >= 1 && peaks <= expected,
            "{peaks} peaks for {expected} centres"
        );
    }

    // the head's outputs have the targets' sizes, and the loss reaches the backbone
    let (perception, out) = training_forward(&config, sample, &images);
    let pred = out
        .center
        .as_ref()
        .expect("training runs the centre branch");
    for (p, level) in pred.iter().zip(&t.levels) {
        let [bn, c, ph, pw] = p.dims();
        assert_eq!((bn, c), (6, NUM_DET_CLASSES));
        assert_eq!(level.len(), bn * c * ph * pw);
    }
    targets.center = vec![t];
    let loss = stage_one_loss(&out, &targets, &config, None).unwrap();
    let values = loss.values();
    let (_, v) = values
        .iter()
        .find(|(n, _)| n == "center_loss")
        .expect("a center_loss term");
    assert!(v.is_finite() && *v > 0.0, "center loss {v}");
    // the centre term alone reaches the first convolution of the backbone
    let alone = center_loss(pred, &targets.center, 1.0, 1.0).unwrap();
    let grads = alone.backward();
    let stem = perception.backbone.stem_conv.weight.val().grad(&grads);
    assert!(stem.is_some_and(|g| g.abs().sum().into_scalar::<f32>() > 0.0));
}
