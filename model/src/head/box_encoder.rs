//! Anchor encoder of the detection head (`SparseBox3DEncoder`, decoupled mode): four branches for
//! position, size, yaw and velocity, concatenated (D/2 + D/8 + D/8 + D/4 = D).
//!
//! Dimension legend: B batch, A anchors, D embedding.

use burn::prelude::*;

use crate::nn::{LinearReluLn, LinearReluLnConfig};

/// Configuration of a [`BoxAnchorEncoder`].
#[derive(Config, Debug)]
pub struct BoxAnchorEncoderConfig {
    /// Embedding width D (a multiple of 8).
    pub embed_dims: usize,
}

/// Embeds 11-d box states.
#[derive(Module, Debug)]
pub struct BoxAnchorEncoder {
    /// `(x, y, z) → D/2`.
    pub pos: LinearReluLn,
    /// `(log l, log w, log h) → D/8`.
    pub size: LinearReluLn,
    /// `(sin, cos) → D/8`.
    pub yaw: LinearReluLn,
    /// `(vx, vy, vz) → D/4`.
    pub vel: LinearReluLn,
}

impl BoxAnchorEncoderConfig {
    /// Builds the encoder.
    pub fn init(&self, device: &Device) -> BoxAnchorEncoder {
        let d = self.embed_dims;
        let branch = |input, width| LinearReluLnConfig::new(input, width, 1, 2).init(device);
        BoxAnchorEncoder {
            pos: branch(3, d / 2),
            size: branch(3, d / 8),
            yaw: branch(2, d / 8),
            vel: branch(3, d / 4),
        }
    }
}

impl BoxAnchorEncoder {
    /// # Shapes
    /// - anchor: `[B, A, 11]` → `[B, A, D]`
    pub fn forward(&self, anchor: Tensor<3>) -> Tensor<3> {
        let [b, a, _] = anchor.dims();
        let part = |r: std::ops::Range<usize>| anchor.clone().slice([0..b, 0..a, r]);
        Tensor::cat(
            vec![
                self.pos.forward(part(0..3)),
                self.size.forward(part(3..6)),
                self.yaw.forward(part(6..8)),
                self.vel.forward(part(8..11)),
            ],
            2,
        )
    }
}
