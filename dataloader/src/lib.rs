//! `momad-dataloader`: everything between files on disk and plain per-keyframe [`sample::Sample`]s.
//!
//! It owns the nuScenes v1.0 reader ([`nuscenes`], [`assemble`], [`map_vector`]), dataset
//! validation and statistics ([`check`], [`inspect`], [`turning`]), MCAP scene shards
//! ([`shards`]), the streaming sampler ([`stream`]), the image pipeline and prefetch
//! ([`image_pipeline`], [`prefetch`]). It knows nothing about processes, Burn or the model; the
//! synthetic world that writes the datasets it reads is the `momad-synth` crate
//! (`dataloader/synth`). Frame and unit conventions: `docs/frames.md`.
#![warn(missing_docs)]

pub mod assemble;
pub mod check;
pub mod classes;
pub mod config;
pub mod foxglove;
pub mod foxglove_frame;
pub mod foxglove_writer;
pub mod geometry;
pub mod image_pipeline;
pub mod inspect;
pub mod loader;
pub mod map_vector;
pub mod nuscenes;
pub mod portable_math;
pub mod prefetch;
pub mod sample;
pub mod shards;
pub mod source;
pub mod split_source;
pub mod stream;
pub mod turning;
