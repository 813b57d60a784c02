//! 95 % bootstrap intervals over scenes for the planning Avg values (L2, collision rate, paper
//! TPC; VAD running-mean protocol), and paired intervals of the difference between two runs on
//! the same scenes.
//!
//! Frames of a scene are correlated, so scenes are the resampling unit: each resample draws the
//! scenes with replacement, sums their per-step totals ([`ScenePlanningSums`]) and recomputes the
//! metric exactly as [`super::PlanningMetrics::from_outcomes`] does (per-step means, then
//! [`HorizonSeries`]); the interval is the 2.5–97.5 percentile range of the resampled values
//! (linear interpolation, as `numpy.percentile`). A paired interval applies the same scene draw
//! to both runs and takes the percentiles of the differences. The RNG is a fixed-seed SplitMix64,
//! so results are reproducible.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::horizon_series::{HorizonSeries, Protocol};
use super::planning::PlanningOutcome;

/// Resamples the reports use.
pub const BOOTSTRAP_RESAMPLES: usize = 1000;
/// Seed the reports use.
pub const BOOTSTRAP_SEED: u64 = 0x5eed_b007;
/// Coverage of the intervals.
pub const BOOTSTRAP_COVERAGE: f64 = 0.95;

/// Per-step planning totals of one scene's evaluated frames: what the scene contributes to the
/// planning metrics, compact enough to store in `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenePlanningSums {
    /// Scene token.
    pub scene: String,
    /// Evaluated frames (complete GT).
    pub frames: usize,
    /// Sum of the L2 per step (m).
    pub l2: Vec<f64>,
    /// Plan collisions per step.
    pub collisions: Vec<usize>,
    /// Sum of the paper TPC per step (m).
    pub tpc: Vec<f64>,
    /// Frames with a paper TPC value per step.
    pub tpc_counts: Vec<usize>,
}

/// The per-scene totals of `outcomes`, with `scenes[i]` the scene of `outcomes[i]`; scenes in
/// first-seen order, skipped frames counted nowhere.
pub fn scene_planning_sums(
    outcomes: &[PlanningOutcome],
    scenes: &[&str],
    steps: usize,
) -> Vec<ScenePlanningSums> {
    let mut out: Vec<ScenePlanningSums> = Vec::new();
    let mut index: BTreeMap<&str, usize> = BTreeMap::new();
    for (o, &scene) in outcomes.iter().zip(scenes) {
        let i = *index.entry(scene).or_insert_with(|| {
            out.push(ScenePlanningSums {
                scene: scene.to_string(),
                frames: 0,
                l2: vec![0.0; steps],
                collisions: vec![0; steps],
                tpc: vec![0.0; steps],
                tpc_counts: vec![0; steps],
            });
            out.len() - 1
        });
        if !o.evaluated {
            continue;
        }
        let s = &mut out[i];
        s.frames += 1;
        for k in 0..steps {
            s.l2[k] += o.l2.get(k).copied().unwrap_or(0.0);
            s.collisions[k] += usize::from(o.collision.get(k).copied().unwrap_or(false));
            if let Some(v) = o.tpc.get(k).copied().flatten() {
                s.tpc[k] += v;
                s.tpc_counts[k] += 1;
            }
        }
    }
    out
}

/// The three Avg values (L2 m, collision fraction, paper TPC m; VAD protocol) of a multiset of
/// scenes.
pub fn planning_avgs<'a>(
    scenes: impl IntoIterator<Item = &'a ScenePlanningSums>,
) -> [Option<f64>; 3] {
    let scenes: Vec<&ScenePlanningSums> = scenes.into_iter().collect();
    let steps = scenes.first().map_or(0, |s| s.l2.len());
    let mut n = 0usize;
    let (mut l2, mut col, mut tpc) = (vec![0.0; steps], vec![0.0; steps], vec![0.0; steps]);
    let mut tpc_n = vec![0usize; steps];
    for s in scenes {
        n += s.frames;
        for k in 0..steps {
            l2[k] += s.l2.get(k).copied().unwrap_or(0.0);
            col[k] += s.collisions.get(k).copied().unwrap_or(0) as f64;
            tpc[k] += s.tpc.get(k).copied().unwrap_or(0.0);
            tpc_n[k] += s.tpc_counts.get(k).copied().unwrap_or(0);
        }
    }
    let all = vec![n; steps];
    let p = Protocol::RunningMean;
    [
        HorizonSeries::from_sums(&l2, &all).avg(p),
        HorizonSeries::from_sums(&col, &all).avg(p),
        HorizonSeries::from_sums(&tpc, &tpc_n).avg(p),
    ]
}

/// A point estimate with its bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The value on all scenes.
    pub estimate: f64,
    /// Lower percentile bound.
    pub low: f64,
    /// Upper percentile bound.
    pub high: f64,
}

impl Interval {
    /// Whether 0 lies outside `[low, high]` (a significant difference).
    pub fn excludes_zero(&self) -> bool {
        self.low > 0.0 || self.high < 0.0
    }

    /// `estimate [low, high]` with `digits` decimals, values times `scale`.
    pub fn text(&self, scale: f64, digits: usize) -> String {
        format!(
            "{:.digits$} [{:.digits$}, {:.digits$}]",
            self.estimate * scale,
            self.low * scale,
            self.high * scale
        )
    }
}

/// Bootstrap intervals of the planning Avg values (VAD protocol, paper TPC); collision as a
/// fraction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningIntervals {
    /// Scenes resampled.
    pub scenes: usize,
    /// Resamples drawn.
    pub resamples: usize,
    /// L2 Avg (m).
    pub l2_avg: Option<Interval>,
    /// Collision Avg (fraction).
    pub collision_avg: Option<Interval>,
    /// Paper TPC Avg (m).
    pub tpc_avg: Option<Interval>,
}

/// SplitMix64: a tiny, well-mixed, seedable generator.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }
}

/// `numpy.percentile(v, 100 q)` (linear) of unsorted values; `None` when empty.
pub fn percentile(values: &[f64], q: f64) -> Option<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let last = v.len().checked_sub(1)?;
    let pos = q.clamp(0.0, 1.0) * last as f64;
    let (i, frac) = (pos.floor() as usize, pos - pos.floor());
    let hi = v[(i + 1).min(last)];
    Some(v[i] + frac * (hi - v[i]))
}

/// Draws `resamples` scene resamples of `n` scenes and returns, per statistic, the interval of
/// `stat` around `stat(all)`; resamples where a statistic is undefined are left out of it.
fn bootstrap(
    n: usize,
    resamples: usize,
    seed: u64,
    stat: impl Fn(&[usize]) -> [Option<f64>; 3],
) -> Option<[Option<Interval>; 3]> {
    if n == 0 {
        return None;
    }
    let all: Vec<usize> = (0..n).collect();
    let estimate = stat(&all);
    let mut rng = SplitMix64(seed);
    let mut draws: [Vec<f64>; 3] = Default::default();
    let mut pick = vec![0usize; n];
    for _ in 0..resamples {
        for p in pick.iter_mut() {
            *p = rng.below(n);
        }
        for (d, v) in draws.iter_mut().zip(stat(&pick)) {
            d.extend(v);
        }
    }
    let tail = (1.0 - BOOTSTRAP_COVERAGE) / 2.0;
    let mut out = [None; 3];
    for ((o, e), d) in out.iter_mut().zip(estimate).zip(&draws) {
        if let (Some(estimate), Some(low), Some(high)) =
            (e, percentile(d, tail), percentile(d, 1.0 - tail))
        {
            *o = Some(Interval {
                estimate,
                low,
                high,
            });
        }
    }
    Some(out)
}

/// Bootstrap intervals over `scenes`; `None` without scenes.
pub fn bootstrap_intervals(
    scenes: &[ScenePlanningSums],
    resamples: usize,
    seed: u64,
) -> Option<PlanningIntervals> {
    let [l2_avg, collision_avg, tpc_avg] = bootstrap(scenes.len(), resamples, seed, |idx| {
        planning_avgs(idx.iter().map(|&i| &scenes[i]))
    })?;
    Some(PlanningIntervals {
        scenes: scenes.len(),
        resamples,
        l2_avg,
        collision_avg,
        tpc_avg,
    })
}

/// Paired bootstrap intervals of `b − a` over the scenes both evaluated (matched by scene
/// token), the same draw applied to both; `None` without common scenes.
pub fn paired_difference(
    a: &[ScenePlanningSums],
    b: &[ScenePlanningSums],
    resamples: usize,
    seed: u64,
) -> Option<PlanningIntervals> {
    let by_scene: BTreeMap<&str, &ScenePlanningSums> =
        b.iter().map(|s| (s.scene.as_str(), s)).collect();
    let pairs: Vec<(&ScenePlanningSums, &ScenePlanningSums)> = a
        .iter()
        .filter_map(|s| Some((s, *by_scene.get(s.scene.as_str())?)))
        .collect();
    let [l2_avg, collision_avg, tpc_avg] = bootstrap(pairs.len(), resamples, seed, |idx| {
        let va = planning_avgs(idx.iter().map(|&i| pairs[i].0));
        let vb = planning_avgs(idx.iter().map(|&i| pairs[i].1));
        std::array::from_fn(|k| va[k].zip(vb[k]).map(|(x, y)| y - x))
    })?;
    Some(PlanningIntervals {
        scenes: pairs.len(),
        resamples,
        l2_avg,
        collision_avg,
        tpc_avg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PlanningMetrics;

    const STEPS: usize = 6;

    /// Frames of `n_scenes` scenes × 5 frames; L2 varies by scene and frame, scene 0 collides.
    fn outcomes(n_scenes: usize, l2_shift: f64) -> (Vec<PlanningOutcome>, Vec<String>) {
        let mut out = Vec::new();
        let mut scenes = Vec::new();
        for s in 0..n_scenes {
            for f in 0..5 {
                let base = l2_shift + 0.3 * (s % 4) as f64 + 0.05 * f as f64;
                out.push(PlanningOutcome {
                    token: format!("{s}-{f}"),
                    evaluated: f != 4 || s % 2 == 0,
                    l2: (0..STEPS).map(|k| base * (k + 1) as f64).collect(),
                    collision: (0..STEPS).map(|k| s % 3 == 0 && k == f).collect(),
                    gt_collision: vec![false; STEPS],
                    tpc: (0..STEPS)
                        .map(|k| (f > 0 && k + 1 < STEPS).then_some(0.1 * (s % 5) as f64))
                        .collect(),
                    tpc_released: vec![0.0; STEPS],
                });
                scenes.push(format!("scene-{s}"));
            }
        }
        (out, scenes)
    }

    fn sums(n_scenes: usize, l2_shift: f64) -> (Vec<ScenePlanningSums>, PlanningMetrics) {
        let (o, scenes) = outcomes(n_scenes, l2_shift);
        let refs: Vec<&str> = scenes.iter().map(String::as_str).collect();
        (
            scene_planning_sums(&o, &refs, STEPS),
            PlanningMetrics::from_outcomes(&o, STEPS),
        )
    }

    fn width(i: Option<Interval>) -> f64 {
        i.map(|i| i.high - i.low).unwrap_or(f64::NAN)
    }

    #[test]
    fn scene_sums_reproduce_the_planning_metrics() {
        let (s, m) = sums(7, 0.2);
        assert_eq!(s.len(), 7);
        assert_eq!(s.iter().map(|s| s.frames).sum::<usize>(), m.n_samples);
        let [l2, col, tpc] = planning_avgs(&s);
        let p = Protocol::RunningMean;
        let close = |a: Option<f64>, b: Option<f64>| {
            (a.unwrap_or(f64::NAN) - b.unwrap_or(f64::NAN)).abs() < 1e-12
        };
        assert!(close(l2, m.l2.avg(p)));
        assert!(close(col, m.collision.avg(p)));
        assert!(close(tpc, m.tpc.avg(p)));
    }

    #[test]
    fn interval_contains_the_estimate_and_shrinks_with_more_scenes() {
        let (few, m) = sums(8, 0.2);
        let i = bootstrap_intervals(&few, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).expect("scenes");
        let l2 = i.l2_avg.expect("defined");
        assert_eq!(Some(l2.estimate), planning_avgs(&few)[0]);
        assert!((l2.estimate - m.l2.avg(Protocol::RunningMean).unwrap_or(0.0)).abs() < 1e-12);
        for v in [i.l2_avg, i.collision_avg, i.tpc_avg].into_iter().flatten() {
            assert!(v.low <= v.estimate && v.estimate <= v.high, "{v:?}");
            assert!(
                v.high > v.low,
                "scenes differ, so the interval has a width: {v:?}"
            );
        }
        let (many, _) = sums(64, 0.2);
        let j = bootstrap_intervals(&many, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).expect("scenes");
        assert!(width(j.l2_avg) < 0.6 * width(i.l2_avg), "{j:?} vs {i:?}");
        assert!(width(j.tpc_avg) < 0.6 * width(i.tpc_avg));
        // Fixed seed: the same interval again.
        assert_eq!(
            bootstrap_intervals(&few, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED),
            Some(i)
        );
        assert_eq!(bootstrap_intervals(&[], 10, 1), None);
    }

    #[test]
    fn paired_difference_sees_a_small_shift_that_unpaired_intervals_overlap() {
        let (a, _) = sums(12, 0.2);
        let (b, _) = sums(12, 0.25);
        let d = paired_difference(&a, &b, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).expect("common");
        let l2 = d.l2_avg.expect("defined");
        // Every L2 step grows by 0.05 (k + 1): Avg grows by 0.05 · mean(1.5, 2.5, 3.5) = 0.125.
        assert!((l2.estimate - 0.125).abs() < 1e-9, "{l2:?}");
        assert!(l2.excludes_zero());
        // Same frames, same collisions and TPC: a zero difference.
        let col = d.collision_avg.expect("defined");
        assert_eq!((col.low, col.estimate, col.high), (0.0, 0.0, 0.0));
        assert!(!col.excludes_zero());
        // The unpaired intervals of the two runs overlap.
        let ia = bootstrap_intervals(&a, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).expect("a");
        let ib = bootstrap_intervals(&b, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED).expect("b");
        let (ia, ib) = (ia.l2_avg.expect("a"), ib.l2_avg.expect("b"));
        assert!(ib.low < ia.high, "{ia:?} {ib:?}");
        // Only common scenes are paired.
        let d = paired_difference(&a[..5], &b, 100, 1).expect("common");
        assert_eq!(d.scenes, 5);
        assert_eq!(paired_difference(&a[..0], &b, 100, 1), None);
    }

    #[test]
    fn percentile_interpolates_like_numpy() {
        assert_eq!(percentile(&[3.0, 1.0, 2.0, 4.0], 0.5), Some(2.5));
        let p = percentile(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.025).unwrap_or(f64::NAN);
        assert!((p - 1.1).abs() < 1e-12, "{p}");
        assert_eq!(percentile(&[7.0], 0.975), Some(7.0));
        assert_eq!(percentile(&[], 0.5), None);
    }
}
