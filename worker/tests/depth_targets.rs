//! Dense depth targets of a real synthetic frame: the lidar points read back through the tree
//! source land in every camera, at the sizes of the model's own FPN levels, with depths inside
//! the clip range that grow with the image row towards the horizon (ground points), and the
//! depth branch's loss on them is finite, positive and has a gradient.

mod overfit_support;

use std::sync::Arc;

use burn::prelude::*;
use momad_dataloader::image_pipeline::{AugConfig, ImageConfig, ImagePipeline};
use momad_dataloader::source::{FrameSource, TreeSource};
use momad_model::loss::stage_one_loss;
use momad_model::{ModelConfig, PerceptionConfig, SlotState};
use momad_worker::batch::{depth_targets, model_input, stage_one_targets};
use overfit_support::{load_images, synthetic_frames};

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
    let device = Device::flex().autodiff();
    device.seed(3);
    let perception = PerceptionConfig::new(config.clone(), None)
        .unwrap()
        .init(&device);
    let input = model_input(
        &[sample],
        std::slice::from_ref(&images),
        Some(vec![1]),
        &config,
        None,
        &device,
    )
    .unwrap();
    let (out, _) = perception
        .forward(&input, &[SlotState::new_group()])
        .unwrap();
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
