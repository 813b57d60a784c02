//! Test support shared by the workspace's tests (a dev-dependency only; nothing ships it):
//!
//! - [`TreeBuilder`]: a nuScenes v1.0 tree from the reader's own typed records
//!   (`momad_dataloader::nuscenes::tables`), so every tree a test writes has the one schema the
//!   reader and the synthetic world use;
//! - [`fixture`]: tiny devkit-loadable trees from a programmatic spec (analytic ego and object
//!   motion, so tests can hand-compute every expected value), written through [`TreeBuilder`];
//! - [`oracles`]: where the tests find the Python oracles that `tests/oracles/setup.sh` installs.

pub mod fixture;
pub mod oracles;
mod tree_builder;

pub use tree_builder::{TreeBuilder, chain_links};
