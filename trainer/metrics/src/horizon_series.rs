//! Per-step planning metrics reduced to the per-horizon values of the two protocols the paper
//! reports.
//!
//! With `M[k]` the mean of a metric over samples at step `k` (0.5 s steps, `k = 0..T−1`):
//! - **running mean** (VAD / SparseDrive / MomAD code, the paper's unmarked rows): the value at
//!   horizon τ seconds is `mean(M[0..=2τ−1])`, so "1 s" averages the 0.5 s and 1 s steps;
//! - **at horizon** (UniAD / ST-P3, the paper's † rows): the value at τ is `M[2τ−1]`.
//!
//! "Avg" is the mean of the 1 s, 2 s and 3 s values, also for 6 s models (as the reference's 6 s
//! evaluator). Steps without any contributing sample (`None`, e.g. the last step of the paper TPC,
//! which has no overlap with the previous plan) are left out of running means; an at-horizon value
//! on such a step is `None`, and an "Avg" with a missing entry is `None`.

use serde::{Deserialize, Serialize};

/// Planning steps per second (2 Hz keyframes).
pub const STEPS_PER_SECOND: usize = 2;
/// The horizons "Avg" averages (s).
pub const AVG_HORIZONS_S: [usize; 3] = [1, 2, 3];

/// How per-step values become a per-horizon value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// VAD / SparseDrive: mean over all steps up to the horizon.
    RunningMean,
    /// UniAD / ST-P3: the value at the horizon's step.
    AtHorizon,
}

impl Protocol {
    /// Both protocols, running mean first.
    pub const ALL: [Protocol; 2] = [Protocol::RunningMean, Protocol::AtHorizon];

    /// Short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Protocol::RunningMean => "running mean (VAD/SparseDrive)",
            Protocol::AtHorizon => "at horizon (UniAD/ST-P3)",
        }
    }
}

/// One metric over the planning horizon, in both protocols.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HorizonSeries {
    /// `M[k]`, the sample mean at step `k` (`None` where no sample contributed).
    pub per_step: Vec<Option<f64>>,
    /// Number of samples contributing to each step.
    pub counts: Vec<usize>,
    /// Running-mean value at horizons 1, 2, … s (index `τ − 1`).
    pub running_mean: Vec<Option<f64>>,
    /// At-horizon value at horizons 1, 2, … s (index `τ − 1`).
    pub at_horizon: Vec<Option<f64>>,
    /// Mean of the running-mean values at 1, 2, 3 s.
    pub running_mean_avg: Option<f64>,
    /// Mean of the at-horizon values at 1, 2, 3 s.
    pub at_horizon_avg: Option<f64>,
}

impl HorizonSeries {
    /// Builds the series from per-step sums and counts (`M[k] = sums[k] / counts[k]`).
    pub fn from_sums(sums: &[f64], counts: &[usize]) -> Self {
        let per_step: Vec<Option<f64>> = sums
            .iter()
            .zip(counts)
            .map(|(&s, &c)| if c == 0 { None } else { Some(s / c as f64) })
            .collect();
        let horizons = per_step.len() / STEPS_PER_SECOND;
        let running_mean: Vec<Option<f64>> = (1..=horizons)
            .map(|h| {
                let defined: Vec<f64> = per_step[..h * STEPS_PER_SECOND]
                    .iter()
                    .flatten()
                    .copied()
                    .collect();
                if defined.is_empty() {
                    None
                } else {
                    Some(defined.iter().sum::<f64>() / defined.len() as f64)
                }
            })
            .collect();
        let at_horizon: Vec<Option<f64>> = (1..=horizons)
            .map(|h| per_step[h * STEPS_PER_SECOND - 1])
            .collect();
        let avg = |v: &[Option<f64>]| -> Option<f64> {
            let picked: Vec<Option<f64>> = AVG_HORIZONS_S
                .iter()
                .filter(|&&h| h <= v.len())
                .map(|&h| v[h - 1])
                .collect();
            if picked.is_empty() || picked.iter().any(Option::is_none) {
                None
            } else {
                Some(picked.iter().flatten().sum::<f64>() / picked.len() as f64)
            }
        };
        Self {
            running_mean_avg: avg(&running_mean),
            at_horizon_avg: avg(&at_horizon),
            per_step,
            counts: counts.to_vec(),
            running_mean,
            at_horizon,
        }
    }

    /// Number of whole-second horizons.
    pub fn horizons(&self) -> usize {
        self.running_mean.len()
    }

    /// The value at horizon `horizon_s` seconds under `protocol` (`None` past the horizon).
    pub fn value(&self, protocol: Protocol, horizon_s: usize) -> Option<f64> {
        let v = match protocol {
            Protocol::RunningMean => &self.running_mean,
            Protocol::AtHorizon => &self.at_horizon,
        };
        horizon_s
            .checked_sub(1)
            .and_then(|i| v.get(i).copied().flatten())
    }

    /// The "Avg" value under `protocol`.
    pub fn avg(&self, protocol: Protocol) -> Option<f64> {
        match protocol {
            Protocol::RunningMean => self.running_mean_avg,
            Protocol::AtHorizon => self.at_horizon_avg,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn protocols_on_a_linear_metric() {
        // M[k] = k + 1 over 6 steps.
        let sums: Vec<f64> = (1..=6).map(|k| 2.0 * k as f64).collect();
        let s = HorizonSeries::from_sums(&sums, &[2; 6]);
        assert_eq!(s.running_mean, vec![Some(1.5), Some(2.5), Some(3.5)]);
        assert_eq!(s.at_horizon, vec![Some(2.0), Some(4.0), Some(6.0)]);
        assert_eq!(s.running_mean_avg, Some(2.5));
        assert_eq!(s.at_horizon_avg, Some(4.0));
        assert_eq!(s.value(Protocol::AtHorizon, 3), Some(6.0));
        assert_eq!(s.value(Protocol::AtHorizon, 4), None);
    }

    #[test]
    fn six_second_avg_uses_the_first_three_seconds() {
        let sums: Vec<f64> = (1..=12).map(|k| k as f64).collect();
        let s = HorizonSeries::from_sums(&sums, &[1; 12]);
        assert_eq!(s.horizons(), 6);
        assert_eq!(s.running_mean_avg, Some((1.5 + 2.5 + 3.5) / 3.0));
    }

    #[test]
    fn missing_steps() {
        // The last step has no sample (paper TPC): running means skip it, at-horizon is None.
        let s = HorizonSeries::from_sums(&[1.0, 2.0, 3.0, 4.0, 5.0, 0.0], &[1, 1, 1, 1, 1, 0]);
        assert_eq!(s.per_step[5], None);
        assert_eq!(s.running_mean[2], Some(3.0));
        assert_eq!(s.at_horizon[2], None);
        assert_eq!(s.running_mean_avg, Some((1.5 + 2.5 + 3.0) / 3.0));
        assert_eq!(s.at_horizon_avg, None);
    }
}
