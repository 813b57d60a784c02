//! [`SeedSummary`]: a sweep's results aggregated over its training seeds (the `train.seed`
//! axis, given by hand or by `repeat = N`).
//!
//! Points that differ only in the seed form a *group*. Per group and metric: the number of done
//! seeds, their mean, sample standard deviation and the 95 % Student-t interval of the mean
//! (`mean ± t₀.₉₇₅,ₙ₋₁ · std / √n`; none for one seed). Every group is compared with the
//! sweep's reference, the first group: the frames of all its seeds are pooled per scene and the
//! planning Avg values (L2, collision, paper TPC) of the two pools are compared by the paired
//! scene bootstrap of [`paired_difference`] (the same scene draw for both; scenes are the
//! resampling unit because frames of a scene are correlated). A difference whose interval
//! excludes 0 is marked `*`. The seed spread and the scene interval answer different questions
//! (would another training run differ; would other scenes), so both are shown.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::claim::{PaperRow, matches};
use super::point_record::PointRecord;
use super::sweep_spec::{GridAxis, value_label};
use super::sweep_summary::{SUMMARY_COLUMNS, csv_line, summary_values};
use crate::eval::SplitResults;
use crate::metrics::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Interval, PlanningIntervals, ScenePlanningSums,
    paired_difference,
};
use crate::run_queue::RunOutcome;

/// The [`SUMMARY_COLUMNS`] aggregated over seeds: det mAP, map mAP, L2, collision, paper TPC.
pub const SEED_COLUMNS: [usize; 5] = [0, 3, 6, 7, 8];

/// Two-sided 95 % quantile of Student's t with `df` degrees of freedom (`df ≥ 1`; tabulated to
/// 30, then 2.00 to 60, 1.98 to 120 and the normal 1.96 beyond: each at most 1 % below the
/// exact value, so intervals are never more than 1 % too narrow).
pub fn t_975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => TABLE[df - 1],
        31..=60 => 2.00,
        61..=120 => 1.98,
        _ => 1.96,
    }
}

/// Mean, spread and interval of one metric over the seeds of a group.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeedStat {
    /// Seeds with a value.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Sample standard deviation (`n − 1`; 0 for one seed).
    pub std: f64,
    /// 95 % t-interval of the mean; `None` for one seed.
    pub interval: Option<(f64, f64)>,
}

impl SeedStat {
    /// The statistics of `values`; `None` when empty.
    pub fn of(values: &[f64]) -> Option<Self> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        if n == 1 {
            return Some(Self {
                n,
                mean,
                std: 0.0,
                interval: None,
            });
        }
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let std = var.sqrt();
        let half = t_975(n - 1) * std / (n as f64).sqrt();
        Some(Self {
            n,
            mean,
            std,
            interval: Some((mean - half, mean + half)),
        })
    }

    /// `mean ± std [low, high]` with `digits` decimals (`mean` alone for one seed).
    pub fn text(&self, digits: usize) -> String {
        match self.interval {
            Some((lo, hi)) => format!(
                "{:.digits$} ± {:.digits$} [{lo:.digits$}, {hi:.digits$}]",
                self.mean, self.std
            ),
            None => format!("{:.digits$}", self.mean),
        }
    }
}

/// Points that differ only in the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedGroup {
    /// The values of the other axes.
    pub values: Vec<(String, toml::Value)>,
    /// Indices into the records, in seed order.
    pub members: Vec<usize>,
}

/// A sweep's records grouped over the seed axis.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedSummary<'a> {
    /// The axes other than the seed.
    pub axes: Vec<&'a GridAxis>,
    /// Groups in first-seen order; the first is the reference.
    pub groups: Vec<SeedGroup>,
    records: &'a [PointRecord],
}

/// The frames of several runs on the same scenes, summed per scene (scenes in first-seen order).
pub fn pool_scenes<'a>(
    runs: impl IntoIterator<Item = &'a [ScenePlanningSums]>,
) -> Vec<ScenePlanningSums> {
    let mut out: Vec<ScenePlanningSums> = Vec::new();
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    for run in runs {
        for s in run {
            match index.get(&s.scene) {
                None => {
                    index.insert(s.scene.clone(), out.len());
                    out.push(s.clone());
                }
                Some(&i) => {
                    let p = &mut out[i];
                    p.frames += s.frames;
                    for (a, b) in p.l2.iter_mut().zip(&s.l2) {
                        *a += b;
                    }
                    for (a, b) in p.collisions.iter_mut().zip(&s.collisions) {
                        *a += b;
                    }
                    for (a, b) in p.tpc.iter_mut().zip(&s.tpc) {
                        *a += b;
                    }
                    for (a, b) in p.tpc_counts.iter_mut().zip(&s.tpc_counts) {
                        *a += b;
                    }
                }
            }
        }
    }
    out
}

impl<'a> SeedSummary<'a> {
    /// Groups `records` (of a grid with `axes`) over the axis `seed_axis`.
    pub fn new(axes: &'a [GridAxis], seed_axis: usize, records: &'a [PointRecord]) -> Self {
        let mut groups: Vec<SeedGroup> = Vec::new();
        for (i, r) in records.iter().enumerate() {
            let values: Vec<(String, toml::Value)> = r
                .values
                .iter()
                .enumerate()
                .filter(|(a, _)| *a != seed_axis)
                .map(|(_, v)| v.clone())
                .collect();
            match groups.iter_mut().find(|g| g.values == values) {
                Some(g) => g.members.push(i),
                None => groups.push(SeedGroup {
                    values,
                    members: vec![i],
                }),
            }
        }
        Self {
            axes: axes
                .iter()
                .enumerate()
                .filter(|(a, _)| *a != seed_axis)
                .map(|(_, a)| a)
                .collect(),
            groups,
            records,
        }
    }

    fn split_results(&self, group: &SeedGroup, split: &str) -> Vec<&'a SplitResults> {
        group
            .members
            .iter()
            .filter_map(|&i| match &self.records[i].outcome {
                RunOutcome::Done(res) => res.split(split),
                _ => None,
            })
            .collect()
    }

    /// Per [`SEED_COLUMNS`] entry, the statistics of `group` on `split`.
    pub fn stats(&self, group: &SeedGroup, split: &str) -> Vec<Option<SeedStat>> {
        let values: Vec<[Option<f64>; 10]> = self
            .split_results(group, split)
            .into_iter()
            .map(summary_values)
            .collect();
        SEED_COLUMNS
            .iter()
            .map(|&c| SeedStat::of(&values.iter().filter_map(|v| v[c]).collect::<Vec<_>>()))
            .collect()
    }

    /// The paired scene-bootstrap difference `b − a` of the seed-pooled planning Avg values of
    /// groups `a` and `b` on `split`; `None` without common scenes.
    pub fn difference(&self, a: usize, b: usize, split: &str) -> Option<PlanningIntervals> {
        let pooled = |g: &SeedGroup| {
            pool_scenes(
                self.split_results(g, split)
                    .into_iter()
                    .map(|s| s.planning_scenes.as_slice()),
            )
        };
        paired_difference(
            &pooled(self.groups.get(a)?),
            &pooled(self.groups.get(b)?),
            BOOTSTRAP_RESAMPLES,
            BOOTSTRAP_SEED,
        )
    }

    /// The difference `group − reference` (the first group); `None` for the reference itself.
    pub fn versus_reference(&self, group: usize, split: &str) -> Option<PlanningIntervals> {
        if group == 0 {
            return None;
        }
        self.difference(0, group, split)
    }

    /// The group's values as `name=value, …`.
    pub fn label(&self, g: &SeedGroup) -> String {
        self.axes
            .iter()
            .zip(&g.values)
            .map(|(a, (_, v))| format!("{}={}", a.name, value_label(v)))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn group_label(&self, g: &SeedGroup) -> Vec<String> {
        g.values.iter().map(|(_, v)| value_label(v)).collect()
    }

    /// The Markdown table of `split`, with the paper's numbers of `paper` beside the groups
    /// they name.
    pub fn markdown(&self, split: &str, paper: &[PaperRow]) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "### Over seeds, split `{split}`\n\nMean ± std over the done seeds [95 % t-interval of the mean]; \
             Δ vs #1: the seed-pooled frames of each group against those of group #1, paired scene \
             bootstrap ({BOOTSTRAP_RESAMPLES} resamples), `*` where the interval excludes 0.\n"
        );
        let mut header = vec!["#".to_string()];
        header.extend(self.axes.iter().map(|a| a.name.clone()));
        header.push("seeds done".into());
        header.extend(
            SEED_COLUMNS
                .iter()
                .map(|&c| SUMMARY_COLUMNS[c].0.to_string()),
        );
        header.extend(["ΔL2 vs #1", "ΔCol. (%) vs #1", "ΔTPC vs #1"].map(String::from));
        if !paper.is_empty() {
            header.push("paper L2 / Col. (%) / TPC (nuScenes; direction only)".into());
        }
        let _ = writeln!(out, "| {} |", header.join(" | "));
        let _ = writeln!(out, "|{}|", vec!["---"; header.len()].join("|"));
        for (gi, g) in self.groups.iter().enumerate() {
            let mut cells = vec![(gi + 1).to_string()];
            cells.extend(self.group_label(g));
            let stats = self.stats(g, split);
            let done = self.split_results(g, split).len();
            cells.push(format!("{done} / {}", g.members.len()));
            for (s, &c) in stats.iter().zip(&SEED_COLUMNS) {
                cells.push(s.map_or("–".into(), |s| s.text(SUMMARY_COLUMNS[c].2)));
            }
            let diff = self.versus_reference(gi, split);
            let d = |f: fn(&PlanningIntervals) -> Option<Interval>, scale: f64| match diff
                .as_ref()
                .and_then(f)
            {
                Some(i) => format!(
                    "{:+.2} [{:+.2}, {:+.2}]{}",
                    i.estimate * scale,
                    i.low * scale,
                    i.high * scale,
                    if i.excludes_zero() { " *" } else { "" }
                ),
                None if gi == 0 => "ref.".into(),
                None => "–".into(),
            };
            cells.push(d(|p| p.l2_avg, 1.0));
            cells.push(d(|p| p.collision_avg, 100.0));
            cells.push(d(|p| p.tpc_avg, 1.0));
            if !paper.is_empty() {
                let f = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.2}"));
                cells.push(
                    paper
                        .iter()
                        .filter(|r| matches(g, &r.values))
                        .map(|r| {
                            format!(
                                "{} / {} / {} ({})",
                                f(r.l2),
                                f(r.collision),
                                f(r.tpc),
                                r.source
                            )
                        })
                        .collect::<Vec<_>>()
                        .join("; "),
                );
            }
            let _ = writeln!(out, "| {} |", cells.join(" | "));
        }
        let _ = writeln!(out);
        out
    }

    /// The CSV of every group and split: axes, split, seeds done, then mean, std, low, high per
    /// [`SEED_COLUMNS`] entry and the three paired differences with their bounds.
    pub fn csv(&self, splits: &[String]) -> String {
        let mut header: Vec<String> = vec!["group".into()];
        header.extend(self.axes.iter().map(|a| a.key.clone()));
        header.extend(["split".into(), "seeds_done".into(), "seeds".into()]);
        for &c in &SEED_COLUMNS {
            let name = SUMMARY_COLUMNS[c].1;
            header.extend(["mean", "std", "low", "high"].map(|s| format!("{name}_{s}")));
        }
        for name in ["l2_avg", "col_avg_pct", "tpc_avg_paper"] {
            header.extend(["", "_low", "_high"].map(|s| format!("delta_{name}{s}")));
        }
        let line = |cells: Vec<String>| csv_line(&cells);
        let num = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
        let mut out = line(header);
        for (gi, g) in self.groups.iter().enumerate() {
            for split in splits {
                let mut cells = vec![(gi + 1).to_string()];
                cells.extend(self.group_label(g));
                cells.push(split.clone());
                cells.push(self.split_results(g, split).len().to_string());
                cells.push(g.members.len().to_string());
                for s in self.stats(g, split) {
                    cells.push(num(s.map(|s| s.mean)));
                    cells.push(num(s.map(|s| s.std)));
                    cells.push(num(s.and_then(|s| s.interval).map(|i| i.0)));
                    cells.push(num(s.and_then(|s| s.interval).map(|i| i.1)));
                }
                let diff = self.versus_reference(gi, split);
                for (f, scale) in [
                    (
                        (|p: &PlanningIntervals| p.l2_avg)
                            as fn(&PlanningIntervals) -> Option<Interval>,
                        1.0,
                    ),
                    (|p: &PlanningIntervals| p.collision_avg, 100.0),
                    (|p: &PlanningIntervals| p.tpc_avg, 1.0),
                ] {
                    let i = diff.as_ref().and_then(f);
                    cells.push(num(i.map(|i| i.estimate * scale)));
                    cells.push(num(i.map(|i| i.low * scale)));
                    cells.push(num(i.map(|i| i.high * scale)));
                }
                out.push_str(&line(cells));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_and_seed_statistics() {
        assert_eq!(t_975(1), 12.706);
        assert_eq!(t_975(4), 2.776);
        assert_eq!(t_975(500), 1.96);
        assert!(t_975(0).is_nan());
        // numpy: mean 2, std(ddof=1) 1, half width 4.303 / sqrt(3)
        let s = SeedStat::of(&[1.0, 2.0, 3.0]).unwrap_or_else(|| panic!("no stat"));
        assert_eq!(s.n, 3);
        assert!((s.mean - 2.0).abs() < 1e-12 && (s.std - 1.0).abs() < 1e-12);
        let (lo, hi) = s.interval.unwrap_or_default();
        assert!((hi - 2.0 - 4.303 / 3f64.sqrt()).abs() < 1e-9, "{hi}");
        assert!((2.0 - lo - 4.303 / 3f64.sqrt()).abs() < 1e-9, "{lo}");
        assert_eq!(s.text(2), "2.00 ± 1.00 [-0.48, 4.48]");
        let one = SeedStat::of(&[0.5]).unwrap_or_else(|| panic!("no stat"));
        assert_eq!((one.std, one.interval), (0.0, None));
        assert_eq!(one.text(1), "0.5");
        assert_eq!(SeedStat::of(&[]), None);
    }

    fn scene(name: &str, frames: usize, l2: f64, col: usize) -> ScenePlanningSums {
        ScenePlanningSums {
            scene: name.into(),
            frames,
            l2: vec![l2; 2],
            collisions: vec![col; 2],
            tpc: vec![0.5; 2],
            tpc_counts: vec![frames; 2],
        }
    }

    #[test]
    fn scenes_pool_by_token_across_runs() {
        let a = vec![scene("s1", 3, 1.5, 1), scene("s2", 2, 1.0, 0)];
        let b = vec![scene("s2", 4, 2.0, 1), scene("s3", 1, 0.5, 0)];
        let p = pool_scenes([a.as_slice(), b.as_slice()]);
        assert_eq!(
            p.iter().map(|s| s.scene.as_str()).collect::<Vec<_>>(),
            ["s1", "s2", "s3"]
        );
        assert_eq!(p[1].frames, 6);
        assert_eq!(p[1].l2, vec![3.0, 3.0]);
        assert_eq!(p[1].collisions, vec![1, 1]);
        assert_eq!(p[1].tpc_counts, vec![6, 6]);
    }
}
