//! Markdown blocks in the MomAD paper's table layouts for one split's results: Table 1
//! (planning at 1/2/3 s + Avg under both protocols and both TPC variants), the long-horizon rows
//! (4/5/6 s, 6 s models) and Table 3 (perception and motion).

use crate::eval::SplitResults;
use crate::metrics::{PlanningMetrics, Protocol, TpcVariant, table3_header, table3_row};

/// Horizons of the paper's Table 1 (s).
pub const TABLE1_HORIZONS_S: [usize; 3] = [1, 2, 3];
/// Horizons of the paper's long-horizon table (s).
pub const LONG_HORIZONS_S: [usize; 3] = [4, 5, 6];

/// Row label of a protocol, as the report names it.
pub fn protocol_label(protocol: Protocol) -> &'static str {
    match protocol {
        Protocol::RunningMean => "VAD running mean",
        Protocol::AtHorizon => "UniAD per-horizon †",
    }
}

/// Row label of a TPC variant, as the report names it.
pub fn tpc_label(tpc: TpcVariant) -> &'static str {
    match tpc {
        TpcVariant::Paper => "TPC paper",
        TpcVariant::Released => "TPC released code",
    }
}

/// The (protocol, TPC variant) combinations a run report shows, in row order.
pub const PLANNING_ROWS: [(Protocol, TpcVariant); 4] = [
    (Protocol::RunningMean, TpcVariant::Paper),
    (Protocol::RunningMean, TpcVariant::Released),
    (Protocol::AtHorizon, TpcVariant::Paper),
    (Protocol::AtHorizon, TpcVariant::Released),
];

/// What the protocol and TPC labels mean (printed under the planning tables).
pub const PLANNING_LEGEND: &str = "*VAD running mean*: the value at τ s averages every 0.5 s step up to τ \
(the paper's unmarked rows; SparseDrive/MomAD code). *UniAD per-horizon* †: the value of the step at τ s \
(the paper's † rows). *TPC paper*: the current plan against the previous frame's plan transformed into the \
current frame, on the overlapping steps (current k ↔ previous k + 1), within each scene. *TPC released \
code*: index-aligned, untransformed, against the previous evaluated sample in list order, as MomAD's \
released evaluator. L2 and Col. do not depend on the TPC variant. Col. is in %, L2 and TPC in m; \
Avg is the mean of the 1, 2 and 3 s values. *Reference: constant velocity*: the ego's current velocity (ego status) held for the horizon, no image seen; a planner that does not beat it has learned no more than the ego status.";

/// Table 1 of one model: 1/2/3 s + Avg, one row per entry of [`PLANNING_ROWS`].
pub fn table1_block(planning: &PlanningMetrics) -> String {
    let mut out = PlanningMetrics::markdown_header("Protocol · TPC", &TABLE1_HORIZONS_S, true);
    for (protocol, tpc) in PLANNING_ROWS {
        let label = format!("{} · {}", protocol_label(protocol), tpc_label(tpc));
        out.push('\n');
        out.push_str(&planning.table1_row(&label, protocol, tpc));
    }
    out
}

/// The long-horizon rows (4/5/6 s, no Avg) of a 6 s model; `None` for shorter horizons.
pub fn long_horizon_block(planning: &PlanningMetrics) -> Option<String> {
    if planning.horizons() < LONG_HORIZONS_S[LONG_HORIZONS_S.len() - 1] {
        return None;
    }
    let mut out = PlanningMetrics::markdown_header("Protocol · TPC", &LONG_HORIZONS_S, false);
    for (protocol, tpc) in PLANNING_ROWS {
        let label = format!("{} · {}", protocol_label(protocol), tpc_label(tpc));
        out.push('\n');
        out.push_str(&planning.long_horizon_row(&label, protocol, tpc));
    }
    Some(out)
}

/// Table 3 (detection mAP/NDS, map mAP/AP_ped, motion minADE, planning Avg) for one model,
/// planning under the VAD protocol with the paper's TPC, followed by the per-family detail
/// tables of what was evaluated.
pub fn table3_block(label: &str, split: &SplitResults) -> String {
    let mut out = table3_header("Method");
    out.push('\n');
    out.push_str(&table3_row(
        label,
        split.detection.as_ref(),
        split.map.as_ref(),
        split.motion.as_ref(),
        split.planning.as_ref(),
        Protocol::RunningMean,
        TpcVariant::Paper,
    ));
    if let Some(d) = &split.detection {
        out.push_str("\n\nDetection (nuScenes `detection_cvpr_2019`):\n\n");
        out.push_str(crate::metrics::DetectionMetrics::markdown_header());
        out.push('\n');
        out.push_str(&d.markdown_row());
    }
    if let Some(m) = &split.map {
        out.push_str("\n\nOnline mapping (Chamfer AP at 0.5 / 1.0 / 1.5 m, %):\n\n");
        out.push_str(crate::metrics::MapMetrics::markdown_header());
        out.push('\n');
        out.push_str(&m.markdown_row());
    }
    if let Some(m) = &split.motion {
        out.push_str("\n\nMotion prediction:\n\n");
        out.push_str(crate::metrics::MotionMetrics::markdown_header());
        out.push('\n');
        out.push_str(&m.markdown_row());
    }
    out
}

/// The Table 1 cell values of `planning` (L2, Col. in %, TPC; each over `horizons_s`, then Avg
/// when `with_avg`), matching [`PlanningMetrics::markdown_row`] cell for cell.
pub fn planning_values(
    planning: &PlanningMetrics,
    protocol: Protocol,
    tpc: TpcVariant,
    horizons_s: &[usize],
    with_avg: bool,
) -> Vec<Option<f64>> {
    let mut out = Vec::new();
    for (series, scale) in [
        (&planning.l2, 1.0),
        (&planning.collision, 100.0),
        (planning.tpc_series(tpc), 1.0),
    ] {
        for &h in horizons_s {
            out.push(series.value(protocol, h).map(|v| v * scale));
        }
        if with_avg {
            out.push(series.avg(protocol).map(|v| v * scale));
        }
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::metrics::PlanningOutcome;

    /// Planning metrics from per-sample outcomes over `steps` steps (`scale` shifts every value).
    pub(crate) fn planning(steps: usize, scale: f64) -> PlanningMetrics {
        let outcomes: Vec<PlanningOutcome> = (0..4)
            .map(|i| PlanningOutcome {
                token: format!("s{i}"),
                evaluated: true,
                l2: (0..steps).map(|k| scale * 0.1 * (k + 1) as f64).collect(),
                collision: (0..steps).map(|k| (i + k) % 5 == 0).collect(),
                gt_collision: vec![false; steps],
                tpc: (0..steps)
                    .map(|k| (i > 0 && k + 1 < steps).then(|| scale * 0.05 * (k + 1) as f64))
                    .collect(),
                tpc_released: (0..steps).map(|k| scale * 0.07 * (k + 1) as f64).collect(),
            })
            .collect();
        PlanningMetrics::from_outcomes(&outcomes, steps)
    }

    #[test]
    fn table1_has_both_protocols_and_tpc_variants() {
        let p = planning(6, 1.0);
        let block = table1_block(&p);
        let lines: Vec<&str> = block.lines().collect();
        assert_eq!(lines.len(), 2 + 4);
        assert!(lines[2].starts_with("| VAD running mean · TPC paper |"));
        assert!(lines[5].starts_with("| UniAD per-horizon † · TPC released code |"));
        // Running-mean L2 at 1 s averages the 0.1 and 0.2 steps; at-horizon takes 0.2.
        assert!(lines[2].contains("| 0.15 |"), "{}", lines[2]);
        assert!(
            lines[4].starts_with("| UniAD per-horizon † · TPC paper | 0.20 |"),
            "{}",
            lines[4]
        );
        let cols = lines[0].matches('|').count();
        assert!(lines.iter().all(|l| l.matches('|').count() == cols));
        assert_eq!(long_horizon_block(&p), None);
        let long = long_horizon_block(&planning(12, 1.0)).unwrap_or_default();
        assert!(
            long.starts_with("| Protocol · TPC | L2 (m) 4s | L2 (m) 5s | L2 (m) 6s |"),
            "{long}"
        );
        assert_eq!(long.lines().count(), 6);
    }

    #[test]
    fn planning_values_match_the_markdown_row() {
        let p = planning(6, 1.3);
        for (protocol, tpc) in PLANNING_ROWS {
            let row = p.table1_row("x", protocol, tpc);
            let cells: Vec<String> = planning_values(&p, protocol, tpc, &TABLE1_HORIZONS_S, true)
                .iter()
                .map(|v| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into()))
                .collect();
            assert_eq!(row, format!("| x | {} |", cells.join(" | ")));
        }
    }
}
