//! `momad-worker`: the worker process. It owns a backend and a model replica, walks its scene
//! streams, all-reduces gradients with its peers over iceoryx2 shared memory every step, and
//! applies the identical optimiser step on every rank.
#![warn(missing_docs)]

pub mod anchors;
pub mod backend_device;
pub mod batch;
pub mod center_targets;
pub mod checkpoint;
pub mod collective;
pub mod config;
pub mod control;
pub mod eval_worker;
pub mod momad_workload;
pub mod optim;
pub mod params;
pub mod plan;
pub mod process;
pub mod run_dir;
pub mod runner;
pub mod stage;
pub mod worker_error;
pub mod workload;
