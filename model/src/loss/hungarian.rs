//! Minimum-cost bipartite assignment (what `scipy.optimize.linear_sum_assignment` gives the
//! reference), using the `pathfinding` crate's Kuhn–Munkres on integer weights.
//!
//! Costs are clamped to ±1e8 (NaN becomes 1e8, as the reference), shifted to be non-negative and
//! scaled to integers with the largest power-of-two scale that keeps every partial sum far from
//! `i64` overflow; ties therefore resolve within ~1e-9 of the range. Rectangular matrices are
//! transposed so that rows ≤ columns.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

/// Largest magnitude a cost is clamped to.
pub const COST_CLAMP: f64 = 1e8;

/// Assigns every row to a distinct column (or every column to a distinct row when there are more
/// rows) with minimal total cost. `cost` is row-major `[rows, cols]`. Returns `(row, col)` pairs
/// sorted by row.
pub fn assign_min_cost(cost: &[f64], rows: usize, cols: usize) -> Vec<(usize, usize)> {
    debug_assert_eq!(cost.len(), rows * cols);
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    let clean = |c: f64| {
        if c.is_nan() {
            COST_CLAMP
        } else {
            c.clamp(-COST_CLAMP, COST_CLAMP)
        }
    };
    let (min, max) = cost
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &c| {
            let c = clean(c);
            (lo.min(c), hi.max(c))
        });
    let range = (max - min).max(1e-300);
    let n = rows.min(cols) as f64 + 1.0;
    // keep n · range · scale below 2^60
    let scale = (2f64.powi(60) / (n * range)).log2().floor().min(60.0);
    let scale = 2f64.powf(scale);
    let transposed = rows > cols;
    let (r, c) = if transposed {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let mut data = Vec::with_capacity(r * c);
    for i in 0..r {
        for j in 0..c {
            let v = if transposed {
                cost[j * cols + i]
            } else {
                cost[i * cols + j]
            };
            data.push(((clean(v) - min) * scale).round() as i64);
        }
    }
    let weights = match Matrix::from_vec(r, c, data) {
        Ok(m) => m,
        Err(e) => unreachable!("matrix data has rows·cols elements: {e:?}"),
    };
    let (_, assignment) = kuhn_munkres_min(&weights);
    let mut pairs: Vec<(usize, usize)> = assignment
        .into_iter()
        .enumerate()
        .map(|(i, j)| if transposed { (j, i) } else { (i, j) })
        .collect();
    pairs.sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Minimum total cost over every injective assignment of the smaller side into the larger.
    fn brute_force(cost: &[f64], rows: usize, cols: usize) -> f64 {
        let transposed = rows > cols;
        let (r, c) = if transposed {
            (cols, rows)
        } else {
            (rows, cols)
        };
        let at = |i: usize, j: usize| {
            if transposed {
                cost[j * cols + i]
            } else {
                cost[i * cols + j]
            }
        };
        // enumerate all r-permutations of 0..c as mixed-radix counters
        let mut best = f64::INFINITY;
        let mut stack: Vec<(usize, Vec<usize>, f64)> = vec![(0, Vec::new(), 0.0)];
        while let Some((i, used, acc)) = stack.pop() {
            if i == r {
                best = best.min(acc);
                continue;
            }
            for j in (0..c).filter(|j| !used.contains(j)) {
                let mut next = used.clone();
                next.push(j);
                stack.push((i + 1, next, acc + at(i, j)));
            }
        }
        best
    }

    #[test]
    fn optimal_against_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for case in 0..300 {
            let rows = rng.random_range(1..=5);
            let cols = rng.random_range(1..=6);
            let cost: Vec<f64> = (0..rows * cols)
                .map(|_| match case % 3 {
                    0 => rng.random_range(-5.0..5.0),
                    1 => rng.random_range(0..4) as f64, // many ties
                    _ => rng.random_range(0.0..1.0) * 1e3 - 1.0,
                })
                .collect();
            let pairs = assign_min_cost(&cost, rows, cols);
            assert_eq!(pairs.len(), rows.min(cols));
            let mut seen_r = vec![false; rows];
            let mut seen_c = vec![false; cols];
            for &(r, c) in &pairs {
                assert!(!seen_r[r] && !seen_c[c], "not a matching");
                seen_r[r] = true;
                seen_c[c] = true;
            }
            let total: f64 = pairs.iter().map(|&(r, c)| cost[r * cols + c]).sum();
            let best = brute_force(&cost, rows, cols);
            assert!(
                (total - best).abs() < 1e-6 * best.abs().max(1.0),
                "case {case}: {total} vs optimum {best}"
            );
        }
    }

    #[test]
    fn nan_costs_are_avoided() {
        let cost = [f64::NAN, 1.0, 2.0, f64::NAN];
        assert_eq!(assign_min_cost(&cost, 2, 2), vec![(0, 1), (1, 0)]);
        assert!(assign_min_cost(&[], 0, 3).is_empty());
    }
}
