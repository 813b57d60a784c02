//! Checkpoints cross backends (LibTorch on the CPU ↔ flex): one seed gives the same initial
//! weights on both, and weights written on one load bit-exactly on the other.
//!
//! `scripts/install-libtorch.sh && source target/libtorch/env.sh &&
//! cargo test --release -p momad-worker --features tch --test backend_checkpoint`
#![cfg(feature = "tch")]

use momad_dataloader::config::DataConfig;
use momad_worker::backend_device::DeviceChoice;
use momad_worker::checkpoint::{MissingParams, load_weights, named_params, save_weights};
use momad_worker::config::{CommConfig, TrainConfig, WorkerConfig};
use momad_worker::process::build_model;

fn config(device: DeviceChoice, seed: u64) -> WorkerConfig {
    WorkerConfig {
        data: DataConfig::default(),
        model: momad_model::ModelConfig::default(),
        train: TrainConfig {
            device,
            seed,
            stage: 2,
            init_from: Some("unused".into()),
            ..TrainConfig::default()
        },
        comm: CommConfig::default(),
        planner: momad_model::PlannerConfig::default(),
    }
}

fn model(device: DeviceChoice, seed: u64) -> momad_model::MomadModel {
    let dev = device.device(0, &[]).expect("compiled in");
    build_model(&config(device, seed), None, &dev).expect("the default config builds")
}

#[test]
fn a_seed_gives_the_same_weights_and_checkpoints_load_across_backends() {
    let flex = model(DeviceChoice::Flex, 3);
    let torch = model(DeviceChoice::TchCpu, 3);
    let reference = named_params(&flex);
    assert!(reference.len() > 100, "{} tensors", reference.len());
    assert_eq!(
        named_params(&torch),
        reference,
        "same seed, different initial weights"
    );

    let dir = std::env::temp_dir().join(format!("momad-backend-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // flex → tch: a tch model of another seed takes the flex weights exactly.
    let other = model(DeviceChoice::TchCpu, 4);
    assert_ne!(
        named_params(&other),
        reference,
        "seeds 3 and 4 give the same weights"
    );
    let path = dir.join("flex.safetensors");
    save_weights(&flex, &path).unwrap();
    let (loaded, report) = load_weights(other, &path, MissingParams::Error).unwrap();
    assert_eq!(report.loaded, reference.len());
    assert_eq!(named_params(&loaded), reference);
    // tch → flex.
    let path = dir.join("tch.safetensors");
    save_weights(&loaded, &path).unwrap();
    let (back, _) =
        load_weights(model(DeviceChoice::Flex, 5), &path, MissingParams::Error).unwrap();
    assert_eq!(named_params(&back), reference);
    std::fs::remove_dir_all(&dir).ok();
}
