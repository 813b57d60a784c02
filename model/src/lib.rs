//! `momad-model`: the Burn modules of MomAD — sparse perception (ResNet + FPN backbone,
//! deformable feature aggregation, detection and map heads with temporal instance banks, robust
//! instance denoising), their losses and Hungarian matching, anchor files and k-means, and model
//! description / benchmark helpers.
//!
//! Modules carry no backend type parameter (Burn 0.22): the backend is the [`burn::prelude::Device`]
//! passed to every `FooConfig::init`. Temporal state is a value ([`SlotState`]) passed into
//! and out of the forward pass; no module holds hidden state. The model never reads dataset
//! metadata and knows nothing about processes or parallelism.
#![warn(missing_docs)]

pub mod backbone;
pub mod config;
pub mod denoise;
pub mod dfa;
pub mod error;
pub mod frame_meta;
pub mod head;
pub mod host;
pub mod nn;
pub mod temporal;

pub use config::{DenoiseTarget, ModelConfig, NormKind, Preset};
pub use error::{AnchorError, ConfigError, InputError};
