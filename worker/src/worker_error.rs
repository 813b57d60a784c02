//! [`WorkerError`]: what can fail inside a training or evaluation worker. Every variant names the
//! file, frame, step or rank involved; the coordinator receives the error's text as the
//! worker's failure message.

use std::path::PathBuf;

use momad_dataloader::loader::LoadError;
use momad_dataloader::split_source::OpenError;
use momad_dataloader::stream::StreamError;
use momad_model::{AnchorError, InputError};

use crate::backend_device::DeviceError;
use crate::batch::BatchError;
use crate::checkpoint::CheckpointError;
use crate::collective::CollectiveError;
use crate::control::ControlError;

/// A failure inside a worker.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// A checkpoint, state, plan or config file.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The all-reduce or a barrier.
    #[error(transparent)]
    Collective(#[from] CollectiveError),
    /// The control plane to the coordinator.
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The sample stream (plan groups, sampler state).
    #[error(transparent)]
    Stream(#[from] StreamError),
    /// The anchors do not fit the model.
    #[error(transparent)]
    Anchor(#[from] AnchorError),
    /// The model rejected its inputs, states or targets.
    #[error(transparent)]
    Input(#[from] InputError),
    /// A batch could not be built from the samples.
    #[error(transparent)]
    Batch(#[from] BatchError),
    /// The configured device is unusable.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// `worker.json` holds a value the coordinator would have refused.
    #[error("worker.json: {0}")]
    Config(#[from] momad_dataloader::config::ConfigValueError),
    /// The data split could not be opened.
    #[error("cannot open split {split}: {source}")]
    OpenSplit {
        /// The split.
        split: String,
        /// Why.
        #[source]
        source: OpenError,
    },
    /// A frame could not be loaded.
    #[error("{context}: {source}")]
    Load {
        /// Which step or frame.
        context: String,
        /// Why.
        #[source]
        source: LoadError,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A line of a file is not the JSON it should be.
    #[error("{}:{line}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// 1-based line (0: the whole value).
        line: usize,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The background loader was never started.
    #[error("the loader was not started")]
    LoaderNotStarted,
    /// The background loader ended before the run did.
    #[error("the loader stopped early")]
    LoaderStopped,
    /// The loader delivered frames other than the sampler's.
    #[error("the loader is out of step with the sampler at step {step}")]
    LoaderOutOfStep {
        /// 1-based step.
        step: u64,
    },
    /// The hosts of a multi-host job do not split it evenly, or the rank is not on its host.
    #[error(
        "rank {rank} of {world} workers cannot be on host {host} of {hosts}: each host holds \
         world / hosts consecutive ranks"
    )]
    Placement {
        /// Global rank.
        rank: usize,
        /// Workers of the job.
        world: usize,
        /// The worker's host.
        host: usize,
        /// Hosts of the job.
        hosts: usize,
    },
    /// `plan.json` was made for another world size.
    #[error("plan.json is for {plan} workers but this job has {job}")]
    PlanWorldSize {
        /// Workers of the plan.
        plan: usize,
        /// Workers of this job.
        job: usize,
    },
    /// The training split is not the one the plan was made from.
    #[error("{0}")]
    PlanSamples(String),
    /// The coordinator never sent the start command.
    #[error("no start command from the coordinator")]
    NoStartCommand,
    /// The model reports more loss terms than the collective's tail holds.
    #[error("the model reports {terms} loss terms; at most {max} fit the collective")]
    TooManyLossTerms {
        /// Terms reported.
        terms: usize,
        /// Terms that fit.
        max: usize,
    },
    /// Too many steps in a row had a non-finite loss or gradient.
    #[error(
        "{streak} consecutive steps had a non-finite loss or gradient (last on rank(s) {ranks:?}); lower train.lr or check the data"
    )]
    NonFiniteStreak {
        /// Steps in a row.
        streak: u32,
        /// Ranks of the last one.
        ranks: Vec<usize>,
    },
    /// The ranks' parameters differ.
    #[error("parameter check: {0}")]
    ParameterCheck(#[source] CollectiveError),
    /// Burn could not (de)serialise the optimiser state.
    #[error("optimizer state: {0}")]
    OptimizerState(String),
    /// A checkpoint of another global batch (a config error, not damage).
    #[error(
        "checkpoint {} was written by {saved_world}×{saved_batch} slots but this run has {world}×{batch}",
        dir.display()
    )]
    CheckpointBatch {
        /// The checkpoint.
        dir: PathBuf,
        /// Its world size.
        saved_world: usize,
        /// Its per-rank batch.
        saved_batch: usize,
        /// This run's world size.
        world: usize,
        /// This run's per-rank batch.
        batch: usize,
    },
    /// A part of a checkpoint is unusable.
    #[error("checkpoint {}: {what}", dir.display())]
    CheckpointPart {
        /// The checkpoint.
        dir: PathBuf,
        /// Which part, and why.
        what: String,
    },
    /// Checkpoints exist but none can be loaded.
    #[error("no usable checkpoint in {}: {}", dir.display(), skipped.join("; "))]
    NoUsableCheckpoint {
        /// The checkpoints folder.
        dir: PathBuf,
        /// Why each was skipped.
        skipped: Vec<String>,
    },
    /// `train.init_from` names nothing loadable.
    #[error(
        "train.init_from = {}: not a weights file, checkpoint folder or run directory with checkpoints",
        path.display()
    )]
    InitFrom {
        /// The configured path.
        path: PathBuf,
    },
    /// The evaluation plan has no output file for this rank.
    #[error("no output file for rank {rank}")]
    NoOutputFile {
        /// The rank.
        rank: usize,
    },
    /// The model returned fewer predictions or states than slots.
    #[error("the model returned no {0}")]
    MissingOutput(&'static str),
    /// A prediction with a non-finite value.
    #[error(
        "sample {token} (scene {scene}): the prediction has a non-finite value in {what}; the checkpoint {} has diverged weights",
        checkpoint.display()
    )]
    NonFinitePrediction {
        /// Sample token.
        token: String,
        /// Scene name.
        scene: String,
        /// Which output.
        what: String,
        /// The checkpoint evaluated.
        checkpoint: PathBuf,
    },
    /// The model failed on one sample.
    #[error("{token}: {source}")]
    Sample {
        /// Sample token.
        token: String,
        /// Why.
        #[source]
        source: InputError,
    },
}

impl WorkerError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Io { path, source }
    }
}
