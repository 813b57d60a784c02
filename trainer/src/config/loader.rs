//! Reading, merging, overriding and validating configs.

use std::path::{Path, PathBuf};

use super::JobConfig;

/// Why a config could not be used. Every message names the file (and line), the `--set`
/// argument or the key involved.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// Bad TOML syntax.
    #[error("{path}:{line}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What the TOML parser said.
        message: String,
    },
    /// A key no section knows, or a value of the wrong type.
    #[error("{origin}: {message}")]
    Key {
        /// `file:line` or `--set k=v`.
        origin: String,
        /// e.g. "unknown key `train.lrr`; did you mean `train.lr`?".
        message: String,
    },
    /// `extends` forms a cycle.
    #[error("config {path} extends itself (cycle: {chain})")]
    Cycle {
        /// The file seen twice.
        path: PathBuf,
        /// The chain.
        chain: String,
    },
    /// A `--set` argument is not `key=value`.
    #[error("--set {0}: expected key=value, e.g. --set train.steps=20")]
    BadSet(String),
    /// A value out of range (names the key). Not a `#[source]`: the message already carries it,
    /// and `momad: {err:#}` would print it twice.
    #[error("invalid config: {0}")]
    Invalid(momad_dataloader::config::ConfigValueError),
}

/// A resolved config and where it came from.
#[derive(Debug, Clone)]
pub struct ResolvedConfig {
    /// The merged, overridden, validated config.
    pub config: JobConfig,
    /// The files read, leaf first.
    pub files: Vec<PathBuf>,
    /// The `--set` overrides applied, in order.
    pub sets: Vec<String>,
}

impl ResolvedConfig {
    /// The resolved config as TOML (what goes into the run directory; a stage-1 config without
    /// its unused `[planner]`).
    pub fn to_toml(&self) -> String {
        let mut header = String::from("# Resolved by momad from:\n");
        for f in &self.files {
            header.push_str(&format!("#   {}\n", f.display()));
        }
        for s in &self.sets {
            header.push_str(&format!("#   --set {s}\n"));
        }
        let body = match toml::Table::try_from(&self.config) {
            Ok(mut t) => {
                // Stage 1 trains no planner: its run directory carries no [planner].
                if self.config.train.stage == 1 {
                    t.remove("planner");
                }
                toml::to_string_pretty(&t)
            }
            Err(e) => Err(e),
        };
        header + &body.unwrap_or_else(|e| format!("# cannot serialise: {e}\n"))
    }
}

/// Loads `path` (following `extends`), applies `sets` (`key=value`, values parsed as TOML, bare
/// words as strings) and validates the result.
///
/// # Errors
/// See [`ConfigError`].
pub fn load(path: &Path, sets: &[String]) -> Result<ResolvedConfig, ConfigError> {
    let mut chain: Vec<(PathBuf, String)> = Vec::new();
    let mut next = Some(path.to_path_buf());
    while let Some(p) = next.take() {
        let canon = p.canonicalize().unwrap_or_else(|_| p.clone());
        if chain
            .iter()
            .any(|(q, _)| q.canonicalize().unwrap_or_else(|_| q.clone()) == canon)
        {
            let names: Vec<String> = chain.iter().map(|(q, _)| q.display().to_string()).collect();
            return Err(ConfigError::Cycle {
                path: p,
                chain: names.join(" → "),
            });
        }
        let text = std::fs::read_to_string(&p).map_err(|source| ConfigError::Read {
            path: p.clone(),
            source,
        })?;
        let table = check_file(&p, &text)?;
        if let Some(parent) = table.get("extends") {
            let Some(parent) = parent.as_str() else {
                return Err(ConfigError::Key {
                    origin: p.display().to_string(),
                    message: "`extends` must be a string path".into(),
                });
            };
            next = Some(p.parent().unwrap_or(Path::new(".")).join(parent));
        }
        chain.push((p, text));
    }
    let mut merged = toml::Table::new();
    for (_, text) in chain.iter().rev() {
        let mut t: toml::Table = toml::from_str(text).unwrap_or_default();
        t.remove("extends");
        merge(&mut merged, t);
    }
    let config = finish(merged, sets)?;
    Ok(ResolvedConfig {
        config,
        files: chain.into_iter().map(|(p, _)| p).collect(),
        sets: sets.to_vec(),
    })
}

/// Like [`load`] for config text that has no `extends` (tests, `--resume` of a resolved config).
///
/// # Errors
/// See [`ConfigError`].
pub fn load_str(name: &str, text: &str, sets: &[String]) -> Result<ResolvedConfig, ConfigError> {
    let t = check_file(Path::new(name), text)?;
    finish_str(name, t, sets)
}

/// Like [`load_str`] for a run directory's `config.toml` (`momad eval`, reports, `--resume`): a
/// stage-1 run's `[planner]` is dropped, because builds before stage-1 configs refused one
/// wrote it with the planner defaults of their day, and the run must load whatever today's
/// defaults are.
///
/// # Errors
/// See [`ConfigError`].
pub fn load_run_str(
    name: &str,
    text: &str,
    sets: &[String],
) -> Result<ResolvedConfig, ConfigError> {
    let mut t = check_file(Path::new(name), text)?;
    let stage = t
        .get("train")
        .and_then(|v| v.get("stage"))
        .and_then(toml::Value::as_integer);
    if stage.unwrap_or(1) == 1 {
        t.remove("planner");
    }
    finish_str(name, t, sets)
}

fn finish_str(
    name: &str,
    mut t: toml::Table,
    sets: &[String],
) -> Result<ResolvedConfig, ConfigError> {
    if t.remove("extends").is_some() {
        return Err(ConfigError::Key {
            origin: name.into(),
            message: "`extends` is not allowed here".into(),
        });
    }
    let config = finish(t, sets)?;
    Ok(ResolvedConfig {
        config,
        files: vec![PathBuf::from(name)],
        sets: sets.to_vec(),
    })
}

fn finish(mut merged: toml::Table, sets: &[String]) -> Result<JobConfig, ConfigError> {
    for s in sets {
        let (key, value) = parse_set(s)?;
        set_path(&mut merged, &key, value).map_err(|message| ConfigError::Key {
            origin: format!("--set {s}"),
            message,
        })?;
        // Type-check after each override so the error names the --set that broke it.
        typed(&merged).map_err(|message| ConfigError::Key {
            origin: format!("--set {s}"),
            message,
        })?;
    }
    let config = typed(&merged).map_err(|message| ConfigError::Key {
        origin: "config".into(),
        message,
    })?;
    config.validate().map_err(ConfigError::Invalid)?;
    Ok(config)
}

/// Splits `key=value` and parses the value as TOML (bare words become strings).
///
/// # Errors
/// [`ConfigError::BadSet`] without `=` or with an empty key.
pub fn parse_set(s: &str) -> Result<(String, toml::Value), ConfigError> {
    let Some((k, v)) = s.split_once('=') else {
        return Err(ConfigError::BadSet(s.into()));
    };
    let k = k.trim();
    if k.is_empty() || k.split('.').any(str::is_empty) {
        return Err(ConfigError::BadSet(s.into()));
    }
    let v = v.trim();
    let value = toml::from_str::<toml::Table>(&format!("v = {v}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(v.to_string()));
    Ok((k.to_string(), value))
}

fn set_path(t: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = t;
    for (i, p) in parts[..parts.len() - 1].iter().enumerate() {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => {
                return Err(format!(
                    "`{}` is a value, not a section",
                    parts[..=i].join(".")
                ));
            }
        };
    }
    cur.insert(parts[parts.len() - 1].to_string(), value);
    Ok(())
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Parses one file and type-checks it on its own, so errors point at its lines.
fn check_file(path: &Path, text: &str) -> Result<toml::Table, ConfigError> {
    let table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Syntax {
        path: path.to_path_buf(),
        line: e.span().map(|s| line_of(text, s.start)).unwrap_or(1),
        message: e.message().to_string(),
    })?;
    let has_preset = ["model", "planner"].iter().any(
        |sec| matches!(table.get(*sec), Some(toml::Value::Table(m)) if m.contains_key("preset")),
    );
    if has_preset {
        // The preset expands into keys the file does not spell out, so check the expanded table.
        typed(&table).map_err(|message| ConfigError::Key {
            origin: path.display().to_string(),
            message,
        })?;
        return Ok(table);
    }
    let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Syntax {
        path: path.to_path_buf(),
        line: e.span().map(|s| line_of(text, s.start)).unwrap_or(1),
        message: e.message().to_string(),
    })?;
    if let Err(e) = serde_path_to_error::deserialize::<_, JobConfig>(de) {
        let line = e
            .inner()
            .span()
            .map(|s| line_of(text, s.start))
            .unwrap_or(1);
        return Err(ConfigError::Key {
            origin: format!("{}:{line}", path.display()),
            message: describe(&e.path().to_string(), e.inner().message()),
        });
    }
    Ok(table)
}

fn typed(t: &toml::Table) -> Result<JobConfig, String> {
    let t = expand_presets(t)?;
    let text = toml::to_string(&t).map_err(|e| e.to_string())?;
    let de = toml::Deserializer::parse(&text).map_err(|e| e.message().to_string())?;
    serde_path_to_error::deserialize::<_, JobConfig>(de)
        .map_err(|e| describe(&e.path().to_string(), e.inner().message()))
}

/// `model.preset` and `planner.preset` (`"tiny" | "paper"`) start their section from that
/// preset's numbers; the other keys of the section override them.
fn expand_presets(t: &toml::Table) -> Result<toml::Table, String> {
    let mut t = t.clone();
    for section in ["model", "planner"] {
        let Some(toml::Value::Table(table)) = t.get_mut(section) else {
            continue;
        };
        let Some(p) = table.remove("preset") else {
            continue;
        };
        let preset: momad_model::Preset = p.clone().try_into().map_err(|_| {
            format!("`{section}.preset` cannot be `{p}`; allowed values: tiny, paper")
        })?;
        let base = if section == "model" {
            toml::Table::try_from(momad_model::ModelConfig::preset(preset))
        } else {
            toml::Table::try_from(momad_model::PlannerConfig::preset(preset))
        }
        .map_err(|e| e.to_string())?;
        let mut merged = base;
        merge(&mut merged, std::mem::take(table));
        *table = merged;
    }
    Ok(t)
}

/// Turns serde's messages into ours: full key, "did you mean", allowed values.
fn describe(path: &str, message: &str) -> String {
    let section = path.trim_end_matches('.').trim_start_matches('.');
    let section = if section == "." { "" } else { section };
    if let Some(rest) = message.strip_prefix("unknown field `") {
        let (field, tail) = rest.split_once('`').unwrap_or((rest, ""));
        // The path ends with the unknown field itself.
        let section = section
            .strip_suffix(field)
            .unwrap_or(section)
            .trim_end_matches('.');
        let join = |k: &str| {
            if section.is_empty() {
                k.to_string()
            } else {
                format!("{section}.{k}")
            }
        };
        let allowed: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
        let key = join(field);
        let best = allowed
            .iter()
            .map(|a| (strsim::jaro_winkler(field, a), *a))
            .filter(|(s, _)| *s > 0.7)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        let mut msg = format!("unknown key `{key}`");
        if let Some((_, b)) = best {
            msg.push_str(&format!("; did you mean `{}`?", join(b)));
        }
        if !allowed.is_empty() {
            msg.push_str(&format!(
                " (allowed in {}: {})",
                if section.is_empty() {
                    "the top level"
                } else {
                    section
                },
                allowed.join(", ")
            ));
        }
        return msg;
    }
    if let Some(rest) = message.strip_prefix("unknown variant `") {
        let (variant, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let allowed: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
        return format!(
            "`{section}` cannot be `{variant}`; allowed values: {}",
            allowed.join(", ")
        );
    }
    if section.is_empty() {
        message.to_string()
    } else {
        format!("`{section}`: {message}")
    }
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())]
        .bytes()
        .filter(|b| *b == b'\n')
        .count()
        + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_value_is_named_once_in_the_printed_chain() {
        let err = load_str("t.toml", "", &["model.map.num_points=1".into()]).unwrap_err();
        assert!(matches!(&err, ConfigError::Invalid(e) if e.key == "model.map.num_points"));
        let printed = format!("{:#}", anyhow::Error::from(err));
        assert_eq!(
            printed,
            "invalid config: model.map.num_points must be ≥ 2, got 1"
        );
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("momad-cfg-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn precedence_set_over_file_over_extends_over_defaults() {
        let d = tmp("prec");
        write(
            &d,
            "base.toml",
            "[train]\nsteps = 7\nlr = 0.001\nbatch = 3\n",
        );
        let leaf = write(
            &d,
            "leaf.toml",
            "extends = \"base.toml\"\n[train]\nsteps = 9\n",
        );
        let r = load(&leaf, &["train.lr=0.5".into()]).unwrap();
        assert_eq!(r.config.train.steps, 9, "file beats extends");
        assert_eq!(r.config.train.batch, 3, "extends beats defaults");
        assert_eq!(r.config.train.lr, 0.5, "--set beats file");
        assert_eq!(
            r.config.train.weight_decay,
            JobConfig::default().train.weight_decay,
            "defaults fill the rest"
        );
        assert_eq!(r.files.len(), 2);
        assert!(r.config.extends.is_none());
        // The resolved TOML reloads to the same config.
        let again = load_str("resolved.toml", &r.to_toml(), &[]).unwrap();
        assert_eq!(again.config, r.config);
    }

    #[test]
    fn a_stage_one_run_directory_carries_no_planner_and_old_ones_still_load() {
        let r = load_str("s1.toml", "[train]\nstage = 1", &[]).unwrap();
        let text = r.to_toml();
        assert!(!text.contains("[planner]"), "{text}");
        assert_eq!(
            load_run_str("config.toml", &text, &[]).unwrap().config,
            r.config
        );
        // A build before the stage-1 check wrote the planner's defaults of its day.
        let old = format!("{text}\n[planner]\nhistory_frames = 3\n");
        assert!(load_str("config.toml", &old, &[]).is_err());
        assert_eq!(
            load_run_str("config.toml", &old, &[]).unwrap().config,
            r.config
        );
        // A stage-2 run keeps its planner.
        let s2 = load_str(
            "s2.toml",
            "[train]\nstage = 2\ninit_from = \"s1\"\n[planner]\nhistory_frames = 3",
            &[],
        )
        .unwrap();
        let back = load_run_str("config.toml", &s2.to_toml(), &[]).unwrap();
        assert_eq!(back.config.planner.history_frames, 3);
    }

    #[test]
    fn unknown_key_in_a_file_names_file_line_and_suggestion() {
        let d = tmp("unknown");
        let p = write(&d, "x.toml", "[train]\nsteps = 3\nlrr = 0.1\n");
        let e = load(&p, &[]).unwrap_err().to_string();
        assert!(e.contains("x.toml:3"), "{e}");
        assert!(
            e.contains("unknown key `train.lrr`; did you mean `train.lr`?"),
            "{e}"
        );
    }

    #[test]
    fn unknown_key_in_set_names_the_set() {
        let e = load_str("c.toml", "", &["train.stpes=4".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "--set train.stpes=4: unknown key `train.stpes`; did you mean `train.steps`?"
            ),
            "{e}"
        );
        let e = load_str("c.toml", "", &["trian.steps=4".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown key `trian`; did you mean `train`?"),
            "{e}"
        );
    }

    #[test]
    fn bad_values_name_key_and_value() {
        let e = load_str("c.toml", "", &["train.batch=0".into()])
            .unwrap_err()
            .to_string();
        assert_eq!(e, "invalid config: train.batch must be >= 1, got 0");
        let e = load_str("c.toml", "", &["data.source=ftp".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`data.source` cannot be `ftp`; allowed values: tree, shards"),
            "{e}"
        );
        let e = load_str("c.toml", "", &["train.steps=many".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("train.steps"), "{e}");
        assert!(matches!(
            load_str("c.toml", "", &["nokey".into()]),
            Err(ConfigError::BadSet(_))
        ));
    }

    #[test]
    fn model_preset_is_expanded_and_overridable() {
        let r = load_str(
            "c.toml",
            "[model]\npreset = \"paper\"\nembed_dims = 128\n",
            &[],
        )
        .unwrap();
        let paper = momad_model::ModelConfig::preset(momad_model::Preset::Paper);
        assert_eq!(r.config.model.embed_dims, 128);
        assert_eq!(r.config.model.image_width, paper.image_width);
        assert_ne!(
            paper.image_width,
            momad_model::ModelConfig::default().image_width
        );
        let e = load_str("c.toml", "", &["model.preset=huge".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("allowed values: tiny, paper"), "{e}");
    }

    #[test]
    fn syntax_errors_and_cycles() {
        let d = tmp("syntax");
        let p = write(&d, "bad.toml", "[train]\nsteps = = 3\n");
        let e = load(&p, &[]).unwrap_err().to_string();
        assert!(e.contains("bad.toml:2"), "{e}");
        let a = write(&d, "a.toml", "extends = \"b.toml\"\n");
        write(&d, "b.toml", "extends = \"a.toml\"\n");
        assert!(matches!(load(&a, &[]), Err(ConfigError::Cycle { .. })));
        assert!(matches!(
            load(&d.join("missing.toml"), &[]),
            Err(ConfigError::Read { .. })
        ));
    }
}
