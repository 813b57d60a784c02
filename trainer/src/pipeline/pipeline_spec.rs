//! [`PipelineSpec`]: a pipeline file.
//!
//! ```toml
//! name = "quickstart"                 # run root: runs/<name> (default: the file name)
//! stage1 = "stage1.toml"              # stage-1 config (relative to this file)
//!
//! [set]                               # optional: overrides for every run of the pipeline
//! "train.world_size" = 2
//!
//! [[stage2]]                          # one or more stage-2 runs, each from the stage-1 run
//! name = "momad"                      # its directory: runs/<name>/<this name>
//! config = "stage2.toml"
//! set = { "planner.variant" = "momad" }
//!
//! [[stage2]]
//! name = "sparsedrive"
//! config = "stage2.toml"
//! set = { "planner.variant" = "sparsedrive" }
//! ```
//!
//! Each stage-2 run gets `train.init_from = <root>/stage1`, then its own `set`, then the command
//! line's `--set` overrides (which apply to every run).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::sweep::sweep_spec::value_text;

/// Directory name of the stage-1 run inside the pipeline root.
pub const STAGE1_DIR: &str = "stage1";

/// Why a pipeline file cannot be used. Every variant names the file and, where it applies, the
/// run or key.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The file could not be read.
    #[error("cannot read pipeline file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, or not the pipeline layout.
    #[error("{path}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A run's config does not resolve (nothing has been run).
    #[error("pipeline run `{run}`: {source}")]
    Config {
        /// The run name.
        run: String,
        /// The loader's error, naming the key.
        source: crate::config::ConfigError,
    },
    /// A run's config is not of the stage its place in the pipeline needs.
    #[error(
        "pipeline run `{run}` ({config}): train.stage is {found}, but this run must be stage {expected}"
    )]
    Stage {
        /// The run name.
        run: String,
        /// Its config file.
        config: PathBuf,
        /// The stage it has.
        found: u8,
        /// The stage it needs.
        expected: u8,
    },
}

/// One stage-2 run of a pipeline.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTwoRun {
    /// Name (its directory and its row label in the comparison).
    pub name: String,
    /// Its config, resolved against the pipeline file's folder.
    pub config: PathBuf,
    /// Its overrides, `key=value`.
    pub sets: Vec<String>,
}

/// A parsed pipeline file.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineSpec {
    /// The pipeline file.
    pub path: PathBuf,
    /// Name (default run root `runs/<name>`).
    pub name: String,
    /// The stage-1 config.
    pub stage1: PathBuf,
    /// Overrides for every run, `key=value`.
    pub sets: Vec<String>,
    /// The stage-2 runs, in file order.
    pub stage2: Vec<StageTwoRun>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PipelineFile {
    name: Option<String>,
    stage1: String,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
    stage2: Vec<StageTwoFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StageTwoFile {
    name: String,
    config: String,
    #[serde(default)]
    set: BTreeMap<String, toml::Value>,
}

fn sets_of(table: &BTreeMap<String, toml::Value>) -> Vec<String> {
    table
        .iter()
        .map(|(k, v)| format!("{k}={}", value_text(v)))
        .collect()
}

impl PipelineSpec {
    /// Reads and checks a pipeline file.
    ///
    /// # Errors
    /// [`PipelineError::Read`] or, as [`PipelineSpec::parse`], [`PipelineError::Syntax`].
    pub fn read(path: &Path) -> Result<Self, PipelineError> {
        let text = std::fs::read_to_string(path).map_err(|source| PipelineError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses the text of the pipeline file `path`.
    ///
    /// # Errors
    /// [`PipelineError::Syntax`]: bad TOML, an unknown key, no stage-2 run, or a bad or repeated
    /// run name.
    pub fn parse(path: &Path, text: &str) -> Result<Self, PipelineError> {
        let syntax = |message: String| PipelineError::Syntax {
            path: path.to_path_buf(),
            message,
        };
        let table: toml::Table =
            toml::from_str(text).map_err(|e| syntax(e.message().to_string()))?;
        if !table.contains_key("stage1") {
            return Err(syntax(
                "no `stage1` key: a pipeline file names its stage-1 config and its [[stage2]] runs \
                 (to train a single experiment config use `momad train --config`)"
                    .into(),
            ));
        }
        let file: PipelineFile = table
            .try_into()
            .map_err(|e: toml::de::Error| syntax(e.message().to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        if file.stage2.is_empty() {
            return Err(syntax("needs at least one [[stage2]] run".into()));
        }
        let mut stage2 = Vec::with_capacity(file.stage2.len());
        for run in file.stage2 {
            let ok = !run.name.is_empty()
                && run
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
                && !run.name.starts_with('.');
            if !ok || run.name == STAGE1_DIR {
                return Err(syntax(format!(
                    "stage-2 run name `{}` must be a plain directory name (letters, digits, - _ .) other than `{STAGE1_DIR}`",
                    run.name
                )));
            }
            if stage2.iter().any(|r: &StageTwoRun| r.name == run.name) {
                return Err(syntax(format!("two stage-2 runs are named `{}`", run.name)));
            }
            stage2.push(StageTwoRun {
                name: run.name,
                config: dir.join(run.config),
                sets: sets_of(&run.set),
            });
        }
        let name = file.name.unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "pipeline".into())
        });
        Ok(Self {
            path: path.to_path_buf(),
            name,
            stage1: dir.join(file.stage1),
            sets: sets_of(&file.set),
            stage2,
        })
    }

    /// The default run root, `runs/<name>`.
    pub fn default_root(&self) -> PathBuf {
        PathBuf::from("runs").join(&self.name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = r#"
name = "qs"
stage1 = "stage1.toml"
[set]
"train.steps" = 4
[[stage2]]
name = "momad"
config = "stage2.toml"
[[stage2]]
name = "sparsedrive"
config = "stage2.toml"
set = { "planner.variant" = "sparsedrive" }
"#;

    #[test]
    fn parses_runs_paths_and_overrides() {
        let s = PipelineSpec::parse(Path::new("configs/x/quick.toml"), FILE).unwrap();
        assert_eq!(s.name, "qs");
        assert_eq!(s.stage1, Path::new("configs/x/stage1.toml"));
        assert_eq!(s.sets, vec!["train.steps=4"]);
        assert_eq!(s.stage2.len(), 2);
        assert_eq!(s.stage2[1].config, Path::new("configs/x/stage2.toml"));
        assert_eq!(s.stage2[1].sets, vec![r#"planner.variant="sparsedrive""#]);
        assert_eq!(s.default_root(), Path::new("runs/qs"));
    }

    #[test]
    fn bad_files_name_the_problem() {
        let p = Path::new("p.toml");
        let e = PipelineSpec::parse(p, "extends = \"base.toml\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("stage1") && e.contains("momad train"), "{e}");
        let e = PipelineSpec::parse(p, "stage1 = \"a.toml\"\nstage2 = []\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least one"), "{e}");
        let dup = "stage1 = \"a.toml\"\n[[stage2]]\nname = \"m\"\nconfig = \"b.toml\"\n[[stage2]]\nname = \"m\"\nconfig = \"b.toml\"\n";
        assert!(
            PipelineSpec::parse(p, dup)
                .unwrap_err()
                .to_string()
                .contains("two stage-2 runs")
        );
        let bad = "stage1 = \"a.toml\"\n[[stage2]]\nname = \"../x\"\nconfig = \"b.toml\"\n";
        assert!(
            PipelineSpec::parse(p, bad)
                .unwrap_err()
                .to_string()
                .contains("plain directory name")
        );
        let unknown =
            "stage1 = \"a.toml\"\nsteps = 3\n[[stage2]]\nname = \"m\"\nconfig = \"b.toml\"\n";
        assert!(
            PipelineSpec::parse(p, unknown)
                .unwrap_err()
                .to_string()
                .contains("steps")
        );
    }
}
