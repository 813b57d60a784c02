//! [`Workload`]: the model-specific half of a data-parallel training step, as seen by the
//! [`crate::runner`]. The runner owns the process-level machinery (stream sampler, collective,
//! optimiser, checkpoints, control plane); a workload owns the model replica's inputs: its frames,
//! the batch building, the forward/backward pass and the per-slot temporal state.

use std::path::Path;

use burn::module::Module;
use burn::optim::GradientsParams;
use momad_dataloader::stream::SlotFrame;

use crate::worker_error::WorkerError;

/// Loss values of one step on one rank.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LocalLoss {
    /// This rank's share of the total loss. Every term is normalised by a **global** count
    /// (positives over the global batch, or the global number of samples), so summing the shares
    /// over ranks gives the loss of the global batch.
    pub total: f64,
    /// This rank's share of every named term, in a fixed order (identical on every rank).
    pub terms: Vec<(String, f64)>,
}

/// Time spent inside [`Workload::forward_backward`] (milliseconds).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PassTimings {
    /// Waiting for prepared inputs (images decoded, batch built).
    pub data_wait_ms: f64,
    /// Forward pass and loss.
    pub forward_ms: f64,
    /// Backward pass.
    pub backward_ms: f64,
}

/// The model-specific part of training.
pub trait Workload {
    /// The module being trained (on an autodiff device).
    type Model: Module + Clone;

    /// Called once before the first step with the sampler at the position the run starts from
    /// (after a resume): start background loading here.
    fn begin(&mut self, sampler: &momad_dataloader::stream::StreamSampler);

    /// Parameter path prefixes trained with `train.backbone_lr_mult`.
    fn backbone_prefixes(&self) -> Vec<&'static str>;

    /// Forward and backward for this rank's slots of one step. `all` holds the frame of every
    /// global slot (for global normalisers); `mine` is this rank's part of it. Resets the
    /// temporal state of slots whose frame starts a new group.
    ///
    /// # Errors
    /// A [`WorkerError`] naming the frame or input that failed.
    fn forward_backward(
        &mut self,
        model: &Self::Model,
        step: u64,
        all: &[SlotFrame],
        mine: &[SlotFrame],
    ) -> Result<(GradientsParams, LocalLoss, PassTimings), WorkerError>;

    /// Writes the temporal state of this rank's slots into `dir` (one file per global slot).
    ///
    /// # Errors
    /// Write errors, naming the file.
    fn save_slots(&self, dir: &Path) -> Result<(), WorkerError>;

    /// Restores the temporal state of this rank's slots from `dir`.
    ///
    /// # Errors
    /// Missing or malformed files, naming them.
    fn load_slots(&mut self, dir: &Path) -> Result<(), WorkerError>;
}
