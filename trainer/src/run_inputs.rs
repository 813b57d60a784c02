//! The inputs of a run directory, written before any worker starts: `config.toml` (the resolved
//! config), `worker.json`, `plan.json` (the shard plan of the training split) and
//! `anchors.json`; and the synthetic dataset, generated first when the config asks for it.
//!
//! Used by `momad train`, `momad pipeline` and `momad sweep` through the CLI, which only adds the
//! progress bar of the generation.

use std::path::{Path, PathBuf};

use momad_dataloader::config::DataConfig;
use momad_dataloader::split_source::{OpenError, open_split};
use momad_dataloader::stream::StreamError;
use momad_model::AnchorError;
use momad_synth::{SynthError, SynthProgress, SynthSummary};
use momad_worker::checkpoint::{CheckpointError, write_json};
use momad_worker::config::WorkerConfig;
use momad_worker::plan::ShardPlan;

use crate::config::ResolvedConfig;
use crate::run_dir::RunDir;

/// Why a run directory could not be prepared; every variant names the file, split or key (the
/// underlying error is its [`source`](std::error::Error::source)).
#[derive(Debug, thiserror::Error)]
pub enum RunInputsError {
    /// `train.init_from` names nothing.
    #[error(
        "train.init_from = {}: no such file or directory (train the stage-1 run first, e.g. \
         `momad train --config configs/synth-tiny/stage1.toml`, or run both stages with `momad pipeline`)",
        .0.display()
    )]
    MissingInit(PathBuf),
    /// The synthetic dataset could not be generated.
    #[error("cannot generate the synthetic dataset in {}", root.display())]
    Generate {
        /// `data.root`.
        root: PathBuf,
        /// The generator's error.
        source: SynthError,
    },
    /// The training split could not be opened.
    #[error("cannot open training split `{split}` of {}", root.display())]
    OpenSplit {
        /// `data.train_split`.
        split: String,
        /// `data.root`.
        root: PathBuf,
        /// The reader's error.
        source: OpenError,
    },
    /// The split has too few sequences for the slots.
    #[error("cannot plan the training streams")]
    Plan(#[from] StreamError),
    /// A file of the run directory could not be written.
    #[error("cannot create run directory {}", path.display())]
    CreateDir {
        /// The run directory.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// `config.toml` could not be written.
    #[error("cannot write {}", path.display())]
    WriteConfig {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// `worker.json` or `plan.json` could not be written.
    #[error(transparent)]
    Write(#[from] CheckpointError),
    /// `train.anchors` could not be read.
    #[error("train.anchors = {}", path.display())]
    ReadAnchors {
        /// `train.anchors`.
        path: PathBuf,
        /// The anchor file's error.
        source: AnchorError,
    },
    /// The anchor set does not fit the model.
    #[error("the anchor set does not fit the model")]
    AnchorsFit(#[source] AnchorError),
    /// `anchors.json` could not be written.
    #[error("cannot write {}", path.display())]
    WriteAnchors {
        /// The file.
        path: PathBuf,
        /// The anchor file's error.
        source: AnchorError,
    },
}

/// Whether [`ensure_data`] will generate the synthetic dataset: `cfg.root` is missing and
/// `data.synth.generate_if_missing` is on.
pub fn needs_generation(cfg: &DataConfig) -> bool {
    !cfg.root.exists() && cfg.synth.generate_if_missing
}

/// Generates the synthetic dataset into `cfg.root` when it is missing and
/// `data.synth.generate_if_missing` is on; `progress` sees the generator's stages. Returns what
/// was generated, `None` when nothing had to be.
///
/// # Errors
/// [`RunInputsError::Generate`].
pub fn ensure_data(
    cfg: &DataConfig,
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<Option<SynthSummary>, RunInputsError> {
    if !needs_generation(cfg) {
        return Ok(None);
    }
    let s = &cfg.synth;
    let synth = momad_synth::SynthConfig {
        scenes: s.scenes,
        frames_per_scene: s.frames_per_scene,
        seed: s.seed,
        image_width: s.image_width,
        image_height: s.image_height,
        version: cfg.version.clone(),
        locations: s.locations,
        ..momad_synth::SynthConfig::default()
    };
    momad_synth::generate(&synth, &cfg.root, progress)
        .map(Some)
        .map_err(|source| RunInputsError::Generate {
            root: cfg.root.clone(),
            source,
        })
}

/// Writes the run directory's inputs (`config.toml`, `worker.json`, `plan.json`,
/// `anchors.json`) for `resolved`, after checking `train.init_from` and generating the data if
/// needed (see [`ensure_data`]); returns the shard plan.
///
/// # Errors
/// Any [`RunInputsError`].
pub fn prepare_run(
    resolved: &ResolvedConfig,
    run_dir: &Path,
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<ShardPlan, RunInputsError> {
    let cfg = &resolved.config;
    if let Some(init) = &cfg.train.init_from
        && !init.exists()
    {
        return Err(RunInputsError::MissingInit(init.clone()));
    }
    ensure_data(&cfg.data, progress)?;
    let source = open_split(&cfg.data, &cfg.data.train_split).map_err(|source| {
        RunInputsError::OpenSplit {
            split: cfg.data.train_split.clone(),
            root: cfg.data.root.clone(),
            source,
        }
    })?;
    let plan = ShardPlan::new(
        source.samples(),
        cfg.train.world_size,
        cfg.train.batch,
        cfg.train.seed,
        cfg.data.sequences_per_scene,
    )?;
    let run = RunDir::new(run_dir);
    run.create().map_err(|source| RunInputsError::CreateDir {
        path: run_dir.to_path_buf(),
        source,
    })?;
    std::fs::write(run.config(), resolved.to_toml()).map_err(|source| {
        RunInputsError::WriteConfig {
            path: run.config(),
            source,
        }
    })?;
    let wc = WorkerConfig {
        data: cfg.data.clone(),
        model: cfg.model.clone(),
        train: cfg.train.clone(),
        comm: cfg.comm.clone(),
        planner: cfg.planner.clone(),
    };
    write_json(&run.worker_config(), &wc)?;
    plan.save(run_dir)?;
    let anchors = match &cfg.train.anchors {
        Some(p) => {
            momad_model::AnchorSet::read(p).map_err(|source| RunInputsError::ReadAnchors {
                path: p.clone(),
                source,
            })?
        }
        None => momad_worker::anchors::compute_anchor_set(
            source.samples(),
            &cfg.model,
            &momad_worker::anchors::AnchorSettings {
                seed: cfg.train.seed,
                ..Default::default()
            },
        ),
    };
    anchors
        .check_fits(&cfg.model)
        .map_err(RunInputsError::AnchorsFit)?;
    let anchors_path = run.anchors();
    anchors
        .write(&anchors_path)
        .map_err(|source| RunInputsError::WriteAnchors {
            path: anchors_path,
            source,
        })?;
    Ok(plan)
}
