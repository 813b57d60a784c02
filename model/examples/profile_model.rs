use burn::prelude::*;
use momad_model::bench::synthetic_batch;
use momad_model::dfa::CameraGeometry;
use momad_model::head::{DetHeadInput, MapHeadInput};
use momad_model::{InstanceBankState, ModelConfig, PerceptionConfig, Preset};
use std::time::Instant;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let preset = if args.get(1).map(|s| s.as_str()) == Some("paper") {
        Preset::Paper
    } else {
        Preset::Tiny
    };
    let ad = args.iter().any(|a| a == "--ad");
    let cfg = ModelConfig::preset(preset);
    let device = if ad {
        Device::flex().autodiff()
    } else {
        Device::flex()
    };
    let p = PerceptionConfig::new(cfg.clone(), None)
        .unwrap()
        .init(&device);
    for _ in 0..2 {
        let (input, _) = synthetic_batch(&cfg, 1, 0, 0, &device);
        let t = Instant::now();
        let [b, n, c, h, w] = input.images.dims();
        let stages = p.backbone.forward(
            input.images.clone().reshape([b * n, c, h, w]),
            cfg.fpn.first_stage,
        );
        let _ = momad_model::host::to_f32(stages.last().unwrap().clone().sum());
        let t1 = Instant::now();
        let feats = momad_model::dfa::FeatureMaps::new(p.neck.forward(stages), b, n);
        let _ = momad_model::host::to_f32(feats.flat.clone().sum());
        let t2 = Instant::now();
        let cams = CameraGeometry {
            projection: input.projection.clone(),
            image_wh: [cfg.image_width as f32, cfg.image_height as f32],
        };
        let st = vec![InstanceBankState::empty()];
        let det = p
            .det
            .forward(DetHeadInput {
                features: &feats,
                cameras: &cams,
                states: &st,
                frames: &input.frames,
                noise_seeds: None,
            })
            .unwrap();
        let _ = momad_model::host::to_f32(det.instance_feature.clone().sum());
        let t3 = Instant::now();
        let map = p
            .map
            .forward(MapHeadInput {
                features: &feats,
                cameras: &cams,
                states: &st,
                frames: &input.frames,
                noise_seeds: None,
            })
            .unwrap();
        let _ = momad_model::host::to_f32(map.instance_feature.clone().sum());
        let t4 = Instant::now();
        println!(
            "backbone {:.3} fpn {:.3} det {:.3} map {:.3}",
            (t1 - t).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t3 - t2).as_secs_f64(),
            (t4 - t3).as_secs_f64()
        );
    }
}
