//! Diagnostics of a multi-mode planner beyond the planning table:
//! - **oracle selection**: the L2 of the best candidate of the frame's command (the mode with the
//!   smallest mean L2 to the GT over the horizon) against the L2 of the reported plan — the gap is
//!   what a perfect mode selector would gain; both use the planning metrics' L2 and skip rule
//!   ([`super::planning`]: only frames with complete GT over the horizon);
//! - **mode histogram**: how often each (command, mode) candidate was selected, over all frames,
//!   with the number of distinct modes and the entropy (bits) per command — a planner that always
//!   picks one mode has entropy 0;
//! - **speed R²**: the predicted ego forward speed against the GT one
//!   (`ego_status[EGO_STATUS_FORWARD_SPEED]`, ego frame x forward, `docs/frames.md`),
//!   `1 − SS_res / SS_tot` over all frames.
//!
//! The plans come as [`PlanChoice`]s, a view of what the model predicted, so this crate does not
//! depend on the model.

use momad_dataloader::classes::Command;
use momad_dataloader::sample::{EGO_STATUS_FORWARD_SPEED, Sample};
use serde::{Deserialize, Serialize};

use super::horizon_series::HorizonSeries;

/// What the diagnostics read of one frame's plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanChoice<'a> {
    /// Driving command the plan was selected for (`Command::index`).
    pub command: usize,
    /// All candidates (commands × modes, command-major), cumulative positions.
    pub candidates: &'a [Vec<[f32; 2]>],
    /// Index of the reported candidate.
    pub selected_mode: usize,
    /// The reported plan (cumulative positions).
    pub trajectory: &'a [[f32; 2]],
    /// Predicted ego forward speed (m/s), when the model predicts the ego status.
    pub forward_speed: Option<f32>,
}

/// The plan diagnostics of one evaluation split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanDiagnostics {
    /// Frames in the L2 series (complete GT over the horizon, candidates long enough).
    pub n_l2_frames: usize,
    /// L2 of the reported plan (m).
    pub selected_l2: HorizonSeries,
    /// L2 of the oracle candidate of the frame's command (m).
    pub oracle_l2: HorizonSeries,
    /// Modes per command (candidates / commands).
    pub modes: usize,
    /// `[command][mode]` number of frames whose reported candidate it was.
    pub mode_histogram: Vec<Vec<usize>>,
    /// Distinct modes selected per command.
    pub distinct_modes: Vec<usize>,
    /// Entropy (bits) of the selected modes per command; `None` for a command never selected.
    pub mode_entropy_bits: Vec<Option<f64>>,
    /// R² of the predicted forward speed; `None` without frames or when the GT speed is constant.
    pub speed_r2: Option<f64>,
    /// Frames in the R².
    pub n_speed_frames: usize,
}

/// Per-step L2 between two trajectories over their common length.
pub fn step_l2(a: &[[f64; 2]], b: &[[f64; 2]]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(p, g)| ((p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)).sqrt())
        .collect()
}

fn to_f64(t: &[[f32; 2]]) -> Vec<[f64; 2]> {
    t.iter()
        .map(|q| [f64::from(q[0]), f64::from(q[1])])
        .collect()
}

/// Modes per command of `plan` (0 when the candidates do not split evenly into commands).
pub fn modes_per_command(plan: &PlanChoice<'_>) -> usize {
    let n = plan.candidates.len();
    if n.is_multiple_of(Command::COUNT) {
        n / Command::COUNT
    } else {
        0
    }
}

/// Index (into `plan.candidates`) of the candidate of `plan.command` with the smallest mean L2 to
/// `gt` over the first `steps` steps; `None` without such a candidate of `steps` steps.
pub fn oracle_candidate(plan: &PlanChoice<'_>, gt: &[[f64; 2]], steps: usize) -> Option<usize> {
    let modes = modes_per_command(plan);
    let first = plan.command.checked_mul(modes)?;
    (first..first + modes)
        .filter_map(|i| {
            let c = plan.candidates.get(i)?;
            if c.len() < steps || gt.len() < steps {
                return None;
            }
            let l2: f64 = step_l2(&to_f64(&c[..steps]), &gt[..steps]).iter().sum();
            Some((i, l2))
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

/// `[command][mode]` counts of the reported candidates (`selected_mode`, command-major), with
/// `modes` modes per command; out-of-range selections are not counted.
pub fn mode_histogram(plans: &[PlanChoice<'_>], modes: usize) -> Vec<Vec<usize>> {
    let mut h = vec![vec![0usize; modes]; Command::COUNT];
    if modes == 0 {
        return h;
    }
    for p in plans {
        let (c, m) = (p.selected_mode / modes, p.selected_mode % modes);
        if c < Command::COUNT && p.selected_mode < p.candidates.len() {
            h[c][m] += 1;
        }
    }
    h
}

/// Shannon entropy (bits) of a histogram; `None` when it is empty.
pub fn entropy_bits(counts: &[usize]) -> Option<f64> {
    let n: usize = counts.iter().sum();
    if n == 0 {
        return None;
    }
    Some(
        counts
            .iter()
            .filter(|&&c| c > 0)
            .map(|&c| {
                let p = c as f64 / n as f64;
                p * (1.0 / p).log2()
            })
            .sum(),
    )
}

/// Coefficient of determination `1 − SS_res / SS_tot` of `pred` against `truth`; `None` for no
/// pairs or a constant truth (`SS_tot = 0`).
pub fn r_squared(pred: &[f64], truth: &[f64]) -> Option<f64> {
    let n = pred.len().min(truth.len());
    if n == 0 {
        return None;
    }
    let mean = truth[..n].iter().sum::<f64>() / n as f64;
    let ss_tot: f64 = truth[..n].iter().map(|t| (t - mean).powi(2)).sum();
    let ss_res: f64 = pred[..n]
        .iter()
        .zip(&truth[..n])
        .map(|(p, t)| (t - p).powi(2))
        .sum();
    (ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot)
}

impl PlanDiagnostics {
    /// The diagnostics of `plans` for `samples` (same order) over `steps` steps.
    pub fn compute(samples: &[Sample], plans: &[PlanChoice<'_>], steps: usize) -> Self {
        let mut selected_sums = vec![0.0; steps];
        let mut oracle_sums = vec![0.0; steps];
        let mut n_l2 = 0usize;
        let (mut pred_speed, mut gt_speed) = (Vec::new(), Vec::new());
        for (s, p) in samples.iter().zip(plans) {
            if let Some(v) = p.forward_speed
                && v.is_finite()
            {
                pred_speed.push(f64::from(v));
                gt_speed.push(f64::from(s.ego_status[EGO_STATUS_FORWARD_SPEED]));
            }
            let complete = s.ego_future.mask.len() >= steps
                && s.ego_future.mask[..steps].iter().all(|&v| v)
                && s.ego_future.offsets.len() >= steps;
            if !complete || p.trajectory.len() < steps {
                continue;
            }
            let gt = to_f64(&s.ego_future.positions()[..steps]);
            let Some(best) = oracle_candidate(p, &gt, steps) else {
                continue;
            };
            let selected = step_l2(&to_f64(&p.trajectory[..steps]), &gt);
            let oracle = step_l2(&to_f64(&p.candidates[best][..steps]), &gt);
            for k in 0..steps {
                selected_sums[k] += selected[k];
                oracle_sums[k] += oracle[k];
            }
            n_l2 += 1;
        }
        let counts = vec![n_l2; steps];
        let modes = plans
            .iter()
            .map(|p| modes_per_command(p))
            .max()
            .unwrap_or(0);
        let mode_histogram = mode_histogram(plans, modes);
        Self {
            n_l2_frames: n_l2,
            selected_l2: HorizonSeries::from_sums(&selected_sums, &counts),
            oracle_l2: HorizonSeries::from_sums(&oracle_sums, &counts),
            modes,
            distinct_modes: mode_histogram
                .iter()
                .map(|h| h.iter().filter(|&&c| c > 0).count())
                .collect(),
            mode_entropy_bits: mode_histogram.iter().map(|h| entropy_bits(h)).collect(),
            mode_histogram,
            speed_r2: r_squared(&pred_speed, &gt_speed),
            n_speed_frames: pred_speed.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Protocol;
    use crate::test_samples::sample;

    /// An owned plan for the tests; [`Plan::view`] is the [`PlanChoice`].
    struct Plan {
        command: usize,
        candidates: Vec<Vec<[f32; 2]>>,
        selected: usize,
        speed: f32,
    }

    impl Plan {
        fn view(&self) -> PlanChoice<'_> {
            PlanChoice {
                command: self.command,
                candidates: &self.candidates,
                selected_mode: self.selected,
                trajectory: &self.candidates[self.selected],
                forward_speed: Some(self.speed),
            }
        }
    }

    fn views(plans: &[Plan]) -> Vec<PlanChoice<'_>> {
        plans.iter().map(Plan::view).collect()
    }

    /// A plan with 2 modes per command: mode 0 goes straight `d` per step, mode 1 `d` per step
    /// to the right of it; `selected` indexes the candidates.
    fn plan(command: usize, selected: usize, speed: f32) -> Plan {
        let line = |dx: f32, dy: f32| -> Vec<[f32; 2]> {
            (1..=2).map(|k| [dx * k as f32, dy * k as f32]).collect()
        };
        let candidates: Vec<Vec<[f32; 2]>> = (0..Command::COUNT)
            .flat_map(|_| [line(0.0, 1.0), line(1.0, 1.0)])
            .collect();
        Plan {
            command,
            candidates,
            selected,
            speed,
        }
    }

    #[test]
    fn oracle_is_the_best_mode_of_the_frames_command() {
        let straight = Command::Straight.index();
        // GT goes straight; the planner picked the right-drifting mode of the straight command.
        let s = sample("s", 0, &[[0.0, 1.0], [0.0, 1.0]], Command::Straight, 2.0);
        let p = plan(straight, 2 * straight + 1, 2.0);
        assert_eq!(
            oracle_candidate(&p.view(), &[[0.0, 1.0], [0.0, 2.0]], 2),
            Some(2 * straight)
        );
        let d = PlanDiagnostics::compute(&[s], &[p.view()], 2);
        assert_eq!(d.n_l2_frames, 1);
        // Selected L2 per step 1, 2 → running mean at 1 s 1.5; the oracle is exact.
        assert_eq!(d.selected_l2.value(Protocol::RunningMean, 1), Some(1.5));
        assert_eq!(d.oracle_l2.value(Protocol::RunningMean, 1), Some(0.0));
    }

    #[test]
    fn incomplete_gt_is_left_out_of_l2_but_counted_in_the_histogram() {
        let mut s = sample("s", 0, &[[0.0, 1.0], [0.0, 1.0]], Command::Straight, 2.0);
        s.ego_future.mask[1] = false;
        let p = plan(2, 5, 2.0);
        let d = PlanDiagnostics::compute(&[s], &[p.view()], 2);
        assert_eq!(d.n_l2_frames, 0);
        assert_eq!(d.oracle_l2.avg(Protocol::RunningMean), None);
        assert_eq!(d.mode_histogram[2], vec![0, 1]);
    }

    #[test]
    fn histogram_counts_distinct_modes_and_entropy() {
        let plans = [
            plan(0, 0, 0.0),
            plan(0, 1, 0.0),
            plan(0, 1, 0.0),
            plan(2, 4, 0.0),
        ];
        let refs = views(&plans);
        let h = mode_histogram(&refs, 2);
        assert_eq!(h, vec![vec![1, 2], vec![0, 0], vec![1, 0]]);
        assert_eq!(entropy_bits(&[1, 1]), Some(1.0));
        let zero = entropy_bits(&[3, 0]).unwrap_or(f64::NAN);
        assert!(zero == 0.0 && zero.is_sign_positive(), "{zero}");
        assert_eq!(entropy_bits(&[0, 0]), None);
        let samples: Vec<Sample> = (0..4)
            .map(|i| sample("s", i, &[[0.0, 1.0], [0.0, 1.0]], Command::Straight, 1.0))
            .collect();
        let d = PlanDiagnostics::compute(&samples, &refs, 2);
        assert_eq!(d.modes, 2);
        assert_eq!(d.distinct_modes, vec![2, 0, 1]);
        let e = d.mode_entropy_bits[0].unwrap_or(f64::NAN);
        let expected =
            -(1.0f64 / 3.0) * (1.0f64 / 3.0).log2() - (2.0 / 3.0) * (2.0f64 / 3.0).log2();
        assert!((e - expected).abs() < 1e-12, "{e}");
        assert_eq!(d.mode_entropy_bits[1], None);
    }

    #[test]
    fn r_squared_is_one_for_a_perfect_prediction_and_at_most_zero_for_a_constant() {
        let truth = [1.0, 2.0, 4.0, 7.0];
        assert_eq!(r_squared(&truth, &truth), Some(1.0));
        let mean = truth.iter().sum::<f64>() / 4.0;
        assert!(r_squared(&[mean; 4], &truth).unwrap_or(f64::NAN).abs() < 1e-12);
        assert!(r_squared(&[0.0; 4], &truth).unwrap_or(f64::NAN) < 0.0);
        assert_eq!(r_squared(&[1.0, 2.0], &[3.0, 3.0]), None);
        assert_eq!(r_squared(&[], &[]), None);
    }

    #[test]
    fn speed_r2_reads_index_six_of_both_statuses() {
        let samples: Vec<Sample> = [1.0, 3.0, 5.0]
            .iter()
            .enumerate()
            .map(|(i, &v)| sample("s", i, &[[0.0, 1.0], [0.0, 1.0]], Command::Straight, v))
            .collect();
        let exact: Vec<Plan> = [1.0, 3.0, 5.0].iter().map(|&v| plan(2, 4, v)).collect();
        let refs = views(&exact);
        let d = PlanDiagnostics::compute(&samples, &refs, 2);
        assert_eq!(d.speed_r2, Some(1.0));
        assert_eq!(d.n_speed_frames, 3);
        let flat: Vec<Plan> = (0..3).map(|_| plan(2, 4, 3.0)).collect();
        let refs = views(&flat);
        assert_eq!(
            PlanDiagnostics::compute(&samples, &refs, 2).speed_r2,
            Some(0.0)
        );
    }
}
