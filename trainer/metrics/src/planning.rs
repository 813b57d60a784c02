//! Open-loop planning metrics of the MomAD paper: L2, collision rate and TPC per step, reported at
//! 1/2/3 s (and 4/5/6 s for 6 s models) under both protocols of [`super::horizon_series`].
//!
//! The sample rules follow the reference evaluator (`planning_eval_roboAD.py`, spec §7.2):
//! - samples are evaluated in the given (scene, timestamp) order;
//! - a sample with any invalid GT step within the horizon is skipped and counted nowhere (it does
//!   not update the released TPC's "previous sample" either);
//! - `L2[k] = ‖p[k] − g[k]‖` on cumulative positions in the lidar frame;
//! - collision at step `k` iff the predicted ego box intersects a GT box of the future sample
//!   `n + k + 1` **and** the GT ego box at that step does not ([`super::collision`],
//!   [`super::collision_gt`]); the GT-trajectory collisions are reported as `gt_collision`
//!   (the reference's `obj_col`);
//! - TPC in the paper's and in the released code's variant ([`super::tpc`]).

use std::collections::BTreeMap;
use std::fmt;

use glam::DAffine3;
use momad_dataloader::sample::Sample;
use serde::{Deserialize, Serialize};

use super::collision::trajectory_collisions;
use super::collision_gt::{CollisionGt, collision_gt_from_samples};
use super::horizon_series::{AVG_HORIZONS_S, HorizonSeries, Protocol, STEPS_PER_SECOND};
use super::metrics_error::MetricsError;
use super::tpc::{TpcVariant, paper_distances, released_distances};

/// One evaluated keyframe: the predicted plan, its GT and what is needed for collisions and TPC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningFrame {
    /// Sample token.
    pub token: String,
    /// Scene token (TPC pairs never cross scenes).
    pub scene_token: String,
    /// Keyframe index within the scene.
    pub frame_index: usize,
    /// Lidar → global of this keyframe.
    pub lidar2global: DAffine3,
    /// Predicted plan: cumulative positions `[x, y]` (m), 0.5 s apart, lidar frame.
    pub plan: Vec<[f64; 2]>,
    /// GT ego future: cumulative positions, lidar frame.
    pub gt: Vec<[f64; 2]>,
    /// Validity of each GT step.
    pub gt_valid: Vec<bool>,
    /// Future GT boxes per step, in this keyframe's lidar frame.
    pub collision_gt: CollisionGt,
}

/// Per-sample planning values (a diagnostic; [`PlanningMetrics`] aggregates them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningOutcome {
    /// Sample token.
    pub token: String,
    /// Whether the sample passed the skip rule (complete GT over the horizon).
    pub evaluated: bool,
    /// L2 per step (empty when skipped).
    pub l2: Vec<f64>,
    /// Collision of the plan (and not of the GT) per step.
    pub collision: Vec<bool>,
    /// Collision of the GT trajectory per step.
    pub gt_collision: Vec<bool>,
    /// Paper TPC per step; all `None` without a predecessor in the scene.
    pub tpc: Vec<Option<f64>>,
    /// Released-code TPC per step.
    pub tpc_released: Vec<f64>,
}

/// The planning metrics of one evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningMetrics {
    /// Steps per plan (6 for 3 s, 12 for 6 s).
    pub steps: usize,
    /// Evaluated samples (complete GT).
    pub n_samples: usize,
    /// Skipped samples (incomplete GT).
    pub n_skipped: usize,
    /// Samples with a TPC predecessor (paper variant).
    pub n_tpc_pairs: usize,
    /// L2 (m).
    pub l2: HorizonSeries,
    /// Collision rate of the plan, as a fraction (the tables show %).
    pub collision: HorizonSeries,
    /// Collision rate of the GT trajectory (`obj_col`), as a fraction.
    pub gt_collision: HorizonSeries,
    /// TPC as the paper defines it (m).
    pub tpc: HorizonSeries,
    /// TPC as the released code computes it (m).
    pub tpc_released: HorizonSeries,
}

/// Computes the per-sample outcomes of `frames` (in scene/timestamp order) over `steps` steps.
///
/// # Errors
/// [`MetricsError::PlanningSteps`] for an odd or zero horizon; [`MetricsError::PlanLength`],
/// [`MetricsError::GtLength`] or [`MetricsError::CollisionStepCount`] when a frame is shorter than
/// the horizon.
pub fn planning_outcomes(
    frames: &[PlanningFrame],
    steps: usize,
) -> Result<Vec<PlanningOutcome>, MetricsError> {
    if steps == 0 || !steps.is_multiple_of(STEPS_PER_SECOND) {
        return Err(MetricsError::PlanningSteps { steps });
    }
    for f in frames {
        if f.plan.len() != steps {
            return Err(MetricsError::PlanLength {
                token: f.token.clone(),
                expected: steps,
                got: f.plan.len(),
            });
        }
        let gt_len = f.gt.len().min(f.gt_valid.len());
        if gt_len < steps {
            return Err(MetricsError::GtLength {
                token: f.token.clone(),
                expected: steps,
                got: gt_len,
            });
        }
    }
    let index: BTreeMap<(&str, usize), usize> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| ((f.scene_token.as_str(), f.frame_index), i))
        .collect();
    let mut previous_evaluated: Option<usize> = None;
    let mut out = Vec::with_capacity(frames.len());
    for f in frames {
        if !f.gt_valid[..steps].iter().all(|&v| v) {
            out.push(PlanningOutcome {
                token: f.token.clone(),
                evaluated: false,
                l2: vec![],
                collision: vec![],
                gt_collision: vec![],
                tpc: vec![],
                tpc_released: vec![],
            });
            continue;
        }
        if f.collision_gt.steps.len() < steps {
            return Err(MetricsError::CollisionStepCount {
                token: f.token.clone(),
                expected: steps,
                got: f.collision_gt.steps.len(),
            });
        }
        let gt = &f.gt[..steps];
        let l2 = f
            .plan
            .iter()
            .zip(gt)
            .map(|(p, g)| ((p[0] - g[0]) * (p[0] - g[0]) + (p[1] - g[1]) * (p[1] - g[1])).sqrt())
            .collect();
        let boxes = &f.collision_gt.steps[..steps];
        let gt_collision = trajectory_collisions(gt, boxes);
        let plan_collision = trajectory_collisions(&f.plan, boxes);
        let collision = plan_collision
            .iter()
            .zip(&gt_collision)
            .map(|(&p, &g)| p && !g)
            .collect();
        let tpc = match f
            .frame_index
            .checked_sub(1)
            .and_then(|i| index.get(&(f.scene_token.as_str(), i)))
        {
            Some(&prev) => {
                let p = &frames[prev];
                let previous_to_current = f.lidar2global.inverse() * p.lidar2global;
                paper_distances(&f.plan, &p.plan, &previous_to_current)
            }
            None => vec![None; steps],
        };
        let tpc_released = released_distances(
            &f.plan,
            previous_evaluated.map(|i| frames[i].plan.as_slice()),
        );
        previous_evaluated = Some(out.len());
        out.push(PlanningOutcome {
            token: f.token.clone(),
            evaluated: true,
            l2,
            collision,
            gt_collision,
            tpc,
            tpc_released,
        });
    }
    Ok(out)
}

impl PlanningMetrics {
    /// Aggregates per-sample outcomes over `steps` steps.
    pub fn from_outcomes(outcomes: &[PlanningOutcome], steps: usize) -> Self {
        let evaluated: Vec<&PlanningOutcome> = outcomes.iter().filter(|o| o.evaluated).collect();
        let n = evaluated.len();
        let sum_f = |get: &dyn Fn(&PlanningOutcome, usize) -> f64| -> Vec<f64> {
            (0..steps)
                .map(|k| evaluated.iter().map(|o| get(o, k)).sum())
                .collect()
        };
        let all = vec![n; steps];
        let flag = |v: &[bool], k: usize| {
            if v.get(k).copied().unwrap_or(false) {
                1.0
            } else {
                0.0
            }
        };
        let l2 =
            HorizonSeries::from_sums(&sum_f(&|o, k| o.l2.get(k).copied().unwrap_or(0.0)), &all);
        let collision = HorizonSeries::from_sums(&sum_f(&|o, k| flag(&o.collision, k)), &all);
        let gt_collision = HorizonSeries::from_sums(&sum_f(&|o, k| flag(&o.gt_collision, k)), &all);
        let tpc_released = HorizonSeries::from_sums(
            &sum_f(&|o, k| o.tpc_released.get(k).copied().unwrap_or(0.0)),
            &all,
        );
        let tpc_sums = sum_f(&|o, k| o.tpc.get(k).copied().flatten().unwrap_or(0.0));
        let tpc_counts: Vec<usize> = (0..steps)
            .map(|k| {
                evaluated
                    .iter()
                    .filter(|o| o.tpc.get(k).copied().flatten().is_some())
                    .count()
            })
            .collect();
        let tpc = HorizonSeries::from_sums(&tpc_sums, &tpc_counts);
        Self {
            steps,
            n_samples: n,
            n_skipped: outcomes.len() - n,
            n_tpc_pairs: evaluated
                .iter()
                .filter(|o| o.tpc.iter().any(Option::is_some))
                .count(),
            l2,
            collision,
            gt_collision,
            tpc,
            tpc_released,
        }
    }

    /// The TPC series of a variant.
    pub fn tpc_series(&self, variant: TpcVariant) -> &HorizonSeries {
        match variant {
            TpcVariant::Paper => &self.tpc,
            TpcVariant::Released => &self.tpc_released,
        }
    }

    /// Whole-second horizons available (3 for 3 s models, 6 for 6 s models).
    pub fn horizons(&self) -> usize {
        self.steps / STEPS_PER_SECOND
    }

    /// Markdown header for the given horizons: L2 (m), Col. (%), TPC (m) groups, each over
    /// `horizons_s` (plus "Avg" when `with_avg`), as the paper's Tables 1–2.
    pub fn markdown_header(label: &str, horizons_s: &[usize], with_avg: bool) -> String {
        let mut cols = vec![label.to_string()];
        for group in ["L2 (m)", "Col. (%)", "TPC (m)"] {
            for h in horizons_s {
                cols.push(format!("{group} {h}s"));
            }
            if with_avg {
                cols.push(format!("{group} Avg"));
            }
        }
        let sep = vec!["---"; cols.len()];
        format!("| {} |\n|{}|", cols.join(" | "), sep.join("|"))
    }

    /// One markdown row matching [`PlanningMetrics::markdown_header`]: values with 2 decimals,
    /// collision rates in %, "–" where a value is undefined.
    pub fn markdown_row(
        &self,
        label: &str,
        protocol: Protocol,
        tpc: TpcVariant,
        horizons_s: &[usize],
        with_avg: bool,
    ) -> String {
        let mut cells = vec![label.to_string()];
        for (series, scale) in [
            (&self.l2, 1.0),
            (&self.collision, 100.0),
            (self.tpc_series(tpc), 1.0),
        ] {
            for &h in horizons_s {
                cells.push(fmt_cell(series.value(protocol, h), scale));
            }
            if with_avg {
                cells.push(fmt_cell(series.avg(protocol), scale));
            }
        }
        format!("| {} |", cells.join(" | "))
    }

    /// The paper's Table 1 row (1 s, 2 s, 3 s, Avg for L2, Col., TPC).
    pub fn table1_row(&self, label: &str, protocol: Protocol, tpc: TpcVariant) -> String {
        self.markdown_row(label, protocol, tpc, &AVG_HORIZONS_S, true)
    }

    /// The paper's long-horizon row (4 s, 5 s, 6 s, no Avg) for 6 s models.
    pub fn long_horizon_row(&self, label: &str, protocol: Protocol, tpc: TpcVariant) -> String {
        self.markdown_row(label, protocol, tpc, &[4, 5, 6], false)
    }
}

fn fmt_cell(v: Option<f64>, scale: f64) -> String {
    v.map(|x| format!("{:.2}", x * scale))
        .unwrap_or_else(|| "–".to_string())
}

impl fmt::Display for PlanningMetrics {
    /// A table with every horizon and "Avg", one row per protocol and TPC variant.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let horizons: Vec<usize> = (1..=self.horizons()).collect();
        writeln!(
            f,
            "{}",
            Self::markdown_header("protocol / TPC", &horizons, true)
        )?;
        for protocol in Protocol::ALL {
            for variant in [TpcVariant::Paper, TpcVariant::Released] {
                let label = format!("{} / {}", protocol.name(), variant.name());
                writeln!(
                    f,
                    "{}",
                    self.markdown_row(&label, protocol, variant, &horizons, true)
                )?;
            }
        }
        write!(
            f,
            "\n{} samples evaluated, {} skipped (incomplete GT), {} TPC pairs",
            self.n_samples, self.n_skipped, self.n_tpc_pairs
        )
    }
}

/// Evaluates `frames` (in scene/timestamp order) over `steps` steps.
///
/// # Errors
/// As [`planning_outcomes`].
pub fn evaluate_planning(
    frames: &[PlanningFrame],
    steps: usize,
) -> Result<PlanningMetrics, MetricsError> {
    Ok(PlanningMetrics::from_outcomes(
        &planning_outcomes(frames, steps)?,
        steps,
    ))
}

/// Builds the planning frames of assembled samples (in scene/timestamp order) and their predicted
/// plans (cumulative positions, lidar frame): GT from `Sample::ego_future`, collision GT from the
/// samples' future keyframes ([`collision_gt_from_samples`]).
///
/// # Errors
/// [`MetricsError::PlanCount`] when the numbers of samples and plans differ.
pub fn planning_frames(
    samples: &[Sample],
    plans: &[Vec<[f64; 2]>],
    steps: usize,
) -> Result<Vec<PlanningFrame>, MetricsError> {
    if samples.len() != plans.len() {
        return Err(MetricsError::PlanCount {
            samples: samples.len(),
            plans: plans.len(),
        });
    }
    let collision = collision_gt_from_samples(samples, steps);
    Ok(samples
        .iter()
        .zip(plans)
        .zip(collision)
        .map(|((s, plan), collision_gt)| {
            let mut acc = [0.0f64; 2];
            let gt = s
                .ego_future
                .offsets
                .iter()
                .map(|o| {
                    acc[0] += f64::from(o[0]);
                    acc[1] += f64::from(o[1]);
                    acc
                })
                .collect();
            PlanningFrame {
                token: s.token.clone(),
                scene_token: s.scene_token.clone(),
                frame_index: s.frame_index,
                lidar2global: s.lidar2global(),
                plan: plan.clone(),
                gt,
                gt_valid: s.ego_future.mask.clone(),
                collision_gt,
            }
        })
        .collect())
}

/// [`planning_frames`] followed by [`evaluate_planning`].
///
/// # Errors
/// As [`planning_frames`] and [`planning_outcomes`].
pub fn evaluate_planning_samples(
    samples: &[Sample],
    plans: &[Vec<[f64; 2]>],
    steps: usize,
) -> Result<PlanningMetrics, MetricsError> {
    evaluate_planning(&planning_frames(samples, plans, steps)?, steps)
}

#[cfg(test)]
mod tests {
    use glam::{DQuat, DVec3};

    use super::*;
    use crate::collision::BevBox;

    const STEPS: usize = 6;

    /// A scene of `n` frames driving straight (+y in the lidar frame) at `speed` m per frame.
    fn straight_scene(scene: &str, n: usize, speed: f64) -> Vec<PlanningFrame> {
        (0..n)
            .map(|i| {
                let gt: Vec<[f64; 2]> = (1..=STEPS).map(|k| [0.0, speed * k as f64]).collect();
                let valid: Vec<bool> = (1..=STEPS).map(|k| i + k < n).collect();
                PlanningFrame {
                    token: format!("{scene}-{i}"),
                    scene_token: scene.to_string(),
                    frame_index: i,
                    // Lidar +y is global +x; the ego advances along global x.
                    lidar2global: DAffine3::from_rotation_translation(
                        DQuat::from_rotation_z(-std::f64::consts::FRAC_PI_2),
                        DVec3::new(speed * i as f64, 0.0, 0.0),
                    ),
                    plan: gt.clone(),
                    gt,
                    gt_valid: valid,
                    collision_gt: CollisionGt {
                        steps: vec![vec![]; STEPS],
                    },
                }
            })
            .collect()
    }

    #[test]
    fn offset_prediction_gives_l2_one_everywhere() {
        let mut frames = straight_scene("s", 10, 2.5);
        for f in &mut frames {
            for p in &mut f.plan {
                p[0] += 1.0;
            }
        }
        let m = evaluate_planning(&frames, STEPS).expect("valid frames");
        // 10 frames, the last 6 have incomplete 3 s GT.
        assert_eq!(m.n_samples, 4);
        assert_eq!(m.n_skipped, 6);
        for p in Protocol::ALL {
            for h in 1..=3 {
                assert!((m.l2.value(p, h).unwrap_or(f64::NAN) - 1.0).abs() < 1e-12);
            }
            assert!((m.l2.avg(p).unwrap_or(f64::NAN) - 1.0).abs() < 1e-12);
            assert_eq!(m.collision.value(p, 3), Some(0.0));
        }
        // A uniform 1 m lateral offset is consistent frame to frame: paper TPC 0 (frames 1..3 have
        // a predecessor); the released variant sees 0 except the first sample against zeros.
        assert_eq!(m.n_tpc_pairs, 3);
        assert!(m.tpc.running_mean[2].unwrap_or(f64::NAN).abs() < 1e-9);
        assert!(m.tpc_released.per_step[0].unwrap_or(0.0) > 0.0);
    }

    #[test]
    fn box_on_the_predicted_path_collides_only_at_that_step() {
        let mut frames = straight_scene("s", 10, 2.5);
        // Frame 2 plans 3 m to the right; a 1 m box sits on that plan at step 3 (y = 10) only.
        for p in &mut frames[2].plan {
            p[0] += 3.0;
        }
        frames[2].collision_gt.steps[3] = vec![BevBox {
            center: [3.0, 10.0],
            length: 1.0,
            width: 1.0,
            yaw: 0.0,
        }];
        let out = planning_outcomes(&frames, STEPS).expect("valid frames");
        assert_eq!(
            out[2].collision,
            vec![false, false, false, true, false, false]
        );
        assert!(out[2].gt_collision.iter().all(|c| !c));
        for (i, o) in out.iter().enumerate() {
            if i != 2 {
                assert!(o.collision.iter().all(|c| !c), "sample {i}");
            }
        }
        let m = PlanningMetrics::from_outcomes(&out, STEPS);
        assert_eq!(m.collision.per_step[3], Some(0.25));
        assert_eq!(m.collision.value(Protocol::AtHorizon, 2), Some(0.25));
        assert_eq!(m.collision.value(Protocol::RunningMean, 2), Some(0.0625));
        assert_eq!(m.collision.value(Protocol::AtHorizon, 1), Some(0.0));
    }

    #[test]
    fn box_hit_by_the_gt_too_is_not_a_plan_collision() {
        let mut frames = straight_scene("s", 8, 2.5);
        frames[0].collision_gt.steps[1] = vec![BevBox {
            center: [0.5, 5.0],
            length: 1.0,
            width: 1.0,
            yaw: 0.0,
        }];
        let out = planning_outcomes(&frames, STEPS).expect("valid frames");
        assert_eq!(out[0].collision, vec![false; STEPS]);
        assert!(out[0].gt_collision[1]);
        let m = PlanningMetrics::from_outcomes(&out, STEPS);
        assert_eq!(m.gt_collision.per_step[1], Some(0.5));
    }

    #[test]
    fn tpc_paper_zero_released_nonzero_under_acceleration_and_scene_reset() {
        // s(t) = 0.5 t² along the heading; keyframes 0.5 s apart; plans are the exact future.
        let s = |t: f64| 0.5 * t * t;
        let scene = |name: &str, n: usize| -> Vec<PlanningFrame> {
            (0..n)
                .map(|i| {
                    let t = 0.5 * i as f64;
                    let plan: Vec<[f64; 2]> = (1..=STEPS)
                        .map(|k| [0.0, s(t + 0.5 * k as f64) - s(t)])
                        .collect();
                    PlanningFrame {
                        token: format!("{name}-{i}"),
                        scene_token: name.to_string(),
                        frame_index: i,
                        lidar2global: DAffine3::from_rotation_translation(
                            DQuat::from_rotation_z(-std::f64::consts::FRAC_PI_2),
                            DVec3::new(s(t), 0.0, 0.0),
                        ),
                        gt: plan.clone(),
                        plan,
                        gt_valid: vec![true; STEPS],
                        collision_gt: CollisionGt {
                            steps: vec![vec![]; STEPS],
                        },
                    }
                })
                .collect()
        };
        let mut frames = scene("a", 4);
        frames.extend(scene("b", 3));
        let out = planning_outcomes(&frames, STEPS).expect("valid frames");
        // First frame of each scene: no predecessor, no paper TPC.
        assert!(out[0].tpc.iter().all(Option::is_none));
        assert!(out[4].tpc.iter().all(Option::is_none));
        for o in out.iter().filter(|o| o.tpc.iter().any(Option::is_some)) {
            for v in &o.tpc[..STEPS - 1] {
                assert!(v.unwrap_or(f64::NAN).abs() < 1e-9);
            }
            assert_eq!(o.tpc[STEPS - 1], None);
        }
        let m = PlanningMetrics::from_outcomes(&out, STEPS);
        assert_eq!(m.n_tpc_pairs, 5);
        assert!(m.tpc.running_mean_avg.unwrap_or(f64::NAN).abs() < 1e-9);
        assert_eq!(m.tpc.at_horizon[2], None);
        // Released: frame a-1 vs a-0 at step 0: s(1.0) − s(0.5) vs s(0.5) − s(0) → 0.375 − 0.125.
        assert!((out[1].tpc_released[0] - 0.25).abs() < 1e-12);
        // Scene b's first frame is compared with scene a's last frame (no reset).
        let expected: f64 = (frames[4].plan[0][1] - frames[3].plan[0][1]).abs();
        assert!((out[4].tpc_released[0] - expected).abs() < 1e-12);
        assert!(m.tpc_released.running_mean_avg.unwrap_or(0.0) > 0.1);
    }

    #[test]
    fn released_previous_skips_unevaluated_samples() {
        let mut frames = straight_scene("s", 10, 2.5);
        // Frame 1's GT is incomplete: frame 2 must be compared with frame 0.
        frames[1].gt_valid[5] = false;
        frames[0].plan[0] = [0.0, 2.0];
        let out = planning_outcomes(&frames, STEPS).expect("valid frames");
        assert!(!out[1].evaluated);
        assert!((out[2].tpc_released[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_lengths_are_errors() {
        let mut frames = straight_scene("s", 8, 2.5);
        frames[3].plan.pop();
        assert!(matches!(
            evaluate_planning(&frames, STEPS),
            Err(MetricsError::PlanLength { .. })
        ));
        assert!(matches!(
            evaluate_planning(&frames, 5),
            Err(MetricsError::PlanningSteps { steps: 5 })
        ));
    }

    #[test]
    fn table_rows_follow_the_paper_layout() {
        let m = evaluate_planning(&straight_scene("s", 10, 2.5), STEPS).expect("valid frames");
        let header = PlanningMetrics::markdown_header("Method", &[1, 2, 3], true);
        assert!(header.starts_with(
            "| Method | L2 (m) 1s | L2 (m) 2s | L2 (m) 3s | L2 (m) Avg | Col. (%) 1s"
        ));
        let row = m.table1_row("MomAD", Protocol::RunningMean, TpcVariant::Paper);
        assert_eq!(
            row.matches('|').count(),
            header.lines().next().unwrap_or("").matches('|').count()
        );
        assert!(row.starts_with("| MomAD | 0.00 | 0.00 | 0.00 | 0.00 | 0.00 |"));
        // The paper TPC at 3 s under the UniAD protocol has no overlap: "–".
        let uniad = m.table1_row("x", Protocol::AtHorizon, TpcVariant::Paper);
        assert!(uniad.ends_with("| – | – |"));
    }
}
