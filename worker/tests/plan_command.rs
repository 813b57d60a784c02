//! The driving command a batch carries follows the planner's horizon: the 3 s command for 6-step
//! models, the 6 s command for 12-step ones — in training and in evaluation alike, since both
//! build their input with `batch::model_input`.

mod overfit_support;

use burn::prelude::*;
use momad_dataloader::image_pipeline::{AugConfig, ImageConfig, ImagePipeline};
use momad_model::{ModelConfig, PlannerConfig};
use momad_worker::batch::model_input;
use overfit_support::{load_images, synthetic_frames};

#[test]
fn model_input_carries_the_command_of_the_horizon() {
    let (dir, samples) = synthetic_frames("command", 20, 0, 0);
    let config = ModelConfig::default();
    let mut image_cfg = ImageConfig::new(config.image_width as u32, config.image_height as u32);
    image_cfg.aug = AugConfig::none();
    let pipeline = ImagePipeline::new(image_cfg);
    let device = Device::flex();
    let three = PlannerConfig::default();
    let six = PlannerConfig {
        ego_future_steps: 12,
        ..PlannerConfig::default()
    };
    let mut differing = 0;
    for s in &samples {
        let images = load_images(&dir.0, s, &pipeline);
        let build = |planner: Option<&PlannerConfig>| {
            model_input(
                &[s],
                std::slice::from_ref(&images),
                None,
                &config,
                planner,
                &device,
            )
            .unwrap()
            .commands
        };
        assert_eq!(build(None), vec![s.command.index()]);
        assert_eq!(build(Some(&three)), vec![s.command.index()]);
        assert_eq!(build(Some(&six)), vec![s.command_6s.index()]);
        differing += usize::from(s.command != s.command_6s);
    }
    assert!(
        differing > 0,
        "the scene has a frame whose 3 s and 6 s commands differ"
    );
}
