//! The nuScenes v1.0 reader: typed tables ([`tables`]), the loaded database with the devkit's
//! derived fields ([`database`]), the map expansion ([`map_expansion`]), the CAN bus expansion
//! ([`can_bus`]) and the scene splits ([`splits`], [`official_splits`]).
//!
//! Real and synthetic trees are read identically; nothing here knows which one it is reading.

pub mod can_bus;
pub mod database;
pub mod map_expansion;
#[rustfmt::skip] // generated data table (tests/oracles/gen_official_splits.py)
pub mod official_splits;
pub mod splits;
pub mod tables;

pub use can_bus::{CanBusError, CanBusScene};
pub use database::{Database, DatabaseError, Table};
pub use map_expansion::{LineLayer, MapExpansion, MapExpansionError, PolygonLayer};
pub use splits::{SplitError, Splits};
pub use tables::{Modality, TableError, TableName, Tables};
