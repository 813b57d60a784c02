//! End-to-end tests that run the real `momad` binary (built by `cargo test --release`).
//!
//! Modules:
//! - `train`: multi-process training — determinism, world-size equivalence, run-dir contents;
//! - `resume`: stop and resume continue bit-identically;
//! - `faults`: dead, stopped and lost processes, restarts, concurrent jobs, non-finite steps;
//! - `hardening`: PID 1 coordinators, coordinator death, agreed stops on signals, the step
//!   watchdog, the run-directory lock, corrupt checkpoints;
//! - `config_errors`: bad configs and arguments fail with messages naming the key;
//! - `data`: dataset commands on good and broken trees;
//! - `experiments`: pipeline, evaluation, sweeps, reports;
//! - `learning`: one synthetic scene is fitted by stage 1 and stage 2 (floors on AP, L2, speed
//!   R², input-dependent plan selection);
//! - `mpi_launcher` (feature `mpi`, run by `scripts/test-backends.sh`): `momad train --launcher
//!   mpi` as simulated hosts under `mpirun` — equivalence with one host, a killed worker, resume,
//!   mismatched configs.

#[macro_use]
mod util;

mod config_errors;
mod data;
mod experiments;
mod faults;
mod hardening;
mod learning;
#[cfg(feature = "mpi")]
mod mpi_launcher;
mod resume;
mod train;
