//! Ports of the few numpy routines the nuScenes devkit's detection evaluation relies on, with
//! numpy's exact semantics (edge cases, duplicate sample points, summation order), so that the
//! Rust metrics agree with the devkit to the last bits wherever the arithmetic allows.

/// `np.interp(x, xp, fp, left, right)` for one query point.
///
/// `xp` must be non-decreasing (numpy does not check this either). Semantics copied from numpy's
/// `arr_interp` (`numpy/core/src/multiarray/compiled_base.c`):
/// - `x < xp[0]` gives `left`, `x > xp[last]` gives `right`;
/// - otherwise `j` is the last index with `xp[j] ≤ x`; `x == xp[j]` (or `j` the last index) gives
///   `fp[j]`, so with duplicate `xp` values the *last* duplicate's `fp` wins;
/// - in between, `slope · (x − xp[j]) + fp[j]` with `slope = (fp[j+1] − fp[j]) / (xp[j+1] − xp[j])`,
///   falling back to the right end point when that is NaN.
///
/// A NaN `x` gives NaN. Empty `xp` gives NaN (numpy raises).
pub fn interp_one(x: f64, xp: &[f64], fp: &[f64], left: f64, right: f64) -> f64 {
    let n = xp.len().min(fp.len());
    if n == 0 || x.is_nan() {
        return f64::NAN;
    }
    if x < xp[0] {
        return left;
    }
    if x > xp[n - 1] {
        return right;
    }
    // Last index with xp[j] <= x (x >= xp[0] here, so j exists).
    let j = xp[..n].partition_point(|&v| v <= x) - 1;
    if j == n - 1 || xp[j] == x {
        return fp[j];
    }
    let slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
    let mut y = slope * (x - xp[j]) + fp[j];
    if y.is_nan() {
        y = slope * (x - xp[j + 1]) + fp[j + 1];
        if y.is_nan() && fp[j] == fp[j + 1] {
            y = fp[j];
        }
    }
    y
}

/// `np.interp(x, xp, fp, left, right)` over many query points. `left`/`right` default in numpy
/// to `fp[0]` / `fp[-1]`; pass them explicitly.
pub fn interp(x: &[f64], xp: &[f64], fp: &[f64], left: f64, right: f64) -> Vec<f64> {
    x.iter()
        .map(|&v| interp_one(v, xp, fp, left, right))
        .collect()
}

/// `np.linspace(start, stop, num)` (endpoint included): `i · step + start`, the last value set to
/// `stop` exactly.
pub fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    match num {
        0 => Vec::new(),
        1 => vec![start],
        _ => {
            let div = (num - 1) as f64;
            let step = (stop - start) / div;
            let mut v: Vec<f64> = if step == 0.0 {
                (0..num)
                    .map(|i| (i as f64) / div * (stop - start) + start)
                    .collect()
            } else {
                (0..num).map(|i| (i as f64) * step + start).collect()
            };
            v[num - 1] = stop;
            v
        }
    }
}

/// numpy's pairwise summation of a contiguous `f64` array (`pairwise_sum_DOUBLE`): sequential
/// below 8 elements, 8 interleaved accumulators up to 128, recursive halving above.
pub fn pairwise_sum(a: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &v in a {
            res += v;
        }
        res
    } else if n <= BLOCK {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - (n % 8) {
            for (k, acc) in r.iter_mut().enumerate() {
                *acc += a[i + k];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        while i < n {
            res += a[i];
            i += 1;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

/// `np.mean` of a 1-D array (pairwise sum divided by the count); NaN for an empty array.
pub fn mean(a: &[f64]) -> f64 {
    if a.is_empty() {
        return f64::NAN;
    }
    pairwise_sum(a) / a.len() as f64
}

/// `np.nanmean`: NaNs replaced by 0 for the (pairwise) sum and left out of the count; NaN when
/// every value is NaN.
pub fn nanmean(a: &[f64]) -> f64 {
    let replaced: Vec<f64> = a
        .iter()
        .map(|&v| if v.is_nan() { 0.0 } else { v })
        .collect();
    let count = a.iter().filter(|v| !v.is_nan()).count();
    if count == 0 {
        return f64::NAN;
    }
    pairwise_sum(&replaced) / count as f64
}

/// The devkit's `cummean` (`nuscenes/eval/common/utils.py`): the NaN-aware cumulative mean, all
/// ones when every value is NaN, 0 at positions before the first non-NaN value.
pub fn cummean(x: &[f64]) -> Vec<f64> {
    if x.iter().all(|v| v.is_nan()) {
        return vec![1.0; x.len()];
    }
    let mut sum = 0.0;
    let mut count = 0usize;
    x.iter()
        .map(|&v| {
            if !v.is_nan() {
                sum += v;
                count += 1;
            }
            if count == 0 { 0.0 } else { sum / count as f64 }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interp_edges_and_duplicates() {
        let xp = [0.0, 0.5, 0.5, 1.0];
        let fp = [1.0, 0.8, 0.6, 0.2];
        // Below the range: left; above: right.
        assert_eq!(interp_one(-0.1, &xp, &fp, 9.0, 7.0), 9.0);
        assert_eq!(interp_one(1.1, &xp, &fp, 9.0, 7.0), 7.0);
        // Exactly on a duplicate: the last duplicate's value.
        assert_eq!(interp_one(0.5, &xp, &fp, 9.0, 7.0), 0.6);
        // Exactly on the last point: its value, not `right`.
        assert_eq!(interp_one(1.0, &xp, &fp, 9.0, 7.0), 0.2);
        // Between the duplicate and the end: from the last duplicate.
        assert!((interp_one(0.75, &xp, &fp, 9.0, 7.0) - 0.4).abs() < 1e-15);
        assert!((interp_one(0.25, &xp, &fp, 9.0, 7.0) - 0.9).abs() < 1e-15);
        // A single sample point.
        assert_eq!(interp_one(0.3, &[0.3], &[5.0], 1.0, 2.0), 5.0);
        assert_eq!(interp_one(0.4, &[0.3], &[5.0], 1.0, 2.0), 2.0);
    }

    #[test]
    fn linspace_matches_numpy_values() {
        let v = linspace(0.0, 1.0, 101);
        assert_eq!(v.len(), 101);
        assert_eq!(v[0], 0.0);
        assert_eq!(v[100], 1.0);
        // np.linspace(0, 1, 101)[7] == 7 * 0.01 == 0.07 (0.07000000000000001 in numpy).
        assert_eq!(v[7], 7.0 * 0.01);
    }

    #[test]
    fn pairwise_sum_order() {
        // 10 values: 8 accumulators then a sequential tail.
        let a: Vec<f64> = (0..10).map(|i| 0.1 * i as f64).collect();
        let r: Vec<f64> = a[..8].to_vec();
        let expected =
            ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7])) + a[8] + a[9];
        assert_eq!(pairwise_sum(&a), expected);
        let big: Vec<f64> = (0..300).map(|i| 1.0 / (i as f64 + 1.0)).collect();
        let plain: f64 = big.iter().sum();
        assert!((pairwise_sum(&big) - plain).abs() < 1e-12);
    }

    #[test]
    fn cummean_nan_rules() {
        let nan = f64::NAN;
        assert_eq!(cummean(&[nan, nan]), vec![1.0, 1.0]);
        assert_eq!(cummean(&[nan, 2.0, nan, 4.0]), vec![0.0, 2.0, 2.0, 3.0]);
        assert!(nanmean(&[nan, nan]).is_nan());
        assert_eq!(nanmean(&[nan, 1.0, 3.0]), 2.0);
    }
}
