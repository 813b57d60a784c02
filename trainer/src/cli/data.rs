//! `momad data …`: dataset commands.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Subcommand;
use momad_synth::{SynthConfig, SynthProgress};

use super::CliError;

/// Dataset subcommands.
#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Write the synthetic nuScenes world (exact nuScenes v1.0 layout) into a folder.
    Synth {
        /// Output folder (created; a non-empty folder not made by `data synth` is refused).
        #[arg(long)]
        out: PathBuf,
        /// Scenes to generate.
        #[arg(long, default_value_t = SynthConfig::default().scenes)]
        scenes: usize,
        /// Keyframes per scene (2 Hz).
        #[arg(long, default_value_t = SynthConfig::default().frames_per_scene)]
        frames_per_scene: usize,
        /// Seed (the output is byte-identical for a seed).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Camera image size, WIDTHxHEIGHT.
        #[arg(long, default_value = "320x180", value_parser = parse_size)]
        image_size: (u32, u32),
        /// nuScenes version folder.
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Map locations (2–4).
        #[arg(long, default_value_t = SynthConfig::default().locations)]
        locations: usize,
    },
    /// Print scenes / samples per split, the Turning share, class and command histograms.
    Inspect {
        /// nuScenes dataroot.
        dir: PathBuf,
        /// Version folder.
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Turning threshold ε (metres of lateral change between 0.5 s and 3 s).
        #[arg(long, default_value_t = momad_dataloader::turning::DEFAULT_TURNING_THRESHOLD_M)]
        turning_threshold_m: f64,
    },
    /// Validate a nuScenes tree and list every problem found (exit code 1 if any).
    Check {
        /// nuScenes dataroot.
        dir: PathBuf,
        /// Version folder.
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Skip decoding every JPEG (faster on large trees).
        #[arg(long)]
        no_decode: bool,
    },
    /// Write the Turning split (scenes with a turning sample) as JSON.
    Turning {
        /// nuScenes dataroot.
        dir: PathBuf,
        /// Version folder.
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Split to select from (default: the whole version).
        #[arg(long)]
        split: Option<String>,
        /// Threshold ε in metres.
        #[arg(long, default_value_t = momad_dataloader::turning::DEFAULT_TURNING_THRESHOLD_M)]
        threshold_m: f64,
        /// Output file (default: DIR/<version>/turning.json).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Compute the k-means det/map/motion/plan anchor file the model loads (`train.anchors`).
    Kmeans {
        /// nuScenes dataroot.
        dir: PathBuf,
        /// Output file (JSON).
        #[arg(long)]
        out: PathBuf,
        /// Version folder.
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Training split the anchors are computed from.
        #[arg(long, default_value = "synth_train")]
        split: String,
        /// Model preset whose anchor counts to use (`tiny` or `paper`).
        #[arg(long, default_value = "tiny")]
        preset: String,
        /// k-means seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Pack scenes into per-scene MCAP shards (zstd, indexed) that training can stream from.
    Pack {
        /// nuScenes dataroot.
        dir: PathBuf,
        /// Output folder for `scene-NNNN.mcap` and `splits.json`.
        #[arg(long)]
        out: PathBuf,
        /// Version folder.
        #[arg(long, default_value = "v1.0-mini")]
        version: String,
        /// Only this split (default: every scene).
        #[arg(long)]
        split: Option<String>,
    },
}

fn open_db(
    dir: &std::path::Path,
    version: &str,
) -> anyhow::Result<momad_dataloader::nuscenes::Database> {
    momad_dataloader::nuscenes::Database::load(dir, version)
        .with_context(|| format!("cannot load {} ({version})", dir.display()))
}

fn assemble(
    db: &momad_dataloader::nuscenes::Database,
    split: Option<&str>,
) -> anyhow::Result<Vec<momad_dataloader::sample::Sample>> {
    let a = momad_dataloader::assemble::SampleAssembler::new(
        db,
        momad_dataloader::assemble::AssembleConfig::default(),
    )?;
    Ok(match split {
        Some(s) => a.assemble_split(s)?,
        None => a.assemble_all()?,
    })
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, e.g. 320x180, got {s}"))?;
    let w = w.trim().parse().map_err(|_| format!("bad width in {s}"))?;
    let h = h.trim().parse().map_err(|_| format!("bad height in {s}"))?;
    Ok((w, h))
}

/// A progress bar that relabels itself per stage (hidden when stderr is not a terminal).
pub(crate) fn stage_bar() -> impl FnMut(&str, usize, usize) {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let mut current = String::new();
    move |stage: &str, done: usize, total: usize| {
        if stage != current {
            current = stage.to_string();
            bar.set_message(current.clone());
            bar.set_length(total as u64);
        }
        bar.set_position(done as u64);
        if stage == "done" {
            bar.finish_and_clear();
        }
    }
}

/// Generates the synthetic world (shared by `data synth` and `train`'s auto-generation).
pub(crate) fn synth(
    cfg: &SynthConfig,
    out: &std::path::Path,
) -> anyhow::Result<momad_synth::SynthSummary> {
    let mut bar = stage_bar();
    let summary = momad_synth::generate(cfg, out, &mut |p: SynthProgress| {
        bar(p.stage, p.done, p.total)
    })
    .with_context(|| format!("cannot generate the synthetic dataset in {}", out.display()))?;
    bar("done", 0, 0);
    Ok(summary)
}

/// Runs a dataset subcommand.
pub fn run(cmd: DataCommand) -> Result<(), CliError> {
    match cmd {
        DataCommand::Synth {
            out,
            scenes,
            frames_per_scene,
            seed,
            image_size,
            version,
            locations,
        } => {
            let cfg = SynthConfig {
                scenes,
                frames_per_scene,
                seed,
                image_width: image_size.0,
                image_height: image_size.1,
                version,
                locations,
                ..SynthConfig::default()
            };
            cfg.validate().map_err(|e| CliError::Usage(e.into()))?;
            let t = std::time::Instant::now();
            let s = synth(&cfg, &out)?;
            println!(
                "wrote {} scenes, {} samples, {} files ({:.1} MB) to {} in {:.1} s",
                s.scenes,
                s.samples,
                s.files,
                s.bytes as f64 / 1e6,
                out.display(),
                t.elapsed().as_secs_f64()
            );
            Ok(())
        }
        DataCommand::Inspect {
            dir,
            version,
            turning_threshold_m,
        } => {
            let db = open_db(&dir, &version)?;
            let samples = assemble(&db, None)?;
            let stats = momad_dataloader::inspect::DatasetStats::compute(
                &db,
                &samples,
                turning_threshold_m,
            )
            .map_err(anyhow::Error::from)?;
            println!("{stats}");
            Ok(())
        }
        DataCommand::Check {
            dir,
            version,
            no_decode,
        } => check(dir, version, no_decode),
        DataCommand::Turning {
            dir,
            version,
            split,
            threshold_m,
            out,
        } => {
            let db = open_db(&dir, &version)?;
            let samples = assemble(&db, split.as_deref())?;
            let t = momad_dataloader::turning::TurningSplit::compute(&samples, threshold_m);
            let out = out.unwrap_or_else(|| dir.join(&version).join("turning.json"));
            t.write(&out).map_err(anyhow::Error::from)?;
            println!(
                "{} of {} scenes are turning scenes (ε = {threshold_m} m): {}; wrote {}",
                t.scenes.len(),
                db.scene.len(),
                t.scenes.join(", "),
                out.display()
            );
            Ok(())
        }
        DataCommand::Kmeans {
            dir,
            out,
            version,
            split,
            preset,
            seed,
        } => kmeans(dir, out, version, split, preset, seed),
        DataCommand::Pack {
            dir,
            out,
            version,
            split,
        } => pack(dir, out, version, split),
    }
}

/// `momad data check`: every problem of the tree, one per line.
fn check(dir: PathBuf, version: String, no_decode: bool) -> Result<(), CliError> {
    let opts = momad_dataloader::check::CheckOptions {
        decode_images: !no_decode,
        ..Default::default()
    };
    let problems = momad_dataloader::check::check_tree_with(&dir, &version, &opts);
    for p in &problems {
        println!("{p}");
    }
    if problems.is_empty() {
        println!("{} ({version}): no problems found", dir.display());
        Ok(())
    } else {
        Err(CliError::Failed(anyhow::anyhow!(
            "{} problem(s) in {}",
            problems.len(),
            dir.display()
        )))
    }
}

/// `momad data kmeans`: the anchor set of a training split.
fn kmeans(
    dir: PathBuf,
    out: PathBuf,
    version: String,
    split: String,
    preset: String,
    seed: u64,
) -> Result<(), CliError> {
    let model = super::model_preset(&preset)?;
    let db = open_db(&dir, &version)?;
    let samples = assemble(&db, Some(&split))?;
    let settings = momad_worker::anchors::AnchorSettings {
        seed,
        ..Default::default()
    };
    let set = momad_worker::anchors::compute_anchor_set(&samples, &model, &settings);
    set.write(&out).map_err(anyhow::Error::from)?;
    println!(
        "wrote anchors for {} training samples to {}: det {:?}, map {:?}, motion {:?}, plan {:?}",
        samples.len(),
        out.display(),
        set.det.shape,
        set.map.shape,
        set.motion.shape,
        set.plan.shape
    );
    Ok(())
}

/// `momad data pack`: the tree as MCAP scene shards.
fn pack(
    dir: PathBuf,
    out: PathBuf,
    version: String,
    split: Option<String>,
) -> Result<(), CliError> {
    let db = open_db(&dir, &version)?;
    let samples = assemble(&db, split.as_deref())?;
    let splits =
        momad_dataloader::nuscenes::Splits::load(&dir, &version).map_err(anyhow::Error::from)?;
    let mut table = std::collections::BTreeMap::new();
    let present: std::collections::BTreeSet<&str> =
        db.scene.rows().iter().map(|s| s.name.as_str()).collect();
    for name in splits.names() {
        if let Ok(scenes) = splits.scenes(&name) {
            let scenes: Vec<String> = scenes
                .into_iter()
                .filter(|s| present.contains(s.as_str()))
                .collect();
            if !scenes.is_empty() {
                table.insert(name, scenes);
            }
        }
    }
    let source = momad_dataloader::source::TreeSource::new(&dir, samples);
    let mut bar = stage_bar();
    let summary =
        momad_dataloader::shards::pack(&source, &table, &out, &mut |d, t| bar("pack", d, t))
            .map_err(anyhow::Error::from)?;
    bar("done", 0, 0);
    println!(
        "packed {} samples of {} scenes into {} ({} messages, {:.1} MB)",
        summary.samples,
        summary.files,
        out.display(),
        summary.messages,
        summary.bytes as f64 / 1e6
    );
    Ok(())
}
