//! `docs/config.md` stays true to the config types: every key the resolver accepts has a row,
//! every row names a key the resolver accepts, and every documented default is the default
//! config's value.
//!
//! The keys come from the resolver itself: a probe `--set <section>.no_such_key=1` is rejected
//! with the list of keys allowed in that section (the same serde `deny_unknown_fields` check that
//! gives users "unknown key … did you mean"), and the serialised default config says which of
//! them are sections to descend into. Keys left unset by default (`Option` fields, `extends`) are
//! not in the serialised config but are in the allowed lists.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use momad_trainer::config;

/// Keys the resolver expands before the typed parse; they are not fields of the config structs.
const PRESET_KEYS: [&str; 2] = ["model.preset", "planner.preset"];
/// The default column of a key the default config leaves unset.
const UNSET: &str = "unset";
/// A key no section has.
const PROBE: &str = "no_such_key";

/// One key row of the doc: `| `key` | type | default | what |`.
struct Row {
    key: String,
    default: String,
    line: usize,
}

fn join(section: &str, name: &str) -> String {
    if section.is_empty() {
        name.to_string()
    } else {
        format!("{section}.{name}")
    }
}

/// The keys accepted directly under `section` ("" = the top level), read from the resolver's
/// "unknown key" error for a probe key.
fn allowed_under(section: &str) -> Vec<String> {
    let set = format!("{}=1", join(section, PROBE));
    let err = config::load_str("probe.toml", "", &[set.clone()])
        .expect_err("the probe key was accepted")
        .to_string();
    let list = err
        .split_once(" (allowed in ")
        .and_then(|(_, rest)| rest.split_once(": "))
        .map(|(_, list)| list.trim_end_matches(')'))
        .unwrap_or_else(|| panic!("--set {set}: no list of allowed keys in {err:?}"));
    list.split(", ").map(str::to_string).collect()
}

/// Every leaf key of the resolved default config, with its default (`None` when unset).
fn leaf_keys() -> BTreeMap<String, Option<toml::Value>> {
    let resolved = config::load_str("defaults.toml", "", &[])
        .expect("the defaults resolve")
        .config;
    let defaults = toml::Table::try_from(&resolved).expect("the defaults serialise");
    let mut out = BTreeMap::new();
    walk("", &defaults, &mut out);
    out
}

fn walk(section: &str, defaults: &toml::Table, out: &mut BTreeMap<String, Option<toml::Value>>) {
    let allowed = allowed_under(section);
    for k in defaults.keys() {
        assert!(
            allowed.contains(k),
            "`{}` is in the default config but the resolver rejects it",
            join(section, k)
        );
    }
    for name in allowed {
        let key = join(section, &name);
        match defaults.get(&name) {
            Some(toml::Value::Table(t)) => walk(&key, t, out),
            v => {
                out.insert(key, v.cloned());
            }
        }
    }
}

/// The cells of a table line, splitting on `|` but not on an escaped `\|`.
fn cells(line: &str) -> Vec<String> {
    let Some(inner) = line.trim().strip_prefix('|') else {
        return Vec::new();
    };
    let mut out = vec![String::new()];
    let mut chars = inner.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\\' if chars.peek() == Some(&'|') => {
                chars.next();
                out.last_mut().unwrap().push('|');
            }
            '|' => out.push(String::new()),
            c => out.last_mut().unwrap().push(c),
        }
    }
    out.iter().map(|c| c.trim().to_string()).collect()
}

fn doc_rows(text: &str) -> Vec<Row> {
    text.lines()
        .enumerate()
        .filter(|(_, line)| line.trim_start().starts_with("| `"))
        .map(|(i, line)| {
            let c = cells(line);
            assert!(c.len() >= 4, "docs/config.md:{}: expected 4 cells", i + 1);
            Row {
                key: c[0].trim_matches('`').to_string(),
                default: c[2].trim_matches('`').to_string(),
                line: i + 1,
            }
        })
        .collect()
}

/// The default column for a key: the TOML spelling of its default, or [`UNSET`].
fn expected_default(v: &Option<toml::Value>) -> String {
    v.as_ref().map_or(UNSET.to_string(), toml::Value::to_string)
}

#[test]
fn docs_config_md_lists_every_key_with_its_default() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/config.md");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let rows = doc_rows(&text);
    let keys = leaf_keys();
    assert!(keys.len() > 100, "only {} keys found", keys.len());

    let mut problems = Vec::new();
    let mut seen = BTreeSet::new();
    for row in &rows {
        if !seen.insert(row.key.clone()) {
            problems.push(format!("line {}: `{}` has two rows", row.line, row.key));
        }
    }

    // (a) Every key has a row; the message gives the row to add.
    for (key, v) in &keys {
        if !seen.contains(key) {
            problems.push(format!(
                "missing row: | `{key}` | ? | `{}` | ? |",
                expected_default(v)
            ));
        }
    }
    for key in PRESET_KEYS {
        if !seen.contains(key) {
            problems.push(format!("missing row: | `{key}` | ? | `\"tiny\"` | ? |"));
        }
    }

    let default_config = config::load_str("defaults.toml", "", &[]).unwrap().config;
    for row in &rows {
        if PRESET_KEYS.contains(&row.key.as_str()) {
            // (b, c) A preset key is real when the resolver accepts it, and its documented
            // default is the preset the default config equals.
            let set = format!("{}={}", row.key, row.default);
            match config::load_str("preset.toml", "", &[set.clone()]) {
                Ok(r) if r.config == default_config => {}
                Ok(_) => problems.push(format!(
                    "line {}: --set {set} does not give the default config",
                    row.line
                )),
                Err(e) => problems.push(format!("line {}: {e}", row.line)),
            }
            continue;
        }
        // (b) Every row is a real key (a removed or renamed field fails here).
        let Some(v) = keys.get(&row.key) else {
            problems.push(format!(
                "line {}: `{}` is not a config key",
                row.line, row.key
            ));
            continue;
        };
        // (c) The documented default is the serialised default, as TOML. Arrays are compared
        // too (their TOML spelling is short here); there are no table-valued leaves.
        let want = expected_default(v);
        if row.default != want {
            problems.push(format!(
                "line {}: `{}` default is documented as `{}`, the default config has `{want}`",
                row.line, row.key, row.default
            ));
        }
    }

    assert!(
        problems.is_empty(),
        "docs/config.md is out of date with the config types:\n{}",
        problems.join("\n")
    );
}
