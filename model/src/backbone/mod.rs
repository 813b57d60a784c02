//! Image backbone (ResNet) and neck (FPN).

pub mod basic_block;
pub mod bottleneck;
pub mod fpn;
pub mod norm;
pub mod resnet;

pub use fpn::{Fpn, FpnConfig};
pub use norm::{Norm, NormConfig};
pub use resnet::{ResNet, ResNetConfig};
