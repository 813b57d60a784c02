//! The synthetic nuScenes world: a deterministic procedural town per location, traffic simulated
//! at 20 Hz, six rendered cameras, a ray-cast LIDAR_TOP and a CAN bus, written in the exact
//! nuScenes v1.0 on-disk layout so that the official nuscenes-devkit loads it.
//!
//! [`generate`] is the entry point. The pieces, one concept per module:
//! - geometry: [`arc_path`] (lines and arcs, the `arcline_path_3` model), [`polyline`], [`obb`];
//! - the world: [`town`] (roads, junctions, lanes, crossings, sidewalks, buildings), [`raster`]
//!   (ground materials at 10 px/m), [`signal`] (traffic lights);
//! - behaviour: [`agent`] (categories, sizes, looks, drivers), [`traffic`] (IDM, junction
//!   reservations, yielding), [`pedestrian`], [`ego`] (kinematic bicycle + pure pursuit),
//!   [`scenario`] (spawning, curation, collision removal), [`track`] (recorded states);
//! - sensors: [`rig`] (calibration), [`render`] (cameras), [`lidar`];
//! - files: the 13 tables (`momad_dataloader::nuscenes::tables`, the reader's records), [`map_expansion`], [`can_bus`], [`output`] (marker, atomic completion),
//!   [`token`], [`seed`] (per-stream RNGs).
//!
//! The generator's contract is `../shared/docs/reference/nuscenes_and_mcap_formats.md` §1–8; frame
//! conventions are `docs/frames.md`.

pub mod agent;
pub mod arc_path;
pub mod can_bus;
pub mod config;
pub mod ego;
pub mod error;
pub mod generate;
pub mod lidar;
pub mod map_expansion;
pub mod obb;
pub mod output;
pub mod pedestrian;
pub mod polyline;
pub mod raster;
pub mod render;
pub mod rig;
pub mod scenario;
pub mod seed;
pub mod signal;
pub mod summary;
pub mod token;
pub mod town;
pub mod track;
pub mod traffic;

pub use config::SynthConfig;
pub use error::SynthError;
pub use generate::generate;
pub use summary::{SynthProgress, SynthSummary};
