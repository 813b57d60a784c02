//! Robust instance denoising.

pub mod instance_denoiser;

pub use instance_denoiser::{InstanceDenoiser, InstanceDenoiserConfig, gaussian_noise};
