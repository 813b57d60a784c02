//! The MomAD paper's Table 3 layout (perception, mapping, motion and planning side by side), from
//! the results of each metric family. Tables 1–2 rows are [`super::PlanningMetrics::table1_row`]
//! and [`super::PlanningMetrics::long_horizon_row`].

use super::detection::DetectionMetrics;
use super::horizon_series::Protocol;
use super::map_ap::MapMetrics;
use super::motion::{MotionClass, MotionMetrics};
use super::planning::PlanningMetrics;
use super::tpc::TpcVariant;
use momad_dataloader::classes::MapClass;

/// Header of Table 3: detection mAP (the devkit's, and over the classes present), NDS, tracking
/// AMOTA, map mAP/AP_ped, motion mADE, planning Avg. L2/Col./TPC.
pub fn table3_header(label: &str) -> String {
    format!(
        "| {label} | det mAP | det mAP present | NDS | AMOTA | map mAP | AP_ped | mADE | L2 Avg | Col. Avg (%) | TPC Avg |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )
}

/// One Table 3 row. Missing families show "–" (momad has no tracking evaluation, so AMOTA is
/// always "–"); mADE is the car minADE; planning uses `protocol` and `tpc`.
pub fn table3_row(
    label: &str,
    detection: Option<&DetectionMetrics>,
    map: Option<&MapMetrics>,
    motion: Option<&MotionMetrics>,
    planning: Option<&PlanningMetrics>,
    protocol: Protocol,
    tpc: TpcVariant,
) -> String {
    let dash = || "–".to_string();
    let f = |v: Option<f64>, digits: usize| v.map(|x| format!("{x:.digits$}")).unwrap_or_else(dash);
    let cells = [
        label.to_string(),
        f(detection.map(|d| d.mean_ap), 3),
        f(detection.and_then(|d| d.mean_ap_over_present()), 3),
        f(detection.map(|d| d.nd_score), 3),
        dash(),
        f(map.map(|m| 100.0 * m.mean_ap), 1),
        f(
            map.and_then(|m| m.class_ap(MapClass::PedCrossing))
                .map(|v| 100.0 * v),
            1,
        ),
        f(
            motion
                .and_then(|m| m.class(MotionClass::Car))
                // with no true positive the devkit-style value is its 1.0 fill, not a distance
                .filter(|c| c.num_tp > 0)
                .map(|c| c.min_ade),
            2,
        ),
        f(planning.and_then(|p| p.l2.avg(protocol)), 2),
        f(
            planning
                .and_then(|p| p.collision.avg(protocol))
                .map(|v| 100.0 * v),
            2,
        ),
        f(planning.and_then(|p| p.tpc_series(tpc).avg(protocol)), 2),
    ];
    format!("| {} |", cells.join(" | "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map_ap::MapClassAp;

    #[test]
    fn row_has_one_cell_per_column() {
        let map = MapMetrics {
            thresholds: vec![0.5, 1.0, 1.5],
            classes: MapClass::ALL
                .iter()
                .map(|&class| MapClassAp {
                    class,
                    num_gts: 1,
                    num_preds: 1,
                    ap_by_threshold: vec![0.5; 3],
                    ap: 0.5,
                })
                .collect(),
            mean_ap: 0.559,
        };
        let row = table3_row(
            "MomAD",
            None,
            Some(&map),
            None,
            None,
            Protocol::RunningMean,
            TpcVariant::Released,
        );
        assert_eq!(
            row,
            "| MomAD | – | – | – | – | 55.9 | 50.0 | – | – | – | – |"
        );
        let header = table3_header("Method");
        assert_eq!(
            header.lines().next().map(|l| l.matches('|').count()),
            Some(row.matches('|').count())
        );
    }
}
