//! The synthetic nuScenes world (in progress).

pub mod arc_path;
pub mod config;
pub mod error;
pub mod obb;
pub mod polyline;
pub mod raster;
pub mod seed;
pub mod signal;
pub mod summary;
pub mod token;
pub mod town;

pub use config::SynthConfig;
pub use error::SynthError;
pub use summary::{SynthProgress, SynthSummary};
pub mod agent;
pub mod ego;
pub mod pedestrian;
pub mod scenario;
pub mod track;
pub mod traffic;
pub mod lidar;
pub mod render;
pub mod rig;
