//! [`compare`]: several models side by side in the paper's layout, per split (e.g. `momad` against
//! the `sparsedrive` variant on val and Turning, as the paper's Tables 1–3).

use std::fmt::Write as _;

pub use super::paper_layout::{CONSTANT_VELOCITY_LABEL, INPUT_BLIND_LABEL};
use super::paper_layout::{
    LONG_HORIZONS_S, PLANNING_LEGEND, TABLE1_HORIZONS_S, planning_values, protocol_label,
    reference_rows, tpc_label, yardstick_header, yardstick_row,
};
use crate::eval::{EvalResults, SplitResults};
use crate::metrics::{
    BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Interval, PlanningIntervals, PlanningMetrics, Protocol,
    TpcVariant, paired_difference, table3_header, table3_row,
};

/// Fewest common scenes for which a difference is marked: a percentile bootstrap over fewer
/// scenes has too few distinct resamples to bound anything.
pub const MIN_SCENES_FOR_MARKS: usize = 10;

/// What a `*` after a difference means.
pub const SIGNIFICANCE_LEGEND: &str = "`*`: the 95 % paired bootstrap interval of the difference \
(the same scene resample applied to both runs, scenes both evaluated) excludes 0. Only the Avg values \
of the VAD running-mean protocol (L2, Col., paper TPC) are tested, and only with at least 10 common \
scenes.";

/// Whether a paired difference over `scenes` scenes is marked significant.
fn significant(d: &Interval, scenes: usize) -> bool {
    scenes >= MIN_SCENES_FOR_MARKS && d.excludes_zero()
}

/// The planning tables of a comparison, in order: the VAD protocol with the paper's TPC (the
/// paper's main rows), the UniAD protocol (its † rows), and the VAD protocol with the released
/// code's TPC.
const COMPARISON_TABLES: [(Protocol, TpcVariant); 3] = [
    (Protocol::RunningMean, TpcVariant::Paper),
    (Protocol::AtHorizon, TpcVariant::Paper),
    (Protocol::RunningMean, TpcVariant::Released),
];

/// A Markdown comparison of `models` (`(label, results)`, one row each, in the given order):
/// for every split that any of them has (in first-seen order), Table 1 (L2 / Col. / TPC at
/// 1/2/3 s + Avg) once per protocol and TPC variant, the 4/5/6 s rows when a model has a 6 s
/// horizon, and Table 3. With exactly two models each planning table ends with a
/// "Δ second − first" row (negative = the second is better). A model without a split, or without
/// planning results, shows "–". Every planning table ends with the input-blind and
/// constant-velocity reference rows (from the first model that has them); each split also gets
/// the Avg values with bootstrap intervals, the paired differences of every model against the
/// first (marked `*` where significant) and detection AP by distance.
pub fn compare(models: &[(&str, &EvalResults)]) -> String {
    let mut splits: Vec<&str> = Vec::new();
    for (_, r) in models {
        for s in &r.splits {
            if !splits.contains(&s.split.as_str()) {
                splits.push(&s.split);
            }
        }
    }
    let mut out = String::new();
    for split in splits {
        let rows: Vec<(&str, Option<&SplitResults>)> =
            models.iter().map(|(l, r)| (*l, r.split(split))).collect();
        let samples: Vec<String> = rows
            .iter()
            .map(|(l, s)| {
                format!(
                    "{l}: {}",
                    s.map(|s| format!("{} samples", s.samples))
                        .unwrap_or_else(|| "not evaluated".into())
                )
            })
            .collect();
        let _ = writeln!(out, "### Split `{split}` ({})\n", samples.join(", "));
        let paired = paired_against_first(&rows);
        for (protocol, tpc) in COMPARISON_TABLES {
            let _ = writeln!(
                out,
                "**Planning, {} · {}**\n",
                protocol_label(protocol),
                tpc_label(tpc)
            );
            let _ = writeln!(
                out,
                "{}",
                planning_table(&rows, protocol, tpc, &TABLE1_HORIZONS_S, true, &paired)
            );
        }
        yardsticks(&mut out, &rows, &paired);
        let long = rows.iter().any(|(_, s)| {
            s.and_then(|s| s.planning.as_ref())
                .is_some_and(|p| p.horizons() >= 6)
        });
        if long {
            for (protocol, tpc) in COMPARISON_TABLES {
                let _ = writeln!(
                    out,
                    "**Long horizon, {} · {}**\n",
                    protocol_label(protocol),
                    tpc_label(tpc)
                );
                let _ = writeln!(
                    out,
                    "{}",
                    planning_table(&rows, protocol, tpc, &LONG_HORIZONS_S, false, &paired)
                );
            }
        }
        let _ = writeln!(out, "**Perception and motion (Table 3 layout)**\n");
        let _ = writeln!(out, "{}", table3_header("Method"));
        for (label, s) in &rows {
            let _ = writeln!(
                out,
                "{}",
                table3_row(
                    label,
                    s.and_then(|s| s.detection.as_ref()),
                    s.and_then(|s| s.map.as_ref()),
                    s.and_then(|s| s.motion.as_ref()),
                    s.and_then(|s| s.planning.as_ref()),
                    Protocol::RunningMean,
                    TpcVariant::Paper,
                )
            );
        }
        let _ = writeln!(out);
        detection_bands(&mut out, &rows);
    }
    if !out.is_empty() {
        let _ = writeln!(out, "{PLANNING_LEGEND}\n\n{SIGNIFICANCE_LEGEND}");
    }
    out
}

/// Paired bootstrap differences of each model against the first (`None` for the first, and for
/// a model without per-scene totals).
fn paired_against_first(rows: &[(&str, Option<&SplitResults>)]) -> Vec<Option<PlanningIntervals>> {
    let first = rows.first().and_then(|(_, s)| *s);
    rows.iter()
        .enumerate()
        .map(|(i, (_, s))| {
            let (a, b) = (first?, (*s)?);
            if i == 0 || a.planning_scenes.is_empty() || b.planning_scenes.is_empty() {
                return None;
            }
            paired_difference(
                &a.planning_scenes,
                &b.planning_scenes,
                BOOTSTRAP_RESAMPLES,
                BOOTSTRAP_SEED,
            )
        })
        .collect()
}

fn marked(d: Option<&Interval>, scenes: usize, scale: f64) -> String {
    match d {
        Some(d) => format!(
            "{:+.2} [{:+.2}, {:+.2}]{}",
            d.estimate * scale,
            d.low * scale,
            d.high * scale,
            if significant(d, scenes) { "*" } else { "" }
        ),
        None => "–".into(),
    }
}

/// The Avg values with intervals per model plus the references once, then the paired
/// differences against the first model.
fn yardsticks(
    out: &mut String,
    rows: &[(&str, Option<&SplitResults>)],
    paired: &[Option<PlanningIntervals>],
) {
    if !rows
        .iter()
        .any(|(_, s)| s.is_some_and(|s| s.planning.is_some()))
    {
        return;
    }
    let _ = writeln!(
        out,
        "**Planning Avg with 95 % bootstrap intervals over scenes (VAD running mean · TPC paper)**\n"
    );
    let _ = writeln!(out, "{}", yardstick_header("Method"));
    for (label, s) in rows {
        let _ = writeln!(
            out,
            "{}",
            yardstick_row(
                label,
                s.and_then(|s| s.planning.as_ref()),
                s.and_then(|s| s.planning_intervals.as_ref()),
            )
        );
    }
    if let Some(reference) = rows
        .iter()
        .find_map(|(_, s)| s.filter(|s| s.input_blind.is_some() || s.constant_velocity.is_some()))
    {
        out.push_str(&reference_rows(reference));
    }
    let _ = writeln!(out);
    let Some((first, _)) = rows.first() else {
        return;
    };
    if rows.len() < 2 {
        return;
    }
    let _ = writeln!(
        out,
        "**Paired differences against {first} (95 % paired bootstrap over scenes; negative = better)**\n"
    );
    let _ = writeln!(
        out,
        "| paired difference | scenes | L2 Avg (m) | Col. Avg (%) | TPC Avg (m) |\n|---|---|---|---|---|"
    );
    for ((label, _), d) in rows.iter().zip(paired).skip(1) {
        let n = d.as_ref().map_or(0, |d| d.scenes);
        let _ = writeln!(
            out,
            "| {label} − {first} | {} | {} | {} | {} |",
            d.as_ref().map_or("–".into(), |d| d.scenes.to_string()),
            marked(d.as_ref().and_then(|d| d.l2_avg.as_ref()), n, 1.0),
            marked(d.as_ref().and_then(|d| d.collision_avg.as_ref()), n, 100.0),
            marked(d.as_ref().and_then(|d| d.tpc_avg.as_ref()), n, 1.0),
        );
    }
    let _ = writeln!(out);
}

/// Detection mAP by ego-distance band, one row per model.
fn detection_bands(out: &mut String, rows: &[(&str, Option<&SplitResults>)]) {
    let bands: Vec<String> = match rows
        .iter()
        .find_map(|(_, s)| s.filter(|s| !s.detection_bands.is_empty()))
    {
        Some(s) => s.detection_bands.iter().map(|b| b.label()).collect(),
        None => return,
    };
    let _ = writeln!(
        out,
        "**Detection mAP by ego distance (devkit mAP / mAP over the classes present)**\n"
    );
    let _ = writeln!(
        out,
        "| Method | {} |\n|{}|",
        bands.join(" | "),
        vec!["---"; bands.len() + 1].join("|")
    );
    for (label, s) in rows {
        let cells: Vec<String> = bands
            .iter()
            .map(|name| {
                s.and_then(|s| s.detection_bands.iter().find(|b| &b.label() == name))
                    .map_or("–".into(), |b| {
                        format!(
                            "{:.3} / {}",
                            b.mean_ap,
                            b.mean_ap_present.map_or("–".into(), |v| format!("{v:.3}"))
                        )
                    })
            })
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    let _ = writeln!(out);
}

fn planning_table(
    rows: &[(&str, Option<&SplitResults>)],
    protocol: Protocol,
    tpc: TpcVariant,
    horizons: &[usize],
    with_avg: bool,
    paired: &[Option<PlanningIntervals>],
) -> String {
    let mut out = PlanningMetrics::markdown_header("Method", horizons, with_avg);
    out.push('\n');
    let columns = 3 * (horizons.len() + usize::from(with_avg));
    let dashes = |label: &str| format!("| {label} | {} |", vec!["–"; columns].join(" | "));
    for (label, s) in rows {
        let row = match s.and_then(|s| s.planning.as_ref()) {
            Some(p) => p.markdown_row(label, protocol, tpc, horizons, with_avg),
            None => dashes(label),
        };
        out.push_str(&row);
        out.push('\n');
    }
    if let [(a_label, a), (b_label, b)] = rows {
        let values = |s: &Option<&SplitResults>| {
            s.and_then(|s| s.planning.as_ref())
                .map(|p| planning_values(p, protocol, tpc, horizons, with_avg))
        };
        // the Avg cells tested by the paired bootstrap: VAD protocol; TPC only for the paper's
        let d = paired.get(1).and_then(Option::as_ref);
        let tested = |i: usize| -> Option<&Interval> {
            let group = horizons.len() + 1;
            if !with_avg || protocol != Protocol::RunningMean || (i + 1) % group != 0 {
                return None;
            }
            match i / group {
                0 => d?.l2_avg.as_ref(),
                1 => d?.collision_avg.as_ref(),
                _ if tpc == TpcVariant::Paper => d?.tpc_avg.as_ref(),
                _ => None,
            }
        };
        let cells: Vec<String> = match (values(a), values(b)) {
            (Some(va), Some(vb)) => va
                .iter()
                .zip(&vb)
                .enumerate()
                .map(|(i, (x, y))| match (x, y) {
                    (Some(x), Some(y)) => {
                        let n = d.map_or(0, |d| d.scenes);
                        let star = tested(i).is_some_and(|t| significant(t, n));
                        format!("{:+.2}{}", y - x, if star { "*" } else { "" })
                    }
                    _ => "–".into(),
                })
                .collect(),
            _ => vec!["–".into(); columns],
        };
        let _ = writeln!(out, "| Δ {b_label} − {a_label} | {} |", cells.join(" | "));
    }
    // the references, on the samples of the first model that has them
    for (label, reference) in [
        (
            INPUT_BLIND_LABEL,
            rows.iter()
                .find_map(|(_, s)| s.and_then(|s| s.input_blind.as_ref())),
        ),
        (
            CONSTANT_VELOCITY_LABEL,
            rows.iter()
                .find_map(|(_, s)| s.and_then(|s| s.constant_velocity.as_ref())),
        ),
    ] {
        if let Some(m) = reference {
            let label = format!("*reference: {label}*");
            out.push_str(&m.markdown_row(&label, protocol, tpc, horizons, with_avg));
            out.push('\n');
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::ScenePlanningSums;
    use crate::report::run_report::tests::results;

    #[test]
    fn rows_per_model_per_split_with_a_delta() {
        let a = results("sparsedrive", 6, 1.0);
        let mut b = results("momad", 6, 0.8);
        b.splits.retain(|s| s.split == "val");
        let md = compare(&[("SparseDrive", &a), ("MomAD", &b)]);
        assert!(
            md.contains("### Split `val` (SparseDrive: 40 samples, MomAD: 40 samples)"),
            "{md}"
        );
        assert!(
            md.contains("### Split `turning` (SparseDrive: 40 samples, MomAD: not evaluated)"),
            "{md}"
        );
        assert_eq!(
            md.matches("**Planning, VAD running mean · TPC paper**")
                .count(),
            2
        );
        assert_eq!(
            md.matches("**Planning, UniAD per-horizon † · TPC paper**")
                .count(),
            2
        );
        assert_eq!(
            md.matches("**Planning, VAD running mean · TPC released code**")
                .count(),
            2
        );
        assert!(!md.contains("Long horizon"));
        // L2 at 1 s (running mean): 0.15 for SparseDrive, 0.12 for MomAD → Δ −0.03.
        assert!(md.contains("| SparseDrive | 0.15 |"), "{md}");
        assert!(md.contains("| MomAD | 0.12 |"), "{md}");
        assert!(md.contains("| Δ MomAD − SparseDrive | -0.03 |"), "{md}");
        // The turning split has no MomAD results: dashes, and a dashed Δ.
        let turning = &md[md.find("### Split `turning`").unwrap_or(0)..];
        assert!(turning.contains("| MomAD | – | – |"), "{turning}");
        assert!(
            turning.contains("| Δ MomAD − SparseDrive | – |"),
            "{turning}"
        );
        // Every table row has as many cells as its header.
        for block in md.split("\n\n").filter(|b| b.starts_with("| Method")) {
            let cols = block
                .lines()
                .next()
                .map(|l| l.matches('|').count())
                .unwrap_or(0);
            assert!(
                block.lines().all(|l| l.matches('|').count() == cols),
                "{block}"
            );
        }
    }

    #[test]
    fn long_horizon_tables_for_six_second_models_and_no_delta_for_three() {
        let a = results("sparsedrive", 12, 1.0);
        let b = results("momad", 12, 0.9);
        let c = results("momad-ns0", 12, 0.95);
        let md = compare(&[("A", &a), ("B", &b), ("C", &c)]);
        assert_eq!(
            md.matches("**Long horizon, VAD running mean · TPC paper**")
                .count(),
            2
        );
        assert!(
            md.contains("| Method | L2 (m) 4s | L2 (m) 5s | L2 (m) 6s | Col. (%) 4s |"),
            "{md}"
        );
        assert!(!md.contains("| Δ"), "no Δ row with three models");
        // …but the paired differences of B and C against A.
        assert!(md.contains("| B − A | 2 | "), "{md}");
        assert!(md.contains("| C − A | 2 | "), "{md}");
        assert_eq!(compare(&[]), "");
    }

    /// Each scene of every split repeated 6 times under new names (the same in every run).
    fn six_times(mut r: EvalResults) -> EvalResults {
        for s in &mut r.splits {
            s.planning_scenes = (0..6)
                .flat_map(|i| {
                    s.planning_scenes.iter().map(move |p| ScenePlanningSums {
                        scene: format!("{}{i}", p.scene),
                        ..p.clone()
                    })
                })
                .collect();
        }
        r
    }

    #[test]
    fn two_scenes_are_too_few_for_a_marker() {
        let a = results("sparsedrive", 6, 1.0);
        let b = results("momad", 6, 0.8);
        let md = compare(&[("SparseDrive", &a), ("MomAD", &b)]);
        assert!(
            md.contains("| MomAD − SparseDrive | 2 | -0.05 [-0.05, -0.05] |"),
            "{md}"
        );
        assert!(
            md.contains("| -0.05 | +0.00 |"),
            "no marker in the Δ row: {md}"
        );
    }

    #[test]
    fn references_once_and_paired_differences_marked() {
        let a = six_times(results("sparsedrive", 6, 1.0));
        let b = six_times(results("momad", 6, 0.8));
        let md = compare(&[("SparseDrive", &a), ("MomAD", &b)]);
        let val = &md[..md.find("### Split `turning`").unwrap_or(md.len())];
        // Every planning table ends with both references, once.
        assert_eq!(
            val.matches("| *reference: input-blind (per-command mean of train GT)* |")
                .count(),
            3,
            "{val}"
        );
        assert_eq!(
            val.matches("| *reference: constant velocity (privileged: reads GT ego status)* |")
                .count(),
            3
        );
        // Interval table: both runs and the references.
        assert!(
            val.contains("| SparseDrive | 0.25 | [0.25, 0.25] |"),
            "{val}"
        );
        assert!(
            val.contains("| input-blind (per-command mean of train GT) | 0.50 |"),
            "{val}"
        );
        // Every frame's L2 shrinks by 20 %: the paired L2 difference excludes 0 and is marked,
        // in the interval table and in the Δ row's L2 Avg cell.
        assert!(
            val.contains("| MomAD − SparseDrive | 12 | -0.05 [-0.05, -0.05]* |"),
            "{val}"
        );
        assert!(val.contains("| -0.05* |"), "{val}");
        // The UniAD protocol is not tested: no marker there.
        let uniad = &val[val.find("**Planning, UniAD").unwrap_or(0)..];
        let uniad = &uniad[..uniad.find("\n\n**").unwrap_or(uniad.len())];
        let delta = uniad.lines().find(|l| l.starts_with("| Δ")).unwrap_or("");
        assert!(delta.starts_with("| Δ MomAD − SparseDrive |"), "{uniad}");
        assert!(!delta.contains('*'), "{delta}");
        assert!(md.contains(SIGNIFICANCE_LEGEND));
        assert!(val.contains("| Method | 0–20 m |"), "{val}");
        assert!(val.contains("| MomAD | 0.050 / 0.500 |"), "{val}");
        assert!(
            val.contains("| Method | det mAP | det mAP present | NDS |"),
            "{val}"
        );
    }
}
