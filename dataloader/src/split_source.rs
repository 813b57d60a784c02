//! Opening one split of a dataset as a [`FrameSource`]: a nuScenes tree is loaded and its
//! samples assembled, or the split's scenes are read from a folder of MCAP shards.

use std::path::PathBuf;

use crate::assemble::{AssembleConfig, AssembleError, SampleAssembler};
use crate::config::{DataConfig, SourceKind};
use crate::nuscenes::database::{Database, DatabaseError};
use crate::nuscenes::splits::{SplitError, parse_slice, take_scenes};
use crate::shards::ShardSource;
use crate::source::{FrameSource, SourceError, TreeSource};

/// Failure to open a split.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The nuScenes tree could not be loaded.
    #[error(transparent)]
    Database(#[from] DatabaseError),
    /// A sample could not be assembled.
    #[error(transparent)]
    Assemble(#[from] AssembleError),
    /// The shard folder could not be read.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// The shard folder does not define the split.
    #[error("{dir}: split `{split}` is not in its splits.json (known: {known})")]
    UnknownShardSplit {
        /// The shard folder.
        dir: PathBuf,
        /// The split asked for.
        split: String,
        /// The splits it has.
        known: String,
    },
    /// A `name[:n]` slice that does not parse or is too long.
    #[error(transparent)]
    Split(#[from] SplitError),
    /// The split has no samples.
    #[error("split `{split}` of {root} has no samples")]
    EmptySplit {
        /// The split.
        split: String,
        /// The dataroot or shard folder.
        root: PathBuf,
    },
}

/// Opens split `split` of the dataset `cfg` describes (a tree is assembled, shards are read);
/// `split` may be sliced as `name[:n]`, its first `n` scenes.
///
/// # Errors
/// See [`OpenError`]; every variant names the file, split or token.
pub fn open_split(cfg: &DataConfig, split: &str) -> Result<Box<dyn FrameSource>, OpenError> {
    let source: Box<dyn FrameSource> = match cfg.source {
        SourceKind::Tree => {
            let db = Database::load(&cfg.root, &cfg.version)?;
            let assembler = SampleAssembler::new(&db, AssembleConfig::default())?;
            let samples = assembler.assemble_split(split)?;
            Box::new(TreeSource::new(&cfg.root, samples))
        }
        SourceKind::Shards => {
            let probe = ShardSource::open(&cfg.root, Some(&[]))?;
            let (name, first) = parse_slice(split)?;
            let Some(scenes) = probe.splits().get(name).cloned() else {
                return Err(OpenError::UnknownShardSplit {
                    dir: cfg.root.clone(),
                    split: name.into(),
                    known: probe
                        .splits()
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", "),
                });
            };
            let scenes = take_scenes(split, name, scenes, first)?;
            Box::new(ShardSource::open(&cfg.root, Some(&scenes))?)
        }
    };
    if source.samples().is_empty() {
        return Err(OpenError::EmptySplit {
            split: split.into(),
            root: cfg.root.clone(),
        });
    }
    Ok(source)
}
