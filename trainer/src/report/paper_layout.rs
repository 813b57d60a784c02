//! Markdown blocks in the MomAD paper's table layouts for one split's results: Table 1
//! (planning at 1/2/3 s + Avg under both protocols and both TPC variants), the long-horizon rows
//! (4/5/6 s, 6 s models) and Table 3 (perception and motion).

use std::fmt::Write as _;

use momad_dataloader::classes::Command;

use crate::eval::SplitResults;
use crate::metrics::detection::DEVKIT_CLASS_ORDER;
use crate::metrics::{
    BOOTSTRAP_RESAMPLES, DetectionBand, Interval, PlanDiagnostics, PlanningIntervals,
    PlanningMetrics, Protocol, TpcVariant, table3_header, table3_row,
};

/// Row label of the input-blind reference planner.
pub const INPUT_BLIND_LABEL: &str = "input-blind (per-command mean of train GT)";
/// Row label of the constant-velocity reference planner.
pub const CONSTANT_VELOCITY_LABEL: &str = "constant velocity (privileged: reads GT ego status)";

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
Avg is the mean of the 1, 2 and 3 s values. *input-blind (per-command mean of train GT)*: for each \
driving command, the mean GT ego trajectory of the training split; it sees only the command (no image, \
no ego status), so a planner that does not beat it has learned nothing beyond the command. *constant \
velocity (privileged: reads GT ego status)*: the ego's current velocity held for the horizon, no image \
seen; it reads the GT ego status, which a camera-only planner must infer. Intervals are 95 % percentile \
bootstrap intervals over scenes (scenes resampled with replacement, fixed seed).";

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

fn avg_cell(v: Option<f64>, scale: f64) -> String {
    v.map(|x| format!("{:.2}", x * scale))
        .unwrap_or_else(|| "–".into())
}

fn interval_cell(i: Option<&Interval>, scale: f64) -> String {
    i.map(|i| format!("[{:.2}, {:.2}]", i.low * scale, i.high * scale))
        .unwrap_or_else(|| "–".into())
}

/// Header of [`yardstick_row`].
pub fn yardstick_header(label: &str) -> String {
    format!(
        "| {label} | L2 Avg (m) | 95 % CI | Col. Avg (%) | 95 % CI | TPC Avg (m) | 95 % CI |\n|---|---|---|---|---|---|---|"
    )
}

/// Planning Avg values (VAD running mean, paper TPC) with their bootstrap intervals; "–" where
/// absent.
pub fn yardstick_row(
    label: &str,
    planning: Option<&PlanningMetrics>,
    intervals: Option<&PlanningIntervals>,
) -> String {
    let p = Protocol::RunningMean;
    let cells = [
        label.to_string(),
        avg_cell(planning.and_then(|m| m.l2.avg(p)), 1.0),
        interval_cell(intervals.and_then(|i| i.l2_avg.as_ref()), 1.0),
        avg_cell(planning.and_then(|m| m.collision.avg(p)), 100.0),
        interval_cell(intervals.and_then(|i| i.collision_avg.as_ref()), 100.0),
        avg_cell(
            planning.and_then(|m| m.tpc_series(TpcVariant::Paper).avg(p)),
            1.0,
        ),
        interval_cell(intervals.and_then(|i| i.tpc_avg.as_ref()), 1.0),
    ];
    format!("| {} |", cells.join(" | "))
}

/// The two reference rows of a split (input-blind, constant velocity), where present.
pub fn reference_rows(split: &SplitResults) -> String {
    let mut out = String::new();
    if split.input_blind.is_some() {
        out.push_str(&yardstick_row(
            INPUT_BLIND_LABEL,
            split.input_blind.as_ref(),
            split.input_blind_intervals.as_ref(),
        ));
        out.push('\n');
    }
    if split.constant_velocity.is_some() {
        out.push_str(&yardstick_row(
            CONSTANT_VELOCITY_LABEL,
            split.constant_velocity.as_ref(),
            split.constant_velocity_intervals.as_ref(),
        ));
        out.push('\n');
    }
    out
}

/// The planner against both references, with intervals and a line saying how they were drawn.
pub fn yardstick_block(planner_label: &str, split: &SplitResults) -> String {
    let mut out = yardstick_header("Planner");
    out.push('\n');
    out.push_str(&yardstick_row(
        planner_label,
        split.planning.as_ref(),
        split.planning_intervals.as_ref(),
    ));
    out.push('\n');
    out.push_str(&reference_rows(split));
    let scenes = split.planning_intervals.as_ref().map_or(0, |i| i.scenes);
    let _ = write!(
        out,
        "\nVAD running mean, paper TPC; 95 % bootstrap intervals over {scenes} scenes ({BOOTSTRAP_RESAMPLES} resamples)."
    );
    out
}

/// Oracle selection, the selected-mode histogram per command and the speed R².
pub fn plan_diagnostics_block(d: &PlanDiagnostics) -> String {
    let p = Protocol::RunningMean;
    let mut out =
        String::from("| L2 (m), VAD running mean | 1s | 2s | 3s | Avg |\n|---|---|---|---|---|\n");
    for (label, series) in [
        ("reported plan", &d.selected_l2),
        ("oracle mode of the command", &d.oracle_l2),
    ] {
        let cells: Vec<String> = TABLE1_HORIZONS_S
            .iter()
            .map(|&h| avg_cell(series.value(p, h), 1.0))
            .chain([avg_cell(series.avg(p), 1.0)])
            .collect();
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    let _ = writeln!(
        out,
        "\n{} frames with complete GT; the oracle takes, per frame, the candidate of the frame's command with the smallest mean L2 to the GT.\n",
        d.n_l2_frames
    );
    let modes: Vec<String> = (0..d.modes).map(|m| format!("mode {m}")).collect();
    let _ = writeln!(
        out,
        "| selected | {} | distinct | entropy (bits, max {:.2}) |",
        modes.join(" | "),
        (d.modes.max(1) as f64).log2()
    );
    let _ = writeln!(out, "|{}|", vec!["---"; d.modes + 3].join("|"));
    for (c, counts) in d.mode_histogram.iter().enumerate() {
        let name = Command::ALL.get(c).map_or("?", |c| c.name());
        let cells: Vec<String> = counts.iter().map(usize::to_string).collect();
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} |",
            cells.join(" | "),
            d.distinct_modes.get(c).copied().unwrap_or(0),
            d.mode_entropy_bits
                .get(c)
                .copied()
                .flatten()
                .map_or("–".into(), |e| format!("{e:.2}"))
        );
    }
    let _ = write!(
        out,
        "\nForward-speed R² of the predicted ego status against the GT (`ego_status[6]`, {} frames): {}.",
        d.n_speed_frames,
        d.speed_r2.map_or("–".into(), |r| format!("{r:.3}"))
    );
    out
}

/// Detection AP per ego-distance band: devkit mAP, mAP over the classes present and per-class AP
/// ("–" for a class without GT in the band).
pub fn detection_bands_block(bands: &[DetectionBand]) -> String {
    let names: Vec<&str> = DEVKIT_CLASS_ORDER.iter().map(|c| c.name()).collect();
    let mut out = format!(
        "| band | mAP | mAP present | {} |\n|{}|",
        names.join(" | "),
        vec!["---"; names.len() + 3].join("|")
    );
    for b in bands {
        let per_class: Vec<String> = DEVKIT_CLASS_ORDER
            .iter()
            .map(|&c| {
                b.classes
                    .iter()
                    .find(|a| a.class == c && a.num_gt > 0)
                    .map_or("–".into(), |a| format!("{:.3}", a.ap))
            })
            .collect();
        let _ = write!(
            out,
            "\n| {} | {:.3} | {} | {} |",
            b.label(),
            b.mean_ap,
            b.mean_ap_present.map_or("–".into(), |v| format!("{v:.3}")),
            per_class.join(" | ")
        );
    }
    out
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
        out.push_str(
            "\n\n*mAP* is the devkit's (mean over all 10 classes, absent classes count 0); *mAP present* \
             averages the classes with at least one GT box.",
        );
    }
    if !split.detection_bands.is_empty() {
        out.push_str(
            "\n\nDetection AP by ego distance (GT and predictions each kept by their own BEV distance \
             to the ego, then the devkit evaluation; class ranges still apply):\n\n",
        );
        out.push_str(&detection_bands_block(&split.detection_bands));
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
    use crate::metrics::{PlanningOutcome, ScenePlanningSums, scene_planning_sums};

    /// Planning metrics from per-sample outcomes over `steps` steps (`scale` shifts every value).
    pub(crate) fn planning(steps: usize, scale: f64) -> PlanningMetrics {
        PlanningMetrics::from_outcomes(&outcomes(steps, scale), steps)
    }

    /// The per-scene totals of [`planning`]'s frames (two scenes of two frames).
    pub(crate) fn planning_scenes(steps: usize, scale: f64) -> Vec<ScenePlanningSums> {
        scene_planning_sums(&outcomes(steps, scale), &["a", "a", "b", "b"], steps)
    }

    /// The per-sample outcomes behind [`planning`].
    fn outcomes(steps: usize, scale: f64) -> Vec<PlanningOutcome> {
        (0..4)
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
            .collect()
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

    #[test]
    fn yardstick_rows_show_avg_values_and_intervals() {
        let p = planning(6, 1.0);
        let i = PlanningIntervals {
            scenes: 2,
            resamples: 10,
            l2_avg: Some(Interval {
                estimate: 0.25,
                low: 0.2,
                high: 0.3,
            }),
            collision_avg: Some(Interval {
                estimate: 0.1,
                low: 0.05,
                high: 0.125,
            }),
            tpc_avg: None,
        };
        let row = yardstick_row("x", Some(&p), Some(&i));
        assert!(row.starts_with("| x | 0.25 | [0.20, 0.30] | "), "{row}");
        assert!(row.contains("| [5.00, 12.50] |"), "collision in %: {row}");
        assert!(row.ends_with("| – |"), "no TPC interval: {row}");
        let header = yardstick_header("Planner");
        assert_eq!(
            header.lines().next().map(|l| l.matches('|').count()),
            Some(row.matches('|').count())
        );
        assert_eq!(
            yardstick_row("y", None, None),
            "| y | – | – | – | – | – | – |"
        );
    }

    #[test]
    fn diagnostics_and_band_blocks_have_one_row_per_command_and_band() {
        let d = PlanDiagnostics {
            n_l2_frames: 3,
            selected_l2: crate::metrics::HorizonSeries::from_sums(&[3.0; 6], &[3; 6]),
            oracle_l2: crate::metrics::HorizonSeries::from_sums(&[1.5; 6], &[3; 6]),
            modes: 3,
            mode_histogram: vec![vec![1, 0, 0], vec![0, 0, 0], vec![1, 1, 0]],
            distinct_modes: vec![1, 0, 2],
            mode_entropy_bits: vec![Some(0.0), None, Some(1.0)],
            speed_r2: None,
            n_speed_frames: 0,
        };
        let md = plan_diagnostics_block(&d);
        assert!(
            md.contains("| reported plan | 1.00 | 1.00 | 1.00 | 1.00 |"),
            "{md}"
        );
        assert!(md.contains("| oracle mode of the command | 0.50 |"), "{md}");
        assert!(
            md.contains(
                "| selected | mode 0 | mode 1 | mode 2 | distinct | entropy (bits, max 1.58) |"
            ),
            "{md}"
        );
        assert!(md.contains("| right | 1 | 0 | 0 | 1 | 0.00 |"), "{md}");
        assert!(md.contains("| left | 0 | 0 | 0 | 0 | – |"), "{md}");
        assert!(md.contains("| straight | 1 | 1 | 0 | 2 | 1.00 |"), "{md}");
        assert!(md.contains("(`ego_status[6]`, 0 frames): –."), "{md}");
        let bands = detection_bands_block(&[DetectionBand {
            min_m: 20.0,
            max_m: 30.0,
            mean_ap: 0.03,
            mean_ap_present: Some(0.15),
            classes: vec![crate::metrics::detection_band::BandClassAp {
                class: momad_dataloader::classes::DetClass::Truck,
                num_gt: 2,
                ap: 0.3,
            }],
        }]);
        let lines: Vec<&str> = bands.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with("| band | mAP | mAP present | car | truck |"));
        assert_eq!(
            lines[2],
            "| 20–30 m | 0.030 | 0.150 | – | 0.300 | – | – | – | – | – | – | – | – |"
        );
        assert_eq!(lines[0].matches('|').count(), lines[2].matches('|').count());
    }
}
