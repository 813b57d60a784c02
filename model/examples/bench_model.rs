use burn::prelude::*;
use momad_model::{BenchConfig, ModelConfig, Preset, bench_model, describe};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let preset = if args.get(1).map(|s| s.as_str()) == Some("paper") {
        Preset::Paper
    } else {
        Preset::Tiny
    };
    let batch: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let reps: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(5);
    let cfg = ModelConfig::preset(preset);
    if args.iter().any(|a| a == "--describe") {
        println!("{}", describe(&cfg));
    }
    let ckpt = args.iter().any(|a| a == "--ckpt");
    let r = bench_model(
        &BenchConfig {
            model: cfg,
            stage: 1,
            batch_size: batch,
            warmup: 1,
            reps,
            seed: 0,
            gradient_checkpointing: ckpt,
        },
        &Device::flex(),
    )
    .unwrap();
    println!("{r:#?}");
}
