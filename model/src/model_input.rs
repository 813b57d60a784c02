//! What a forward pass takes besides the temporal state.

use burn::prelude::*;

use crate::frame_meta::FrameMeta;

/// One batch of model inputs (B slots, N cameras).
#[derive(Debug, Clone)]
pub struct ModelInput {
    /// Normalised images `[B, N, 3, H, W]`.
    pub images: Tensor<5>,
    /// Lidar → input-image pixel projection `[B, N, 4, 4]` (image augmentation included).
    pub projection: Tensor<4>,
    /// Time and pose per slot.
    pub frames: Vec<FrameMeta>,
    /// Driving command per slot (`Command::index`); used by stage 2 only.
    pub commands: Vec<usize>,
    /// Per-slot seeds of the training noise (denoising); `None` means evaluation: no noise.
    pub noise_seeds: Option<Vec<u64>>,
    /// Focal length `f_x` (input pixels, augmentation included) of every camera, `[B·N]`;
    /// `Some` in training switches the dense depth branch on (`None`: not computed).
    pub depth_focal: Option<Vec<f32>>,
}

impl ModelInput {
    /// Batch size B.
    pub fn batch_size(&self) -> usize {
        self.frames.len()
    }
}
