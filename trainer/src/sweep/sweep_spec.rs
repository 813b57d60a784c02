//! [`SweepSpec`]: a sweep file and the grid of points it expands to.
//!
//! ```toml
//! name = "noise-history"                  # optional; default: the file name without .toml
//! base = "../synth-tiny/stage2.toml"      # the config every point extends (relative to this file)
//!
//! [set]                                   # optional: overrides shared by every point
//! "train.steps" = 60
//!
//! [grid]                                  # any config keys; Cartesian product in file order
//! "model.denoise.noise_scale" = [0.0, 0.05, 0.1, 0.2, 0.3]
//! "planner.history_frames" = [1, 2, 3]
//!
//! repeat = 3                              # optional: every point with train.seed 0, 1, 2
//! ```
//!
//! `repeat = N` is shorthand for a last (fastest) axis `"train.seed" = [0, …, N−1]`: the
//! training seed (initialisation, sampler order, denoising noise) varies, the data does not
//! (the synthetic world has its own `data.synth.seed`). A `train.seed` axis may also be given
//! by hand; the summary then aggregates every metric over the seeds of each grid point.
//!
//! The first axis varies slowest. A point is the base config with the `[set]` overrides and then
//! its grid values applied as `--set key=value` (so a point resolves exactly like
//! `momad train --config <base> --set …`). Its id, also its directory name, joins
//! `name=value` per axis with commas (`noise_scale=0.1,history_frames=2`), where `name` is the
//! shortest trailing part of the key that tells the axes apart.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::SweepError;
use super::claim::{Claim, ClaimFile, PaperRow, check_selector};
use crate::config::parse_set;

/// Longest point id (a directory name).
pub const MAX_ID_BYTES: usize = 255;
/// The config key of the training seed (the axis `repeat` adds).
pub const SEED_KEY: &str = "train.seed";

/// One axis of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct GridAxis {
    /// Full config key (`model.denoise.noise_scale`).
    pub key: String,
    /// Short name used in point ids and table headers (`noise_scale`).
    pub name: String,
    /// Values, in file order.
    pub values: Vec<toml::Value>,
}

/// A parsed sweep file.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    /// The sweep file (for messages).
    pub path: PathBuf,
    /// Sweep name.
    pub name: String,
    /// The base config, resolved against the sweep file's folder.
    pub base: PathBuf,
    /// `[set]` overrides shared by every point, in file order.
    pub set: Vec<(String, toml::Value)>,
    /// The grid axes, in file order.
    pub grid: Vec<GridAxis>,
    /// The paper's claims the sweep tests (`[[claim]]`, see [`super::claim`]).
    pub claims: Vec<Claim>,
    /// The paper's own numbers for grid points (`[[paper]]`).
    pub paper: Vec<PaperRow>,
}

/// One point of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepPoint {
    /// Position in the expansion (0-based).
    pub index: usize,
    /// Directory-safe id (`noise_scale=0.1,history_frames=2`).
    pub id: String,
    /// `(key, value)` per axis, in axis order.
    pub values: Vec<(String, toml::Value)>,
    /// The `key=value` overrides that make this point: `[set]` first, then the grid values.
    pub sets: Vec<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    name: Option<String>,
    base: String,
    #[serde(default)]
    set: BTreeMap<String, toml::Spanned<toml::Value>>,
    #[serde(default)]
    grid: BTreeMap<String, toml::Spanned<toml::Value>>,
    repeat: Option<i64>,
    #[serde(default)]
    claim: Vec<ClaimFile>,
    #[serde(default)]
    paper: Vec<PaperRow>,
}

/// The `--set` text of a value (TOML syntax, so strings stay strings).
pub fn value_text(v: &toml::Value) -> String {
    v.to_string()
}

/// A value as it appears in a point id or a table cell (strings unquoted).
pub fn value_label(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn id_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-' | '+') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Per key, the shortest trailing run of its dotted parts that no other key ends with.
fn short_names(keys: &[String]) -> Vec<String> {
    let parts: Vec<Vec<&str>> = keys.iter().map(|k| k.split('.').collect()).collect();
    let suffix = |p: &[&str], n: usize| p[p.len().saturating_sub(n)..].join(".");
    parts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (1..=p.len())
                .map(|n| suffix(p, n))
                .find(|s| {
                    parts
                        .iter()
                        .enumerate()
                        .all(|(j, q)| j == i || suffix(q, s.split('.').count()) != *s)
                })
                .unwrap_or_else(|| keys[i].clone())
        })
        .collect()
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

impl SweepSpec {
    /// Reads and checks a sweep file.
    ///
    /// # Errors
    /// [`SweepError::Read`] when the file cannot be read; otherwise as [`SweepSpec::parse`].
    pub fn read(path: &Path) -> Result<Self, SweepError> {
        let text = std::fs::read_to_string(path).map_err(|source| SweepError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses and checks sweep-file text; `path` names the file in messages and anchors `base`.
    ///
    /// # Errors
    /// [`SweepError::Syntax`] for bad TOML, unknown top-level keys or a missing `base`/`[grid]`;
    /// [`SweepError::Key`] for an empty key or axis, a non-array axis, a repeated value, a key
    /// both in `[set]` and `[grid]`; [`SweepError::DuplicateId`] when two points get the same id.
    pub fn parse(path: &Path, text: &str) -> Result<Self, SweepError> {
        let cx = ParseContext { path, text };
        let file: SweepFile =
            toml::from_str(text).map_err(|e| cx.syntax(e.to_string().trim_end().to_string()))?;
        let set = cx.set_values(file.set)?;
        let mut grid: Vec<(String, toml::Spanned<toml::Value>)> = file.grid.into_iter().collect();
        grid.sort_by_key(|(_, v)| v.span().start);
        if grid.is_empty() && file.repeat.is_none() {
            return Err(cx.syntax(
                "[grid] has no keys; give at least one `\"section.key\" = [values…]` (or `repeat = N`)"
                    .into(),
            ));
        }
        let mut keys: Vec<String> = grid.iter().map(|(k, _)| k.clone()).collect();
        let repeat = cx.repeat(file.repeat, &keys, &set)?;
        if repeat.is_some() {
            keys.push(SEED_KEY.to_string());
        }
        let mut names = short_names(&keys);
        let names_tail = repeat.and_then(|_| names.pop());
        let mut axes = Vec::new();
        for ((key, spanned), name) in grid.into_iter().zip(names) {
            axes.push(cx.grid_axis(key, spanned, name, &set)?);
        }
        if let (Some(n), Some(name)) = (repeat, names_tail) {
            axes.push(GridAxis {
                key: SEED_KEY.to_string(),
                name,
                values: (0..n).map(toml::Value::Integer).collect(),
            });
        }
        let mut claims = Vec::with_capacity(file.claim.len());
        for (i, c) in file.claim.into_iter().enumerate() {
            claims.push(
                c.check(&axes, SEED_KEY)
                    .map_err(|m| cx.key_err(&format!("claim {}", i + 1), m))?,
            );
        }
        for (i, r) in file.paper.iter().enumerate() {
            check_selector(&r.values, &axes, SEED_KEY)
                .map_err(|m| cx.key_err(&format!("paper {}", i + 1), m))?;
        }
        let name = match file.name {
            Some(n) if !n.trim().is_empty() => n,
            _ => path
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "sweep".into()),
        };
        let spec = Self {
            path: path.to_path_buf(),
            name,
            base: path.parent().unwrap_or(Path::new(".")).join(&file.base),
            set: set.into_iter().map(|(k, v)| (k, v.into_inner())).collect(),
            grid: axes,
            claims,
            paper: file.paper,
        };
        cx.check_ids(&spec.points())?;
        Ok(spec)
    }

    /// Index of the training-seed axis, if the grid has one (given or from `repeat`).
    pub fn seed_axis(&self) -> Option<usize> {
        self.grid.iter().position(|a| a.key == SEED_KEY)
    }

    /// The default run root of the sweep: `runs/sweep-<name>`.
    pub fn default_root(&self) -> PathBuf {
        PathBuf::from("runs").join(format!("sweep-{}", id_safe(&self.name)))
    }

    /// Number of points (the product of the axis lengths).
    pub fn len(&self) -> usize {
        self.grid.iter().map(|a| a.values.len()).product()
    }

    /// Whether the grid has no point (never true for a parsed spec).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The points, first axis slowest.
    pub fn points(&self) -> Vec<SweepPoint> {
        let total = self.len();
        (0..total)
            .map(|index| {
                let mut rest = index;
                let mut picks = vec![0; self.grid.len()];
                for (a, axis) in self.grid.iter().enumerate().rev() {
                    picks[a] = rest % axis.values.len();
                    rest /= axis.values.len();
                }
                let values: Vec<(String, toml::Value)> = self
                    .grid
                    .iter()
                    .zip(&picks)
                    .map(|(axis, &i)| (axis.key.clone(), axis.values[i].clone()))
                    .collect();
                let id = self
                    .grid
                    .iter()
                    .zip(&values)
                    .map(|(axis, (_, v))| {
                        format!("{}={}", id_safe(&axis.name), id_safe(&value_label(v)))
                    })
                    .collect::<Vec<_>>()
                    .join(",");
                let sets = self
                    .set
                    .iter()
                    .chain(values.iter())
                    .map(|(k, v)| format!("{k}={}", value_text(v)))
                    .collect();
                SweepPoint {
                    index,
                    id,
                    values,
                    sets,
                }
            })
            .collect()
    }
}

/// The file being parsed by [`SweepSpec::parse`], for its checks and messages.
struct ParseContext<'a> {
    path: &'a Path,
    text: &'a str,
}

type SpannedValues = Vec<(String, toml::Spanned<toml::Value>)>;

impl ParseContext<'_> {
    fn syntax(&self, message: String) -> SweepError {
        SweepError::Syntax {
            path: self.path.to_path_buf(),
            message,
        }
    }

    fn key_err(&self, key: &str, message: String) -> SweepError {
        SweepError::Key {
            path: self.path.to_path_buf(),
            key: key.into(),
            message,
        }
    }

    fn check_key(&self, key: &str) -> Result<(), SweepError> {
        if key.is_empty() || key.split('.').any(str::is_empty) {
            return Err(self.key_err(
                key,
                "not a config key (expected dotted parts like `train.steps`)".into(),
            ));
        }
        Ok(())
    }

    /// `v` survives being written as `key=value` and read back as an override.
    fn round_trip(&self, key: &str, v: &toml::Value) -> Result<(), SweepError> {
        let arg = format!("{key}={}", value_text(v));
        match parse_set(&arg) {
            Ok((_, back)) if back == *v => Ok(()),
            _ => Err(self.key_err(
                key,
                format!("value {} cannot be passed as an override", value_text(v)),
            )),
        }
    }

    /// The `[set]` values in file order, each a plain value that round-trips.
    fn set_values(
        &self,
        set: BTreeMap<String, toml::Spanned<toml::Value>>,
    ) -> Result<SpannedValues, SweepError> {
        let mut set: SpannedValues = set.into_iter().collect();
        set.sort_by_key(|(_, v)| v.span().start);
        for (key, v) in &set {
            self.check_key(key)?;
            if v.get_ref().is_table() {
                return Err(self.key_err(
                    key,
                    format!(
                        "line {}: [set] values are plain values; quote dotted keys, e.g. `\"train.steps\" = 20`",
                        line_of(self.text, v.span().start)
                    ),
                ));
            }
            self.round_trip(key, v.get_ref())?;
        }
        Ok(set)
    }

    /// `repeat = N`, checked: 1 to 1000, and the seed not also set by `[grid]` or `[set]`.
    fn repeat(
        &self,
        repeat: Option<i64>,
        grid_keys: &[String],
        set: &SpannedValues,
    ) -> Result<Option<i64>, SweepError> {
        match repeat {
            None => Ok(None),
            Some(n) if !(1..=1000).contains(&n) => Err(self.key_err(
                "repeat",
                format!("is {n}; give the number of seeds, 1 to 1000"),
            )),
            Some(_)
                if grid_keys.iter().any(|k| k == SEED_KEY)
                    || set.iter().any(|(k, _)| k == SEED_KEY) =>
            {
                Err(self.key_err(
                    "repeat",
                    format!("and `{SEED_KEY}` in [grid] or [set] both set the seed; keep one"),
                ))
            }
            Some(n) => Ok(Some(n)),
        }
    }

    /// One `[grid]` axis: a non-empty array of distinct values that round-trip, for a key not
    /// also in `[set]`.
    fn grid_axis(
        &self,
        key: String,
        spanned: toml::Spanned<toml::Value>,
        name: String,
        set: &SpannedValues,
    ) -> Result<GridAxis, SweepError> {
        self.check_key(&key)?;
        if set.iter().any(|(k, _)| *k == key) {
            return Err(self.key_err(&key, "is in both [set] and [grid]; keep it in one".into()));
        }
        let line = line_of(self.text, spanned.span().start);
        let toml::Value::Array(values) = spanned.into_inner() else {
            return Err(self.key_err(
                &key,
                format!(
                    "line {line}: a grid axis is an array of values; quote dotted keys, e.g. `\"{key}.x\" = [1, 2]`"
                ),
            ));
        };
        if values.is_empty() {
            return Err(self.key_err(&key, format!("line {line}: the axis has no values")));
        }
        for (i, v) in values.iter().enumerate() {
            self.round_trip(&key, v)?;
            if values[..i].contains(v) {
                return Err(self.key_err(
                    &key,
                    format!("line {line}: value {} is listed twice", value_text(v)),
                ));
            }
        }
        Ok(GridAxis { key, name, values })
    }

    /// Every point id fits and is unique.
    fn check_ids(&self, points: &[SweepPoint]) -> Result<(), SweepError> {
        let mut seen: BTreeMap<&str, usize> = BTreeMap::new();
        for p in points {
            if p.id.len() > MAX_ID_BYTES {
                return Err(self.syntax(format!(
                    "point id `{}` is longer than {MAX_ID_BYTES} bytes",
                    p.id
                )));
            }
            if let Some(&first) = seen.get(p.id.as_str()) {
                return Err(SweepError::DuplicateId {
                    path: self.path.to_path_buf(),
                    id: p.id.clone(),
                    first,
                    second: p.index,
                });
            }
            seen.insert(&p.id, p.index);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SweepSpec, SweepError> {
        SweepSpec::parse(Path::new("configs/sweeps/test.toml"), text)
    }

    #[test]
    fn repeat_adds_a_fastest_seed_axis() {
        let spec = parse(
            "base = \"b.toml\"\nrepeat = 3\n[grid]\n\"model.denoise.noise_scale\" = [0.0, 0.1]\n",
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(spec.len(), 6);
        assert_eq!(spec.seed_axis(), Some(1));
        let ids: Vec<String> = spec.points().into_iter().map(|p| p.id).collect();
        assert_eq!(ids[0], "noise_scale=0.0,seed=0");
        assert_eq!(ids[2], "noise_scale=0.0,seed=2");
        assert_eq!(ids[3], "noise_scale=0.1,seed=0");
        assert_eq!(
            spec.points()[4].sets,
            vec!["model.denoise.noise_scale=0.1", "train.seed=1"]
        );
        // repeat alone: the base config, three seeds
        let alone = parse("base = \"b.toml\"\nrepeat = 2\n").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(alone.len(), 2);
        assert_eq!(alone.points()[1].id, "seed=1");
        // a seed axis by hand is found too; both at once, or a bad count, is an error
        let by_hand = parse("base = \"b.toml\"\n[grid]\n\"train.seed\" = [4, 5]\n")
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(by_hand.seed_axis(), Some(0));
        for (bad, says) in [
            (
                "base = \"b.toml\"\nrepeat = 2\n[grid]\n\"train.seed\" = [1, 2]\n",
                "both set the seed",
            ),
            (
                "base = \"b.toml\"\nrepeat = 2\n[set]\n\"train.seed\" = 1\n",
                "both set the seed",
            ),
            ("base = \"b.toml\"\nrepeat = 0\n", "is 0"),
            (
                "base = \"b.toml\"\nrepeat = 2\n[[claim]]\ntext = \"t\"\nmetric = \"l2\"\nsplit = \"val\"\nbest = { \"train.lr\" = 1.0 }\n",
                "`claim 1`: `train.lr` is not a grid axis",
            ),
            (
                "base = \"b.toml\"\nrepeat = 2\n[grid]\n\"planner.history_frames\" = [1, 2]\n[[claim]]\ntext = \"t\"\nmetric = \"l2\"\nsplit = \"val\"\nlower = { \"planner.history_frames\" = 2 }\n",
                "give either `best",
            ),
            (
                "base = \"b.toml\"\nrepeat = 2\n[grid]\n\"planner.history_frames\" = [1, 2]\n[[paper]]\nsource = \"T8\"\nvalues = { \"planner.history_frames\" = 4 }\n",
                "`paper 1`: `planner.history_frames` has no value 4",
            ),
            ("base = \"b.toml\"\n", "or `repeat = N`"),
        ] {
            let e = parse(bad).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn expands_in_file_order_first_axis_slowest() {
        // Keys deliberately out of alphabetical order: file order must win.
        let spec = parse(
            r#"base = "../tiny/stage2.toml"
[set]
"train.steps" = 20
"train.checkpoint_every" = 10
[grid]
"model.denoise.noise_scale" = [0.0, 0.05, 0.1]
"planner.history_frames" = [1, 2]
"data.synth.seed" = [3]
"#,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(spec.name, "test");
        assert_eq!(spec.base, Path::new("configs/sweeps/../tiny/stage2.toml"));
        assert_eq!(spec.len(), 6);
        let ids: Vec<String> = spec.points().into_iter().map(|p| p.id).collect();
        assert_eq!(
            ids,
            [
                "noise_scale=0.0,history_frames=1,seed=3",
                "noise_scale=0.0,history_frames=2,seed=3",
                "noise_scale=0.05,history_frames=1,seed=3",
                "noise_scale=0.05,history_frames=2,seed=3",
                "noise_scale=0.1,history_frames=1,seed=3",
                "noise_scale=0.1,history_frames=2,seed=3",
            ]
        );
        let p = &spec.points()[3];
        assert_eq!(p.index, 3);
        assert_eq!(
            p.sets,
            [
                "train.steps=20",
                "train.checkpoint_every=10",
                "model.denoise.noise_scale=0.05",
                "planner.history_frames=2",
                "data.synth.seed=3"
            ]
        );
    }

    #[test]
    fn short_names_tell_axes_apart_and_strings_are_safe() {
        let spec = parse(
            r#"name = "layers"
base = "b.toml"
[grid]
"model.det.num_layers" = [1, 2]
"model.map.num_layers" = [3]
"planner.variant" = ["momad", "sparse drive/x"]
"#,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(spec.name, "layers");
        let names: Vec<&str> = spec.grid.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["det.num_layers", "map.num_layers", "variant"]);
        let p = &spec.points()[1];
        assert_eq!(
            p.id,
            "det.num_layers=1,map.num_layers=3,variant=sparse_drive_x"
        );
        assert_eq!(p.sets[2], r#"planner.variant="sparse drive/x""#);
        assert_eq!(
            parse_set(&p.sets[2]).map(|(_, v)| v).ok(),
            Some(toml::Value::String("sparse drive/x".into()))
        );
    }

    #[test]
    fn bad_files_name_the_key() {
        let err = |text: &str| parse(text).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(err("base = \"b.toml\"\n[grid]\n").contains("[grid] has no keys"));
        assert!(
            err("[grid]\n\"a.b\" = [1]\n").contains("base"),
            "missing base: {}",
            err("[grid]\n\"a.b\" = [1]\n")
        );
        assert!(err("base = \"b\"\nbase2 = 1\n[grid]\n\"a.b\" = [1]\n").contains("base2"));
        let e = err("base = \"b\"\n[grid]\n\"a.b\" = 1\n");
        assert!(
            e.contains("`a.b`") && e.contains("line 3") && e.contains("array"),
            "{e}"
        );
        assert!(err("base = \"b\"\n[grid]\n\"a.b\" = []\n").contains("no values"));
        assert!(
            err("base = \"b\"\n[grid]\nmodel.x = [1]\n")
                .contains("`model`: line 3: a grid axis is an array")
        );
        assert!(
            err("base = \"b\"\n[set]\ntrain.steps = 2\n[grid]\n\"a.b\" = [1]\n")
                .contains("quote dotted keys")
        );
        assert!(err("base = \"b\"\n[grid]\n\"a.b\" = [1, 2, 1]\n").contains("listed twice"));
        assert!(err("base = \"b\"\n[grid]\n\"a..b\" = [1]\n").contains("not a config key"));
        assert!(
            err("base = \"b\"\n[set]\n\"a.b\" = 2\n[grid]\n\"a.b\" = [1]\n")
                .contains("both [set] and [grid]")
        );
        let e = err("base = \"b\"\n[grid]\n\"x.v\" = [\"a b\", \"a_b\"]\n");
        assert!(e.contains("both map to directory `v=a_b`"), "{e}");
        assert!(
            err("base = \"b\"\n[grid\n").contains("line 2"),
            "{}",
            err("base = \"b\"\n[grid\n")
        );
    }

    #[test]
    fn the_shipped_noise_history_sweep() {
        let path =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/sweeps/noise-history.toml");
        let spec = SweepSpec::read(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(spec.len(), 15);
        let keys: Vec<&str> = spec.grid.iter().map(|a| a.key.as_str()).collect();
        assert_eq!(
            keys,
            ["model.denoise.noise_scale", "planner.history_frames"]
        );
        let ns: Vec<f64> = spec.grid[0]
            .values
            .iter()
            .filter_map(toml::Value::as_float)
            .collect();
        assert_eq!(ns, [0.0, 0.05, 0.1, 0.2, 0.3]);
        let t: Vec<i64> = spec.grid[1]
            .values
            .iter()
            .filter_map(toml::Value::as_integer)
            .collect();
        assert_eq!(t, [1, 2, 3]);
        assert_eq!(spec.points()[7].id, "noise_scale=0.1,history_frames=2");
        assert!(spec.base.ends_with("synth-tiny/stage2.toml"));
        assert_eq!(spec.default_root(), Path::new("runs/sweep-noise-history"));
    }
}
