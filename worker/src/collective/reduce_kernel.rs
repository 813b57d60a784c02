//! The summation kernel of the all-reduce: `out[i] = (in_0[i] + in_1[i] + … + in_{N-1}[i]) * scale`,
//! always added in rank order, so the bits of the result depend only on the inputs.

use std::mem::MaybeUninit;

/// Floats per block in the N > 2 path: 4 KiB of accumulator, which stays in L1 while the
/// inputs stream through.
const BLOCK: usize = 1024;

/// Outputs of at least this many floats (4 MiB) are written with non-temporal stores on x86-64:
/// a chunk that large does not stay in cache for its readers anyway, and bypassing the cache
/// saves the read-for-ownership of every output line (a quarter of the kernel's memory traffic).
pub const STREAMING_MIN_FLOATS: usize = 1 << 20;

/// Writes `(inputs[0][i] + inputs[1][i] + … ) * scale` into `out[i]`, adding left to right.
///
/// # Shapes
/// `inputs`: N ≥ 1 slices, each `out.len()` long.
///
/// # Panics
/// If `inputs` is empty or a slice length differs from `out.len()` (callers check lengths
/// against the job's chunk layout first).
pub fn reduce_into(out: &mut [MaybeUninit<f32>], inputs: &[&[f32]], scale: f32) {
    assert!(!inputs.is_empty(), "reduce_into needs at least one input");
    for input in inputs {
        assert_eq!(
            input.len(),
            out.len(),
            "reduce_into input length differs from output"
        );
    }
    let streaming = out.len() >= STREAMING_MIN_FLOATS;
    let mut acc = [0.0f32; BLOCK];
    let mut start = 0;
    while start < out.len() {
        let end = (start + BLOCK).min(out.len());
        let acc = &mut acc[..end - start];
        match inputs {
            [a] => acc.copy_from_slice(&a[start..end]),
            [a, b, rest @ ..] => {
                for ((s, &x), &y) in acc.iter_mut().zip(&a[start..end]).zip(&b[start..end]) {
                    *s = x + y;
                }
                for input in rest {
                    for (s, &x) in acc.iter_mut().zip(&input[start..end]) {
                        *s += x;
                    }
                }
            }
            [] => {}
        }
        store_scaled(&mut out[start..end], acc, scale, streaming);
        start = end;
    }
    if streaming {
        store_fence();
    }
}

/// [`reduce_into`] for an initialised output.
///
/// # Panics
/// As [`reduce_into`].
pub fn reduce_into_slice(out: &mut [f32], inputs: &[&[f32]], scale: f32) {
    // SAFETY: `MaybeUninit<f32>` has the layout of `f32`, and `reduce_into` only writes
    // initialised `f32` values, so `out` stays a valid `[f32]`.
    let out = unsafe { &mut *(std::ptr::from_mut::<[f32]>(out) as *mut [MaybeUninit<f32>]) };
    reduce_into(out, inputs, scale);
}

/// `out[i] = acc[i] * scale`, with non-temporal stores when `streaming` (x86-64 only).
#[inline]
fn store_scaled(out: &mut [MaybeUninit<f32>], acc: &[f32], scale: f32, streaming: bool) {
    #[cfg(target_arch = "x86_64")]
    if streaming {
        stream_scaled(out, acc, scale);
        return;
    }
    let _ = streaming;
    for (o, &s) in out.iter_mut().zip(acc) {
        o.write(s * scale);
    }
}

/// Non-temporal `out[i] = acc[i] * scale` (SSE, part of the x86-64 baseline).
#[cfg(target_arch = "x86_64")]
fn stream_scaled(out: &mut [MaybeUninit<f32>], acc: &[f32], scale: f32) {
    use std::arch::x86_64::{_mm_loadu_ps, _mm_mul_ps, _mm_set1_ps, _mm_stream_ps};
    let n = out.len().min(acc.len());
    // Plain stores up to the first 16-byte boundary, then aligned streaming stores.
    let misalignment = (out.as_ptr() as usize) % 16;
    let head = if misalignment == 0 {
        0
    } else {
        ((16 - misalignment) / 4).min(n)
    };
    for i in 0..head {
        out[i].write(acc[i] * scale);
    }
    let body = head + (n - head) / 4 * 4;
    // SAFETY: `i + 4 <= body <= n` keeps every load and store in bounds; `out.as_mut_ptr() + head`
    // is 16-byte aligned (f32 slices are 4-byte aligned, so `head` floats reach the boundary) and
    // `i - head` is a multiple of 4, so every `_mm_stream_ps` target is 16-byte aligned; SSE is
    // always available on x86-64.
    unsafe {
        let factor = _mm_set1_ps(scale);
        let dst = out.as_mut_ptr().cast::<f32>();
        let mut i = head;
        while i < body {
            let v = _mm_loadu_ps(acc.as_ptr().add(i));
            _mm_stream_ps(dst.add(i), _mm_mul_ps(v, factor));
            i += 4;
        }
    }
    for i in body..n {
        out[i].write(acc[i] * scale);
    }
}

/// Orders the non-temporal stores before the stores that publish the result.
#[inline]
fn store_fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: `sfence` has no preconditions; SSE is part of the x86-64 baseline.
    unsafe {
        std::arch::x86_64::_mm_sfence();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(inputs: &[Vec<f32>], scale: f32) -> Vec<f32> {
        let n = inputs[0].len();
        let views: Vec<&[f32]> = inputs.iter().map(Vec::as_slice).collect();
        let mut out = vec![MaybeUninit::uninit(); n];
        reduce_into(&mut out, &views, scale);
        // SAFETY: reduce_into wrote every element.
        out.into_iter()
            .map(|v| unsafe { v.assume_init() })
            .collect()
    }

    fn rank_order(inputs: &[Vec<f32>], i: usize, scale: f32) -> f32 {
        let mut acc = inputs[0][i];
        for input in &inputs[1..] {
            acc += input[i];
        }
        acc * scale
    }

    fn pseudo_random(seed: u64, n: usize) -> Vec<f32> {
        let mut state = seed;
        (0..n)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let mantissa = ((state >> 40) as f32) / (1u64 << 24) as f32 - 0.5;
                let exponent = ((state >> 8) % 20) as i32 - 10;
                mantissa * 2f32.powi(exponent)
            })
            .collect()
    }

    #[test]
    fn matches_the_rank_order_sum_bit_for_bit() {
        for world in 1..=5 {
            for n in [1, 7, 1023, 1024, 1025, 3000] {
                let inputs: Vec<Vec<f32>> = (0..world)
                    .map(|r| pseudo_random(r as u64 * 31 + n as u64, n))
                    .collect();
                let scale = 1.0 / 3.0;
                let got = run(&inputs, scale);
                for (i, g) in got.iter().enumerate() {
                    assert_eq!(
                        g.to_bits(),
                        rank_order(&inputs, i, scale).to_bits(),
                        "world={world} n={n} i={i}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_streaming_path_matches_the_rank_order_sum_at_any_alignment() {
        let n = STREAMING_MIN_FLOATS + 37;
        for world in [1, 2, 3] {
            let inputs: Vec<Vec<f32>> = (0..world)
                .map(|r| pseudo_random(r as u64 + 99, n + 3))
                .collect();
            for shift in 0..3 {
                let views: Vec<&[f32]> = inputs.iter().map(|v| &v[shift..shift + n]).collect();
                let mut out = vec![MaybeUninit::uninit(); n + 3];
                reduce_into(&mut out[shift..shift + n], &views, 0.5);
                for (i, o) in out[shift..shift + n].iter().enumerate() {
                    // SAFETY: reduce_into wrote every element of this range.
                    let got = unsafe { o.assume_init() };
                    let mut acc = views[0][i];
                    for v in &views[1..] {
                        acc += v[i];
                    }
                    assert_eq!(
                        got.to_bits(),
                        (acc * 0.5).to_bits(),
                        "world={world} shift={shift} i={i}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_order_of_addition_is_observable_and_kept() {
        // (1e8 + 1 + -1e8) == 0 in f32, but (1e8 + -1e8 + 1) == 1: the kernel must add in rank order.
        let inputs = vec![vec![1e8f32], vec![1.0], vec![-1e8]];
        assert_eq!(run(&inputs, 1.0), vec![0.0]);
        let inputs = vec![vec![1e8f32], vec![-1e8], vec![1.0]];
        assert_eq!(run(&inputs, 1.0), vec![1.0]);
    }

    #[test]
    fn integer_data_sums_exactly_and_scales() {
        let inputs: Vec<Vec<f32>> = (0..3)
            .map(|r| (0..50).map(|i| (i * (r + 1)) as f32).collect())
            .collect();
        let got = run(&inputs, 0.5);
        for (i, g) in got.iter().enumerate() {
            assert_eq!(*g, (i * 6) as f32 * 0.5);
        }
    }
}
