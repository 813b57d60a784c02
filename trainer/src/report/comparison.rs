//! [`compare`]: several models side by side in the paper's layout, per split (e.g. `momad` against
//! the `sparsedrive` variant on val and Turning, as the paper's Tables 1–3).

use std::fmt::Write as _;

use super::paper_layout::{
    LONG_HORIZONS_S, PLANNING_LEGEND, TABLE1_HORIZONS_S, planning_values, protocol_label, tpc_label,
};
use crate::eval::{EvalResults, SplitResults};
use crate::metrics::{PlanningMetrics, Protocol, TpcVariant, table3_header, table3_row};

/// Row label of the constant-velocity reference planner.
pub const CONSTANT_VELOCITY_LABEL: &str = "*reference: constant velocity (ego status)*";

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
/// planning results, shows "–".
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
                planning_table(&rows, protocol, tpc, &TABLE1_HORIZONS_S, true)
            );
        }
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
                    planning_table(&rows, protocol, tpc, &LONG_HORIZONS_S, false)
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
    }
    if !out.is_empty() {
        let _ = writeln!(out, "{PLANNING_LEGEND}");
    }
    out
}

fn planning_table(
    rows: &[(&str, Option<&SplitResults>)],
    protocol: Protocol,
    tpc: TpcVariant,
    horizons: &[usize],
    with_avg: bool,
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
        let cells: Vec<String> = match (values(a), values(b)) {
            (Some(va), Some(vb)) => va
                .iter()
                .zip(&vb)
                .map(|(x, y)| match (x, y) {
                    (Some(x), Some(y)) => format!("{:+.2}", y - x),
                    _ => "–".into(),
                })
                .collect(),
            _ => vec!["–".into(); columns],
        };
        let _ = writeln!(out, "| Δ {b_label} − {a_label} | {} |", cells.join(" | "));
    }
    // the constant-velocity yardstick, on the samples of the first model that has one
    if let Some(cv) = rows
        .iter()
        .find_map(|(_, s)| s.and_then(|s| s.constant_velocity.as_ref()))
    {
        out.push_str(&cv.markdown_row(CONSTANT_VELOCITY_LABEL, protocol, tpc, horizons, with_avg));
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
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
        assert_eq!(compare(&[]), "");
    }
}
