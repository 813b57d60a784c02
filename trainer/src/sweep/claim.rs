//! The paper's claims a sweep tests (`[[claim]]` tables of the sweep file) and the paper's own
//! numbers shown beside ours (`[[paper]]` tables).
//!
//! ```toml
//! [[claim]]
//! text = "NS = 0.1 gives the lowest L2 (Table 7)"
//! metric = "l2"                       # l2 | collision | tpc (planning Avg, VAD protocol)
//! split = "val"
//! best = { "model.denoise.noise_scale" = 0.1 }
//!
//! [[claim]]
//! text = "MomAD's plans are more consistent than SparseDrive's"
//! metric = "tpc"
//! split = "turning"
//! lower = { "planner.variant" = "momad" }
//! than = { "planner.variant" = "sparsedrive" }
//!
//! [[paper]]
//! source = "Table 7, nuScenes val"
//! values = { "model.denoise.noise_scale" = 0.1 }
//! l2 = 0.60
//! collision = 0.09                    # %
//! tpc = 0.54
//! ```
//!
//! A selector (`best`, `lower`, `than`, `values`) names grid keys and values; it picks the
//! points (over seeds: the group) whose values match. A claim is judged by the paired scene
//! bootstrap of the seed-pooled frames ([`super::SeedSummary::difference`]): *supported* when
//! every interval it needs lies on the claimed side of 0, *contradicted* when one lies on the
//! other side, otherwise *cannot tell at this power*. Lower is better for every metric here.

use std::collections::BTreeMap;
use std::fmt;

use serde::Deserialize;

use super::seed_summary::{SeedGroup, SeedSummary};
use super::sweep_spec::{GridAxis, value_label};
use crate::metrics::{Interval, PlanningIntervals};

/// The planning metric a claim is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClaimMetric {
    /// L2 Avg (m).
    L2,
    /// Collision Avg (%).
    Collision,
    /// Paper TPC Avg (m).
    Tpc,
}

impl ClaimMetric {
    /// Its column name.
    pub fn name(self) -> &'static str {
        match self {
            Self::L2 => "L2 Avg",
            Self::Collision => "Col. Avg (%)",
            Self::Tpc => "TPC Avg (paper)",
        }
    }

    /// Its interval in `p`, in display units (collision in %).
    pub fn of(self, p: &PlanningIntervals) -> Option<Interval> {
        let (i, scale) = match self {
            Self::L2 => (p.l2_avg, 1.0),
            Self::Collision => (p.collision_avg, 100.0),
            Self::Tpc => (p.tpc_avg, 1.0),
        };
        i.map(|i| Interval {
            estimate: i.estimate * scale,
            low: i.low * scale,
            high: i.high * scale,
        })
    }
}

/// A set of grid values that picks points (`key = value` per named axis).
pub type Selector = BTreeMap<String, toml::Value>;

/// What a claim says.
#[derive(Debug, Clone, PartialEq)]
pub enum ClaimKind {
    /// The selected group is lower than every other group.
    Best(Selector),
    /// The first group is lower than the second.
    Lower(Selector, Selector),
}

/// One claim.
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    /// The claim in words.
    pub text: String,
    /// Its metric.
    pub metric: ClaimMetric,
    /// The split it is judged on.
    pub split: String,
    /// What it says.
    pub kind: ClaimKind,
}

/// The paper's numbers for one grid point (nuScenes: comparable in direction only).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperRow {
    /// Where in the paper (e.g. "Table 7, nuScenes val").
    pub source: String,
    /// The grid point it belongs to.
    pub values: Selector,
    /// L2 Avg (m).
    pub l2: Option<f64>,
    /// Collision Avg (%).
    pub collision: Option<f64>,
    /// TPC Avg (m).
    pub tpc: Option<f64>,
}

/// A `[[claim]]` table as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ClaimFile {
    text: String,
    metric: ClaimMetric,
    split: String,
    best: Option<Selector>,
    lower: Option<Selector>,
    than: Option<Selector>,
}

/// Checks that `sel` names grid axes (not the seed) with values they have.
pub(crate) fn check_selector(
    sel: &Selector,
    axes: &[GridAxis],
    seed_key: &str,
) -> Result<(), String> {
    if sel.is_empty() {
        return Err("the selector names no grid key".into());
    }
    for (key, value) in sel {
        if key == seed_key {
            return Err(format!(
                "`{key}` is the seed: claims are judged over the seeds"
            ));
        }
        let Some(axis) = axes.iter().find(|a| a.key == *key) else {
            return Err(format!("`{key}` is not a grid axis"));
        };
        if !axis.values.contains(value) {
            return Err(format!("`{key}` has no value {value} in the grid"));
        }
    }
    Ok(())
}

/// Checks that `sel` picks one grid point (over seeds): every axis but the seed named.
fn check_single(
    sel: &Selector,
    axes: &[GridAxis],
    seed_key: &str,
    what: &str,
) -> Result<(), String> {
    check_selector(sel, axes, seed_key)?;
    let missing: Vec<&str> = axes
        .iter()
        .filter(|a| a.key != seed_key && !sel.contains_key(&a.key))
        .map(|a| a.key.as_str())
        .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "`{what}` must pick one grid point; give a value for {}",
            missing.join(", ")
        ))
    }
}

impl ClaimFile {
    /// The claim, its selectors checked against `axes`: `best` and `lower` pick one point,
    /// `than` one or several (the claim is then "lower than each").
    pub(crate) fn check(self, axes: &[GridAxis], seed_key: &str) -> Result<Claim, String> {
        let kind = match (self.best, self.lower, self.than) {
            (Some(best), None, None) => {
                check_single(&best, axes, seed_key, "best")?;
                ClaimKind::Best(best)
            }
            (None, Some(lower), Some(than)) => {
                check_single(&lower, axes, seed_key, "lower")?;
                check_selector(&than, axes, seed_key)?;
                ClaimKind::Lower(lower, than)
            }
            _ => {
                return Err(
                    "give either `best = {…}` or both `lower = {…}` and `than = {…}`".into(),
                );
            }
        };
        Ok(Claim {
            text: self.text,
            metric: self.metric,
            split: self.split,
            kind,
        })
    }
}

/// Whether `group` matches `sel`.
pub fn matches(group: &SeedGroup, sel: &Selector) -> bool {
    sel.iter()
        .all(|(k, v)| group.values.iter().any(|(gk, gv)| gk == k && gv == v))
}

/// The selector as `name=value, …` for messages.
pub fn selector_label(sel: &Selector, axes: &[&GridAxis]) -> String {
    sel.iter()
        .map(|(k, v)| {
            let name = axes
                .iter()
                .find(|a| a.key == *k)
                .map_or(k.as_str(), |a| &a.name);
            format!("{name}={}", value_label(v))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// A claim's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every interval lies on the claimed side of 0.
    Supported,
    /// An interval lies on the other side.
    Contradicted,
    /// Neither.
    CannotTell,
    /// A group it needs has no evaluated point on the split.
    NoData,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Supported => "supported",
            Self::Contradicted => "contradicted",
            Self::CannotTell => "cannot tell at this power",
            Self::NoData => "not evaluated",
        })
    }
}

/// A judged claim: the verdict and the differences it rests on (`other − claimed`, so a
/// supported claim has every interval above 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    /// The verdict.
    pub verdict: Verdict,
    /// `(label of the other group, interval of other − claimed)`.
    pub differences: Vec<(String, Interval)>,
}

/// Judges `claim` on `seeds`.
pub fn judge(claim: &Claim, seeds: &SeedSummary<'_>) -> Judgement {
    let find = |sel: &Selector| -> Vec<usize> {
        (0..seeds.groups.len())
            .filter(|&g| matches(&seeds.groups[g], sel))
            .collect()
    };
    let (claimed, others): (Vec<usize>, Vec<usize>) = match &claim.kind {
        ClaimKind::Best(sel) => {
            let c = find(sel);
            let o = (0..seeds.groups.len()).filter(|g| !c.contains(g)).collect();
            (c, o)
        }
        ClaimKind::Lower(lower, than) => (find(lower), find(than)),
    };
    let no_data = Judgement {
        verdict: Verdict::NoData,
        differences: vec![],
    };
    if claimed.len() != 1 || others.is_empty() {
        return no_data;
    }
    let mut differences = Vec::new();
    for &o in &others {
        let Some(d) = seeds
            .difference(claimed[0], o, &claim.split)
            .and_then(|p| claim.metric.of(&p))
        else {
            return no_data;
        };
        differences.push((seeds.label(&seeds.groups[o]), d));
    }
    let verdict = if differences.iter().any(|(_, d)| d.high < 0.0) {
        Verdict::Contradicted
    } else if differences.iter().all(|(_, d)| d.low > 0.0) {
        Verdict::Supported
    } else {
        Verdict::CannotTell
    };
    Judgement {
        verdict,
        differences,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axes() -> Vec<GridAxis> {
        vec![GridAxis {
            key: "model.denoise.noise_scale".into(),
            name: "noise_scale".into(),
            values: vec![toml::Value::Float(0.0), toml::Value::Float(0.1)],
        }]
    }

    fn sel(v: f64) -> Selector {
        [(
            "model.denoise.noise_scale".to_string(),
            toml::Value::Float(v),
        )]
        .into()
    }

    #[test]
    fn selectors_must_name_grid_values() {
        let a = axes();
        assert!(check_selector(&sel(0.1), &a, "train.seed").is_ok());
        let e = check_selector(&sel(0.2), &a, "train.seed").unwrap_err();
        assert!(e.contains("no value 0.2"), "{e}");
        let seed: Selector = [("train.seed".to_string(), toml::Value::Integer(1))].into();
        assert!(
            check_selector(&seed, &a, "train.seed")
                .unwrap_err()
                .contains("is the seed")
        );
        let other: Selector = [("train.lr".to_string(), toml::Value::Float(1.0))].into();
        assert!(
            check_selector(&other, &a, "train.seed")
                .unwrap_err()
                .contains("not a grid axis")
        );
        assert!(check_selector(&Selector::new(), &a, "train.seed").is_err());
        // with two axes, `best` must name both; `than` may name one
        let mut two = axes();
        two.push(GridAxis {
            key: "planner.mpi".into(),
            name: "mpi".into(),
            values: vec!["add".into(), "query_mixer".into()],
        });
        let claim = |best: Option<Selector>, lower: Option<Selector>, than: Option<Selector>| {
            ClaimFile {
                text: "t".into(),
                metric: ClaimMetric::L2,
                split: "val".into(),
                best,
                lower,
                than,
            }
            .check(&two, "train.seed")
        };
        let e = claim(Some(sel(0.1)), None, None).unwrap_err();
        assert!(
            e.contains("`best` must pick one grid point; give a value for planner.mpi"),
            "{e}"
        );
        let mut full = sel(0.1);
        full.insert("planner.mpi".into(), "add".into());
        assert!(claim(Some(full.clone()), None, None).is_ok());
        assert!(claim(None, Some(full), Some(sel(0.0))).is_ok());
        assert!(claim(None, Some(sel(0.1)), Some(sel(0.0))).is_err());
        assert!(
            claim(None, None, Some(sel(0.0)))
                .unwrap_err()
                .contains("give either")
        );
    }
}
