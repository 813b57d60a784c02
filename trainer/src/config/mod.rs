//! Experiment configs: TOML files with `extends = "other.toml"` inheritance and `--set key=value`
//! overrides, typed sections owned by the crates that build them, validation with errors that
//! name the key (and the file and line, or the `--set` that introduced it).
//!
//! Precedence: `--set` > the file named on the command line > the files it extends (nearest
//! first) > built-in defaults (the tiny preset).

mod job;
mod loader;

pub use job::{EvalConfig, JobConfig};
pub use loader::{ConfigError, ResolvedConfig, load, load_run_str, load_str, parse_set};
