//! The input-blind reference planner: for each driving command, the mean GT ego trajectory of the
//! training split. It sees neither images nor the ego status, only the command, so a learned
//! planner that does not beat it has learned nothing beyond the command's average path.

use momad_dataloader::classes::Command;
use momad_dataloader::sample::Sample;
use serde::{Deserialize, Serialize};

/// Mean cumulative GT ego positions per driving command (lidar frame, 0.5 s steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandMean {
    /// `[command][step]` mean position (m). A (command, step) no sample reached falls back to
    /// the mean over all commands at that step, then to the origin.
    pub means: Vec<Vec<[f64; 2]>>,
    /// `[command][step]` number of samples averaged.
    pub counts: Vec<Vec<usize>>,
}

impl CommandMean {
    /// Fits the means on `samples` over `steps` steps, with `command_of` picking each sample's
    /// command index (the 3 s or the 6 s command, as the planner). Step `k` of a sample counts only
    /// while its GT is valid at every step `0..=k` (a cumulative position past an invalid step is
    /// not a position); commands outside `0..Command::COUNT` are ignored.
    pub fn fit(samples: &[Sample], steps: usize, command_of: impl Fn(&Sample) -> usize) -> Self {
        let mut sums = vec![vec![[0.0f64; 2]; steps]; Command::COUNT];
        let mut counts = vec![vec![0usize; steps]; Command::COUNT];
        for s in samples {
            let c = command_of(s);
            if c >= Command::COUNT {
                continue;
            }
            let mut acc = [0.0f64; 2];
            let valid = s.ego_future.valid_prefix().min(s.ego_future.offsets.len());
            for (k, o) in s.ego_future.offsets[..valid].iter().take(steps).enumerate() {
                acc[0] += f64::from(o[0]);
                acc[1] += f64::from(o[1]);
                sums[c][k][0] += acc[0];
                sums[c][k][1] += acc[1];
                counts[c][k] += 1;
            }
        }
        let means = (0..Command::COUNT)
            .map(|c| {
                (0..steps)
                    .map(|k| {
                        let (sum, n) = if counts[c][k] > 0 {
                            (sums[c][k], counts[c][k])
                        } else {
                            (0..Command::COUNT).fold(([0.0; 2], 0), |(s, n), d| {
                                (
                                    [s[0] + sums[d][k][0], s[1] + sums[d][k][1]],
                                    n + counts[d][k],
                                )
                            })
                        };
                        if n == 0 {
                            [0.0; 2]
                        } else {
                            [sum[0] / n as f64, sum[1] / n as f64]
                        }
                    })
                    .collect()
            })
            .collect();
        Self { means, counts }
    }

    /// The plan for a command index (the straight command's for an unknown index).
    pub fn plan(&self, command: usize) -> Vec<[f64; 2]> {
        self.means
            .get(command)
            .or_else(|| self.means.get(Command::Straight.index()))
            .cloned()
            .unwrap_or_default()
    }

    /// The plans of `samples` (one per sample, by `command_of`).
    pub fn plans(
        &self,
        samples: &[Sample],
        command_of: impl Fn(&Sample) -> usize,
    ) -> Vec<Vec<[f64; 2]>> {
        samples.iter().map(|s| self.plan(command_of(s))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_samples::sample;

    #[test]
    fn means_per_command_over_valid_prefixes() {
        let mut a = sample("s", 0, &[[0.0, 1.0], [0.0, 1.0]], Command::Straight, 2.0);
        let b = sample("s", 1, &[[0.0, 3.0], [0.0, 3.0]], Command::Straight, 6.0);
        let l = sample("s", 2, &[[-1.0, 1.0], [-1.0, 1.0]], Command::Left, 2.0);
        // The second step of `a` is invalid: only `b` reaches step 1 for straight.
        a.ego_future.mask[1] = false;
        let m = CommandMean::fit(&[a, b, l], 2, |s| s.command.index());
        let straight = m.plan(Command::Straight.index());
        assert_eq!(straight, vec![[0.0, 2.0], [0.0, 6.0]]);
        assert_eq!(m.counts[Command::Straight.index()], vec![2, 1]);
        assert_eq!(
            m.plan(Command::Left.index()),
            vec![[-1.0, 1.0], [-2.0, 2.0]]
        );
        // No right-turn sample: the mean over all commands (3 samples at step 0, 2 at step 1).
        let right = m.plan(Command::Right.index());
        assert!((right[0][0] + 1.0 / 3.0).abs() < 1e-12 && (right[0][1] - 5.0 / 3.0).abs() < 1e-12);
        assert_eq!(right[1], [-1.0, 4.0]);
    }

    #[test]
    fn plans_follow_the_chosen_command_and_empty_fit_is_the_origin() {
        let mut s = sample("s", 0, &[[0.0, 2.0]], Command::Straight, 4.0);
        s.command_6s = Command::Right;
        let m = CommandMean::fit(std::slice::from_ref(&s), 1, |s| s.command_6s.index());
        assert_eq!(m.counts[Command::Right.index()], vec![1]);
        assert_eq!(m.counts[Command::Straight.index()], vec![0]);
        assert_eq!(
            m.plans(&[s], |s| s.command_6s.index()),
            vec![vec![[0.0, 2.0]]]
        );
        let empty = CommandMean::fit(&[], 3, |s| s.command.index());
        assert_eq!(empty.plan(0), vec![[0.0; 2]; 3]);
    }
}
