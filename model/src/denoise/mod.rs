//! Robust instance denoising.

pub mod instance_denoiser;

pub use instance_denoiser::{gaussian_noise, InstanceDenoiser, InstanceDenoiserConfig};
