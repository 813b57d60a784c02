//! Deterministic k-means (k-means++ seeding from a seeded ChaCha8 stream, then Lloyd iterations)
//! for the anchor files.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Settings of one k-means run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KMeansConfig {
    /// Clusters K.
    pub k: usize,
    /// Largest number of Lloyd iterations.
    pub max_iterations: usize,
    /// Seed of the k-means++ initialisation.
    pub seed: u64,
}

fn sq_dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).powi(2))
        .sum()
}

/// Clusters `points` (row-major `[N, dims]`) into `k` centres (row-major `[k, dims]`).
///
/// Returns `None` when there are no points. With fewer than `k` points every point becomes a
/// centre and the remaining centres repeat the points in order. An emptied cluster is re-seeded
/// with the point farthest from its centre. The result depends only on the inputs and the seed.
pub fn kmeans(points: &[f32], dims: usize, config: KMeansConfig) -> Option<Vec<f32>> {
    if dims == 0 || points.len() < dims || config.k == 0 {
        return None;
    }
    let n = points.len() / dims;
    let k = config.k;
    let pt = |i: usize| &points[i * dims..(i + 1) * dims];
    if n <= k {
        return Some((0..k).flat_map(|c| pt(c % n).to_vec()).collect());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut centres: Vec<f32> = Vec::with_capacity(k * dims);
    centres.extend_from_slice(pt(rng.random_range(0..n)));
    let mut nearest: Vec<f64> = (0..n).map(|i| sq_dist(pt(i), &centres[..dims])).collect();
    for c in 1..k {
        let total: f64 = nearest.iter().sum();
        let chosen = if total > 0.0 {
            let mut r = rng.random::<f64>() * total;
            let mut pick = n - 1;
            for (i, d) in nearest.iter().enumerate() {
                if r < *d {
                    pick = i;
                    break;
                }
                r -= d;
            }
            pick
        } else {
            c % n
        };
        centres.extend_from_slice(pt(chosen));
        let new = &centres[c * dims..(c + 1) * dims];
        for (i, d) in nearest.iter_mut().enumerate() {
            *d = d.min(sq_dist(pt(i), new));
        }
    }
    let mut assign = vec![usize::MAX; n];
    for _ in 0..config.max_iterations {
        let mut changed = false;
        let mut dist = vec![0.0f64; n];
        for i in 0..n {
            let (best, bd) = (0..k)
                .map(|c| (c, sq_dist(pt(i), &centres[c * dims..(c + 1) * dims])))
                .fold((0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
            dist[i] = bd;
            if assign[i] != best {
                assign[i] = best;
                changed = true;
            }
        }
        let mut sums = vec![0.0f64; k * dims];
        let mut counts = vec![0usize; k];
        for i in 0..n {
            counts[assign[i]] += 1;
            for (s, v) in sums[assign[i] * dims..(assign[i] + 1) * dims]
                .iter_mut()
                .zip(pt(i))
            {
                *s += *v as f64;
            }
        }
        for c in 0..k {
            if counts[c] == 0 {
                let far = (0..n).fold(0, |b, i| if dist[i] > dist[b] { i } else { b });
                centres[c * dims..(c + 1) * dims].copy_from_slice(pt(far));
                dist[far] = 0.0;
                changed = true;
            } else {
                for d in 0..dims {
                    centres[c * dims + d] = (sums[c * dims + d] / counts[c] as f64) as f32;
                }
            }
        }
        if !changed {
            break;
        }
    }
    Some(centres)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_separated_clusters_deterministically() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let truth = [[0.0f32, 0.0], [10.0, 10.0], [-10.0, 5.0]];
        let mut pts = Vec::new();
        for _ in 0..200 {
            for t in truth {
                pts.push(t[0] + rng.random_range(-1.0..1.0));
                pts.push(t[1] + rng.random_range(-1.0..1.0));
            }
        }
        let cfg = KMeansConfig {
            k: 3,
            max_iterations: 50,
            seed: 7,
        };
        let c = kmeans(&pts, 2, cfg).unwrap();
        assert_eq!(c, kmeans(&pts, 2, cfg).unwrap());
        for t in truth {
            let best = (0..3)
                .map(|i| sq_dist(&c[i * 2..i * 2 + 2], &t))
                .fold(f64::INFINITY, f64::min);
            assert!(best < 0.1, "no centre near {t:?}: {c:?}");
        }
    }

    #[test]
    fn few_points_and_no_points() {
        let cfg = KMeansConfig {
            k: 4,
            max_iterations: 10,
            seed: 0,
        };
        assert_eq!(
            kmeans(&[1.0, 2.0, 3.0, 4.0], 2, cfg).unwrap(),
            vec![1.0, 2.0, 3.0, 4.0, 1.0, 2.0, 3.0, 4.0]
        );
        assert!(kmeans(&[], 2, cfg).is_none());
    }
}
