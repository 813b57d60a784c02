//! The 2-D sine positional embedding of the mode queries (DAB-DETR's `pos2posemb2d`, spec §1.6
//! step 4), on the host.
//!
//! For a point `(x, y)` in metres and `F = D/2` frequencies `ω_i = 10000^(2⌊i/2⌋/F)`, each
//! coordinate `c` gives `F` values, `sin(2π c / ω_i)` at even `i` and `cos(2π c / ω_i)` at odd
//! `i`; the embedding is `[y-part, x-part]`.

/// Temperature of the frequencies.
pub const SINE_TEMPERATURE: f64 = 10_000.0;

/// Embeds every point into `dims` values (row-major `[N, dims]`).
///
/// # Panics
/// If `dims` is odd (the model validates `embed_dims` to be a multiple of 8).
pub fn sine_embedding(points: &[[f32; 2]], dims: usize) -> Vec<f32> {
    assert!(
        dims.is_multiple_of(2),
        "sine embedding width {dims} must be even"
    );
    let f = dims / 2;
    let freq: Vec<f64> = (0..f)
        .map(|i| SINE_TEMPERATURE.powf(2.0 * (i / 2) as f64 / f as f64))
        .collect();
    let scale = 2.0 * std::f64::consts::PI;
    let mut out = Vec::with_capacity(points.len() * dims);
    for p in points {
        for c in [p[1] as f64, p[0] as f64] {
            for (i, w) in freq.iter().enumerate() {
                let a = scale * c / w;
                out.push(if i % 2 == 0 { a.sin() } else { a.cos() } as f32);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_and_values() {
        let e = sine_embedding(&[[0.25, 0.5]], 8);
        // F = 4: ω = [1, 1, 100, 100]; y-part first
        let y = 0.5f64 * 2.0 * std::f64::consts::PI;
        let x = 0.25f64 * 2.0 * std::f64::consts::PI;
        let expect = [
            y.sin(),
            y.cos(),
            (y / 100.0).sin(),
            (y / 100.0).cos(),
            x.sin(),
            x.cos(),
            (x / 100.0).sin(),
            (x / 100.0).cos(),
        ];
        for (g, e) in e.iter().zip(expect) {
            assert!((*g as f64 - e).abs() < 1e-6, "{g} vs {e}");
        }
        // distinct points get distinct embeddings; the origin is [0, 1, 0, 1, …]
        let z = sine_embedding(&[[0.0, 0.0]], 8);
        assert_eq!(z, vec![0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0]);
    }
}
