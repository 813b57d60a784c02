//! Scene splits with nuscenes-devkit 1.2.0 semantics.
//!
//! - The seven official names (`train`, `val`, `test`, `mini_train`, `mini_val`, `train_detect`,
//!   `train_track`) are hard-coded ([`super::official_splits`]) and need a matching version folder,
//!   as `create_splits_logs` and the eval loader assert: `train`/`val`/`train_detect`/`train_track`
//!   need a version ending in `trainval`, `mini_*` one ending in `mini`, `test` one ending in `test`.
//! - Any other name is a custom split read from `<root>/<version>/splits.json`
//!   (`{"name": ["scene-0001", …]}`); official names always win over a custom entry of that name.
//! - `name[:n]` is the first `n` scenes of split `name` in its listed order (e.g.
//!   `synth_train[:9]`, to trade scenes for passes at a fixed budget).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::official_splits;

/// Failure to resolve a split.
#[derive(Debug, thiserror::Error)]
pub enum SplitError {
    /// An official split was asked for on a version it does not belong to.
    #[error(
        "split {split:?} is not compatible with nuScenes version {version:?} (it needs a version ending in {needs:?})"
    )]
    WrongVersion {
        /// The split.
        split: String,
        /// The version folder.
        version: String,
        /// The suffix the version must have.
        needs: &'static str,
    },
    /// A custom split was asked for but there is no `splits.json`.
    #[error("custom split {split:?} requested, but {} does not exist", path.display())]
    NoSplitsFile {
        /// The split.
        split: String,
        /// Where `splits.json` was looked for.
        path: PathBuf,
    },
    /// `splits.json` has no entry of that name.
    #[error("{}: no split named {split:?} (it has: {})", path.display(), available.join(", "))]
    UnknownSplit {
        /// The split.
        split: String,
        /// The `splits.json`.
        path: PathBuf,
        /// The custom names it does have.
        available: Vec<String>,
    },
    /// A `name[:n]` slice that does not parse, or asks for 0 scenes.
    #[error("split {spec:?}: {reason} (write `name` or `name[:n]`, n ≥ 1: the first n scenes)")]
    BadSlice {
        /// The split as written.
        spec: String,
        /// What is wrong.
        reason: String,
    },
    /// A `name[:n]` slice asks for more scenes than the split has.
    #[error("split {spec:?}: {split:?} has only {available} scenes")]
    SliceTooLong {
        /// The split as written.
        spec: String,
        /// The split sliced.
        split: String,
        /// Its scene count.
        available: usize,
    },
    /// `splits.json` could not be read or is not `{name: [scene names]}`.
    #[error("{}: {message}", path.display())]
    InvalidFile {
        /// The `splits.json`.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The version suffix an official split needs, `None` for a name that is not official.
pub fn required_version_suffix(split: &str) -> Option<&'static str> {
    match split {
        "train" | "val" | "train_detect" | "train_track" => Some("trainval"),
        "mini_train" | "mini_val" => Some("mini"),
        "test" => Some("test"),
        _ => None,
    }
}

/// The scene names of an official split, `None` for a name that is not official.
pub fn official_split(split: &str) -> Option<&'static [&'static str]> {
    official_splits::ALL
        .iter()
        .find(|(n, _)| *n == split)
        .map(|(_, s)| *s)
}

/// Whether `split` is one of the seven official names.
pub fn is_official(split: &str) -> bool {
    official_split(split).is_some()
}

/// Splits `spec` into the split name and the optional `[:n]` scene count.
///
/// # Errors
/// [`SplitError::BadSlice`] for a bracket that is not `[:n]` with `n ≥ 1`.
pub fn parse_slice(spec: &str) -> Result<(&str, Option<usize>), SplitError> {
    let Some(open) = spec.find('[') else {
        return Ok((spec, None));
    };
    let bad = |reason: &str| SplitError::BadSlice {
        spec: spec.to_owned(),
        reason: reason.to_owned(),
    };
    let inner = spec[open + 1..]
        .strip_suffix(']')
        .ok_or_else(|| bad("the slice must end the name with `]`"))?;
    let count = inner
        .strip_prefix(':')
        .ok_or_else(|| bad("only a leading slice `[:n]` is supported"))?;
    let n: usize = count
        .parse()
        .map_err(|_| bad(&format!("{count:?} is not a scene count")))?;
    if n == 0 {
        return Err(bad("a slice of 0 scenes is empty"));
    }
    Ok((&spec[..open], Some(n)))
}

/// The first `first` scenes of `scenes` (all of them for `None`), `spec` naming the split in
/// errors.
///
/// # Errors
/// [`SplitError::SliceTooLong`] when `scenes` has fewer than `first`.
pub fn take_scenes(
    spec: &str,
    split: &str,
    mut scenes: Vec<String>,
    first: Option<usize>,
) -> Result<Vec<String>, SplitError> {
    if let Some(n) = first {
        if n > scenes.len() {
            return Err(SplitError::SliceTooLong {
                spec: spec.to_owned(),
                split: split.to_owned(),
                available: scenes.len(),
            });
        }
        scenes.truncate(n);
    }
    Ok(scenes)
}

/// The official splits plus the custom ones of one version folder.
#[derive(Debug, Clone)]
pub struct Splits {
    version: String,
    path: PathBuf,
    custom: Option<BTreeMap<String, Vec<String>>>,
}

impl Splits {
    /// Path of the custom split file of a version folder.
    pub fn custom_path(root: &Path, version: &str) -> PathBuf {
        root.join(version).join("splits.json")
    }

    /// Reads `<root>/<version>/splits.json` if present (a missing file is fine until a custom split
    /// is asked for; an unreadable or malformed one is an error).
    pub fn load(root: &Path, version: &str) -> Result<Self, SplitError> {
        let path = Self::custom_path(root, version);
        let custom = if path.is_file() {
            let text = std::fs::read_to_string(&path).map_err(|e| SplitError::InvalidFile {
                path: path.clone(),
                message: e.to_string(),
            })?;
            let map: BTreeMap<String, serde_json::Value> =
                serde_json::from_str(&text).map_err(|e| SplitError::InvalidFile {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
            let mut out = BTreeMap::new();
            for (name, v) in map {
                let scenes = v
                    .as_array()
                    .and_then(|a| {
                        a.iter()
                            .map(|s| s.as_str().map(str::to_owned))
                            .collect::<Option<Vec<_>>>()
                    })
                    .ok_or_else(|| SplitError::InvalidFile {
                        path: path.clone(),
                        message: format!("custom split {name:?} must be a list of scene names"),
                    })?;
                out.insert(name, scenes);
            }
            Some(out)
        } else {
            None
        };
        Ok(Self {
            version: version.to_owned(),
            path,
            custom,
        })
    }

    /// The scene names of `spec`: a split (official, with the version check, or custom),
    /// optionally sliced as `name[:n]` (its first `n` scenes).
    pub fn scenes(&self, spec: &str) -> Result<Vec<String>, SplitError> {
        let (split, first) = parse_slice(spec)?;
        take_scenes(spec, split, self.whole(split)?, first)
    }

    fn whole(&self, split: &str) -> Result<Vec<String>, SplitError> {
        if let Some(scenes) = official_split(split) {
            let needs = required_version_suffix(split).unwrap_or_default();
            if !self.version.ends_with(needs) {
                return Err(SplitError::WrongVersion {
                    split: split.to_owned(),
                    version: self.version.clone(),
                    needs,
                });
            }
            return Ok(scenes.iter().map(|s| (*s).to_owned()).collect());
        }
        let custom = self
            .custom
            .as_ref()
            .ok_or_else(|| SplitError::NoSplitsFile {
                split: split.to_owned(),
                path: self.path.clone(),
            })?;
        custom
            .get(split)
            .cloned()
            .ok_or_else(|| SplitError::UnknownSplit {
                split: split.to_owned(),
                path: self.path.clone(),
                available: custom.keys().cloned().collect(),
            })
    }

    /// The names usable with this version: the compatible official splits (devkit order), then
    /// the custom ones (sorted) that do not shadow an official name.
    pub fn names(&self) -> Vec<String> {
        let mut out: Vec<String> = official_splits::ALL
            .iter()
            .map(|(n, _)| *n)
            .filter(|n| required_version_suffix(n).is_some_and(|s| self.version.ends_with(s)))
            .map(str::to_owned)
            .collect();
        if let Some(c) = &self.custom {
            out.extend(c.keys().filter(|k| !is_official(k)).cloned());
        }
        out
    }

    /// The custom split names (from `splits.json`), sorted.
    pub fn custom_names(&self) -> Vec<String> {
        self.custom
            .as_ref()
            .map(|c| c.keys().cloned().collect())
            .unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_lists_match_devkit_sizes() {
        assert_eq!(official_split("train").map(<[_]>::len), Some(700));
        assert_eq!(official_split("val").map(<[_]>::len), Some(150));
        assert_eq!(official_split("test").map(<[_]>::len), Some(150));
        assert_eq!(official_split("mini_train").map(<[_]>::len), Some(8));
        assert_eq!(
            official_split("mini_val"),
            Some(&["scene-0103", "scene-0916"][..])
        );
        let mut all: Vec<&str> = ["train", "val", "test"]
            .iter()
            .flat_map(|s| official_split(s).unwrap().iter().copied())
            .collect();
        all.sort();
        all.dedup();
        assert_eq!(
            all.len(),
            1000,
            "train + val + test are 1000 distinct scenes"
        );
        let mut td: Vec<&str> = official_split("train_detect")
            .unwrap()
            .iter()
            .chain(official_split("train_track").unwrap())
            .copied()
            .collect();
        td.sort();
        assert_eq!(
            td,
            official_split("train").unwrap(),
            "train = sorted(train_detect + train_track)"
        );
    }

    #[test]
    fn version_suffix_is_checked() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("v1.0-mini")).unwrap();
        let s = Splits::load(dir.path(), "v1.0-mini").unwrap();
        assert_eq!(
            s.scenes("mini_val").unwrap(),
            vec!["scene-0103", "scene-0916"]
        );
        let err = s.scenes("val").unwrap_err();
        assert!(
            matches!(
                err,
                SplitError::WrongVersion {
                    needs: "trainval",
                    ..
                }
            ),
            "{err}"
        );
        assert_eq!(s.names(), vec!["mini_train", "mini_val"]);
        assert!(matches!(
            s.scenes("synth_all"),
            Err(SplitError::NoSplitsFile { .. })
        ));
    }

    #[test]
    fn custom_splits_come_from_splits_json() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("v1.0-trainval")).unwrap();
        std::fs::write(
            dir.path().join("v1.0-trainval/splits.json"),
            r#"{"synth_all":["scene-0061","scene-0103"],"val":["scene-0061"]}"#,
        )
        .unwrap();
        let s = Splits::load(dir.path(), "v1.0-trainval").unwrap();
        assert_eq!(
            s.scenes("synth_all").unwrap(),
            vec!["scene-0061", "scene-0103"]
        );
        // the official name wins over the custom entry of the same name
        assert_eq!(s.scenes("val").unwrap().len(), 150);
        let err = s.scenes("nope").unwrap_err();
        assert!(err.to_string().contains("synth_all"), "{err}");
        assert_eq!(
            s.names(),
            vec!["train", "val", "train_detect", "train_track", "synth_all"]
        );
    }

    #[test]
    fn malformed_splits_json_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("v1.0-mini")).unwrap();
        std::fs::write(
            dir.path().join("v1.0-mini/splits.json"),
            r#"{"a":"scene-0001"}"#,
        )
        .unwrap();
        let err = Splits::load(dir.path(), "v1.0-mini").unwrap_err();
        assert!(err.to_string().contains("list of scene names"), "{err}");
    }

    #[test]
    fn a_slice_is_the_first_scenes_of_a_split() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("v1.0-mini")).unwrap();
        std::fs::write(
            dir.path().join("v1.0-mini/splits.json"),
            r#"{"t":["scene-0009","scene-0002","scene-0005"]}"#,
        )
        .unwrap();
        let s = Splits::load(dir.path(), "v1.0-mini").unwrap();
        assert_eq!(s.scenes("t[:2]").unwrap(), vec!["scene-0009", "scene-0002"]);
        assert_eq!(s.scenes("t[:3]").unwrap(), s.scenes("t").unwrap());
        assert_eq!(
            s.scenes("mini_train[:1]").unwrap(),
            vec![official_split("mini_train").unwrap()[0]]
        );
        let long = s.scenes("t[:4]").unwrap_err();
        assert!(
            matches!(long, SplitError::SliceTooLong { available: 3, .. }),
            "{long}"
        );
        for bad in ["t[:0]", "t[1:]", "t[:x]", "t[:2", "t[:2]x"] {
            let err = s.scenes(bad).unwrap_err();
            assert!(matches!(err, SplitError::BadSlice { .. }), "{bad}: {err}");
            assert!(err.to_string().contains(bad), "{err}");
        }
    }
}
