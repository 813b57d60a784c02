//! `momad bench …`: benchmarks that print figures (medians; `--json` prints one JSON object per
//! measurement). Nothing here runs in `cargo test`.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;
use clap::Subcommand;

use super::CliError;

/// Benchmark subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Loader throughput (samples/s with 6 images each) and per-stage breakdown.
    Loader {
        /// nuScenes dataroot or shard folder.
        dir: PathBuf,
        /// Version folder (trees).
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Split to read.
        #[arg(long, default_value = "synth_train")]
        split: String,
        /// Frames to load.
        #[arg(long, default_value_t = 100)]
        samples: usize,
        /// Model preset whose input size to produce.
        #[arg(long, default_value = "tiny")]
        preset: String,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Forward, backward and optimiser time and peak memory per sample of one model replica.
    Model {
        /// `tiny` or `paper`.
        #[arg(long, default_value = "tiny")]
        preset: String,
        /// Training stage (1 or 2).
        #[arg(long, default_value_t = 1)]
        stage: u32,
        /// Batch size.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Timed steps (after 1 warm-up step).
        #[arg(long, default_value_t = 5)]
        reps: usize,
        /// Recompute memory-bound activations in the backward pass.
        #[arg(long)]
        gradient_checkpointing: bool,
        /// Backends to measure one after the other, comma-separated (`flex`, `wgpu`, `tch-cpu`,
        /// `tch-cuda`, `cuda`; all but flex need their cargo feature).
        #[arg(long, value_delimiter = ',', default_value = "flex")]
        device: Vec<String>,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Numerical parity of other backends against flex on the tiny stage-1 and stage-2 models:
    /// forward outputs, loss terms, gradients and 3 AdamW steps (tolerances in
    /// `momad_model::parity`); exits non-zero when a bound does not hold.
    Parity {
        /// Backends to compare with flex, comma-separated (`tch-cpu`, `wgpu`, `cuda`, …).
        #[arg(long, value_delimiter = ',', required = true)]
        device: Vec<String>,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// All-reduce time and bandwidth over iceoryx2 shared memory, next to a memcpy; with
    /// `--hosts H`, the hierarchical all-reduce across H simulated hosts (MPI between them)
    /// against `MPI_Allreduce` over the same processes (needs the `mpi_allreduce_bench` binary).
    Allreduce {
        /// Ranks (processes); per host with `--hosts`.
        #[arg(long, default_value_t = 2)]
        world_size: usize,
        /// Simulated hosts (MPI processes under `mpirun`, TCP on loopback); 1 = this host only.
        #[arg(long, default_value_t = 1)]
        hosts: usize,
        /// Buffer sizes in MiB.
        #[arg(long, value_delimiter = ',', default_values_t = [1usize, 64, 256])]
        mib: Vec<usize>,
        /// Timed iterations per size.
        #[arg(long, default_value_t = 20)]
        iterations: usize,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
    /// Step-time breakdown (data wait, forward, backward, all-reduce, optimiser) of short real
    /// training runs at several world sizes.
    Train {
        /// Experiment config.
        #[arg(long, default_value = "configs/synth-tiny/stage1.toml")]
        config: PathBuf,
        /// Steps per run (the first two are not counted).
        #[arg(long, default_value_t = 20)]
        steps: u64,
        /// World sizes to run.
        #[arg(long, value_delimiter = ',', default_values_t = [1usize, 2])]
        world_sizes: Vec<usize>,
        /// Config overrides.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

/// Runs a benchmark.
pub fn run(cmd: BenchCommand) -> Result<(), CliError> {
    match cmd {
        BenchCommand::Loader {
            dir,
            version,
            split,
            samples,
            preset: p,
            json,
        } => bench_loader(dir, version, split, samples, p, json),
        BenchCommand::Model {
            preset: p,
            stage,
            batch,
            reps,
            gradient_checkpointing,
            device,
            json,
        } => bench_model(p, stage, batch, reps, gradient_checkpointing, device, json),
        BenchCommand::Parity { device, json } => bench_parity(device, json),
        BenchCommand::Allreduce {
            world_size,
            hosts,
            mib: sizes,
            iterations,
            json,
        } if hosts != 1 => super::bench_hosts::run(hosts, world_size, &sizes, iterations, json),
        BenchCommand::Allreduce {
            world_size,
            hosts: _,
            mib: sizes,
            iterations,
            json,
        } => {
            let exe = std::env::current_exe().context("cannot find the momad binary")?;
            let opts = momad_worker::collective::bench::AllReduceBenchOptions {
                world_size,
                sizes: sizes.iter().map(|m| m << 20).collect(),
                iterations,
                ..Default::default()
            };
            let records = momad_worker::collective::bench::run_allreduce_bench(&exe, &opts)
                .map_err(anyhow::Error::from)?;
            for r in records {
                if json {
                    println!(
                        "{}",
                        serde_json::to_string(&r).map_err(anyhow::Error::from)?
                    );
                } else {
                    println!(
                        "all-reduce {} ranks {:>8}: median {:>8.3} ms ({:.2} GB/s); memcpy {:.3} ms; ratio {:.2}×",
                        r.world_size,
                        mib(r.bytes),
                        r.median_ms,
                        r.gbps,
                        r.memcpy_median_ms,
                        r.median_ms / r.memcpy_median_ms
                    );
                }
            }
            Ok(())
        }
        BenchCommand::Train {
            config,
            steps,
            world_sizes,
            sets,
            json,
        } => bench_train(config, steps, world_sizes, sets, json),
    }
}

fn source_kind_name(k: momad_dataloader::config::SourceKind) -> &'static str {
    match k {
        momad_dataloader::config::SourceKind::Tree => "tree",
        momad_dataloader::config::SourceKind::Shards => "shards",
    }
}

fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64)
}

/// `momad bench loader`: read, decode and warp throughput of a split.
fn bench_loader(
    dir: PathBuf,
    version: String,
    split: String,
    samples: usize,
    p: String,
    json: bool,
) -> Result<(), CliError> {
    let model = super::model_preset(&p)?;
    let source_kind = if dir.join("splits.json").exists() && !dir.join(&version).exists() {
        momad_dataloader::config::SourceKind::Shards
    } else {
        momad_dataloader::config::SourceKind::Tree
    };
    let data = momad_dataloader::config::DataConfig {
        root: dir.clone(),
        source: source_kind,
        version,
        ..Default::default()
    };
    let source: Arc<dyn momad_dataloader::source::FrameSource> = Arc::from(
        momad_dataloader::split_source::open_split(&data, &split)
            .with_context(|| format!("cannot open {}", dir.display()))?,
    );
    let pipeline = momad_dataloader::image_pipeline::ImagePipeline::new(
        momad_dataloader::image_pipeline::ImageConfig::new(
            model.image_width as u32,
            model.image_height as u32,
        ),
    );
    let r = momad_dataloader::loader::bench_loader(source, &pipeline, samples)
        .map_err(anyhow::Error::from)?;
    if json {
        println!(
            "{}",
            serde_json::to_string(&r).map_err(anyhow::Error::from)?
        );
    } else {
        println!(
            "loader ({}): {} frames × {} images → {}×{}: {:.1} samples/s sequential, {:.1} samples/s prefetched; per frame: read {:.2} ms, decode {:.2} ms, warp+normalise {:.2} ms ({} rayon threads)",
            source_kind_name(source_kind),
            r.samples,
            r.images_per_sample,
            r.input[0],
            r.input[1],
            r.samples_per_s,
            r.prefetched_samples_per_s,
            r.read_ms,
            r.decode_ms,
            r.warp_ms,
            rayon::current_num_threads()
        );
    }
    Ok(())
}

/// `momad bench model`: the step breakdown of a preset on each device, side by side.
fn bench_model(
    p: String,
    stage: u32,
    batch: usize,
    reps: usize,
    gradient_checkpointing: bool,
    device: Vec<String>,
    json: bool,
) -> Result<(), CliError> {
    use momad_worker::backend_device::DeviceChoice;
    let devices = device
        .iter()
        .map(|d| {
            DeviceChoice::parse(d).map_err(|e| CliError::Usage(anyhow::anyhow!("--device: {e}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    for d in &devices {
        d.probe(0, &[]).map_err(|e| CliError::Usage(e.into()))?;
    }
    let model = super::model_preset(&p)?;
    let cfg = momad_model::BenchConfig {
        model,
        stage,
        batch_size: batch,
        warmup: 1,
        reps,
        seed: 0,
        gradient_checkpointing,
    };
    let mut steps = Vec::new();
    for d in devices {
        let device = d.device(0, &[]).map_err(anyhow::Error::from)?.autodiff();
        let r = momad_model::bench_model(&cfg, &device).map_err(anyhow::Error::from)?;
        steps.push((d, r.step_s));
        if json {
            let mut v = serde_json::to_value(&r).map_err(anyhow::Error::from)?;
            v["bench"] = "model".into();
            v["preset"] = p.clone().into();
            v["stage"] = stage.into();
            v["device"] = d.name().into();
            println!("{v}");
        } else {
            println!(
                "model {p} stage {stage} on {d}, batch {batch}, {} parameters: per sample forward {:.3} s, loss {:.3} s, backward {:.3} s, optimiser {:.3} s, step {:.3} s; inference {:.3} s/frame ({:.1} frames/s); peak host memory {} per sample (RSS high-water {})",
                r.parameters,
                r.forward_s,
                r.loss_s,
                r.backward_s,
                r.optimizer_s,
                r.step_s,
                r.inference_s,
                1.0 / r.inference_s,
                r.peak_bytes_per_sample
                    .map(mib)
                    .unwrap_or_else(|| "n/a".into()),
                r.peak_rss_bytes.map(mib).unwrap_or_else(|| "n/a".into()),
            );
        }
    }
    if let [(first, base), rest @ ..] = steps.as_slice()
        && !rest.is_empty()
        && !json
    {
        let ratios: Vec<String> = rest
            .iter()
            .map(|(d, s)| format!("{d} {:.2}×", base / s))
            .collect();
        println!(
            "speed relative to {first} (step time {first} / device): {}",
            ratios.join(", ")
        );
    }
    Ok(())
}

/// `momad bench parity`: forward, loss and gradient differences of each device against flex.
fn bench_parity(device: Vec<String>, json: bool) -> Result<(), CliError> {
    use momad_worker::backend_device::DeviceChoice;
    let mut failures = Vec::new();
    for name in &device {
        let d = DeviceChoice::parse(name)
            .map_err(|e| CliError::Usage(anyhow::anyhow!("--device: {e}")))?;
        d.probe(0, &[]).map_err(|e| CliError::Usage(e.into()))?;
        let dev = d.device(0, &[]).map_err(anyhow::Error::from)?;
        let t0 = std::time::Instant::now();
        let stages = [
            momad_model::parity::stage_parity(&dev, false),
            momad_model::parity::stage_parity(&dev, true),
        ];
        let training = momad_model::parity::training_parity(&dev, 3);
        let mut violations: Vec<String> = stages.iter().flat_map(|s| s.violations()).collect();
        violations.extend(training.violations());
        if json {
            let v = serde_json::json!({
                "bench": "parity",
                "device": d.name(),
                "stages": stages,
                "training": training,
                "violations": violations,
                "seconds": t0.elapsed().as_secs_f64(),
            });
            println!("{v}");
        } else {
            for s in &stages {
                println!("parity {d} vs flex, {}", s.summary());
            }
            println!("parity {d} vs flex, {}", training.summary());
            for v in &violations {
                println!("parity {d} vs flex: FAILED {v}");
            }
        }
        failures.extend(violations.into_iter().map(|v| format!("{d}: {v}")));
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(CliError::Failed(anyhow::anyhow!(
            "{} parity bound(s) do not hold: {}",
            failures.len(),
            failures.join("; ")
        )))
    }
}

/// `momad bench train`: the training step's breakdown at each world size.
fn bench_train(
    config: PathBuf,
    steps: u64,
    world_sizes: Vec<usize>,
    sets: Vec<String>,
    json: bool,
) -> Result<(), CliError> {
    for ws in world_sizes {
        let mut all = sets.clone();
        all.extend([
            format!("train.world_size={ws}"),
            format!("train.steps={steps}"),
            "train.checkpoint_every=0".into(),
            "train.param_hash_every=0".into(),
        ]);
        let resolved = crate::config::load(&config, &all).map_err(|e| CliError::Usage(e.into()))?;
        let run_dir = PathBuf::from("target")
            .join("bench")
            .join(format!("train-ws{ws}"));
        let _ = std::fs::remove_dir_all(&run_dir);
        super::train::train_resolved(&resolved, &run_dir, false, false, None)?;
        let metrics = momad_worker::run_dir::RunDir::new(&run_dir).metrics();
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&metrics)
            .with_context(|| format!("cannot read {}", metrics.display()))?
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .skip(2)
            .collect();
        let col = |k: &str| median(lines.iter().filter_map(|l| l[k].as_f64()).collect());
        let step = col("step_ms");
        let ar = col("allreduce_ms");
        let samples = (ws * resolved.config.train.batch) as f64;
        let record = serde_json::json!({
            "bench": "train",
            "world_size": ws,
            "batch": resolved.config.train.batch,
            "steps": lines.len(),
            "step_ms": step,
            "data_wait_ms": col("data_wait_ms"),
            "forward_ms": col("forward_ms"),
            "backward_ms": col("backward_ms"),
            "allreduce_ms": ar,
            "optim_ms": col("optim_ms"),
            "host_copy_ms": col("host_copy_ms"),
            "allreduce_share": ar / step,
            "samples_per_s": samples / (step / 1e3),
        });
        if json {
            println!("{record}");
        } else {
            println!(
                "train world_size {ws}: step {step:.1} ms (data wait {:.1}, forward {:.1}, backward {:.1}, all-reduce+sync {ar:.1} = {:.1}%, optimiser {:.1}; gradient copies device↔host {:.1}); {:.2} samples/s",
                col("data_wait_ms"),
                col("forward_ms"),
                col("backward_ms"),
                100.0 * ar / step,
                col("optim_ms"),
                col("host_copy_ms"),
                samples / (step / 1e3)
            );
        }
    }
    Ok(())
}
