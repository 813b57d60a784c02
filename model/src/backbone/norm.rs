//! The backbone's normalisation layer: BatchNorm or GroupNorm, chosen by `model.norm`.
//!
//! Dimension legend: N images (B·cameras), C channels, H×W spatial.

use burn::nn::{BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig};
use burn::prelude::*;

use crate::config::NormKind;

/// Configuration of a [`Norm`].
#[derive(Config, Debug)]
pub struct NormConfig {
    /// Which normalisation.
    pub kind: NormKind,
    /// Channels.
    pub channels: usize,
    /// Upper bound on GroupNorm groups (the largest divisor of `channels` not above it is used).
    #[config(default = 32)]
    pub max_groups: usize,
}

/// BatchNorm or GroupNorm over the channel axis.
#[derive(Module, Debug)]
pub enum Norm {
    /// Batch statistics in training, running statistics in eval.
    Batch(BatchNorm),
    /// Per-sample group statistics.
    Group(GroupNorm),
}

impl NormConfig {
    /// Builds the layer.
    pub fn init(&self, device: &Device) -> Norm {
        match self.kind {
            NormKind::BatchNorm => Norm::Batch(BatchNormConfig::new(self.channels).init(device)),
            NormKind::GroupNorm => {
                let groups = group_count(self.channels, self.max_groups);
                Norm::Group(GroupNormConfig::new(groups, self.channels).init(device))
            }
        }
    }
}

/// The largest divisor of `channels` that is at most `max_groups` (at least 1).
pub fn group_count(channels: usize, max_groups: usize) -> usize {
    (1..=max_groups.min(channels).max(1))
        .rev()
        .find(|g| channels.is_multiple_of(*g))
        .unwrap_or(1)
}

impl Norm {
    /// Normalises `x`.
    ///
    /// # Shapes
    /// - x: `[N, C, H, W]` → `[N, C, H, W]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Norm::Batch(n) => n.forward(x),
            Norm::Group(n) => n.forward(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_count_divides() {
        assert_eq!(group_count(16, 32), 16);
        assert_eq!(group_count(48, 32), 24);
        assert_eq!(group_count(64, 32), 32);
        assert_eq!(group_count(7, 4), 1);
    }
}
