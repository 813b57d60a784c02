//! Elementary functions with the same bits on every CPU.
//!
//! `f64::sin` and its kin call the platform libm, and glibc picks an implementation at run time
//! from the CPU's features (its FMA/AVX2 variants on x86-64), so the last bit of `sin(x)` depends on
//! the machine. The synthetic world promises byte-identical files for a seed, and its traffic
//! simulation turns a last-bit difference into a different scene, so the generator and the sample
//! assembly call the pure-Rust [`libm`] port through this trait instead (glam is built with its
//! `libm` feature for the same reason). `sqrt`, `rem_euclid` and the arithmetic operators are
//! correctly rounded IEEE operations and need no wrapper.
//!
//! The test `tests/data.rs::synth_is_byte_identical_without_fma` generates a world with glibc's
//! FMA and AVX2 paths switched off and compares it with the default.

/// Portable (`p`-prefixed) versions of the `std` float methods the data code uses.
pub trait PortableMath: Sized {
    /// Sine (radians), as `f64::sin`.
    fn psin(self) -> Self;
    /// Cosine (radians), as `f64::cos`.
    fn pcos(self) -> Self;
    /// `(sin, cos)`, as `f64::sin_cos`.
    fn psin_cos(self) -> (Self, Self);
    /// Tangent (radians), as `f64::tan`.
    fn ptan(self) -> Self;
    /// Arctangent in radians, as `f64::atan`.
    fn patan(self) -> Self;
    /// Four-quadrant arctangent of `self / x`, as `f64::atan2`.
    fn patan2(self, x: Self) -> Self;
    /// `e^self`, as `f64::exp`.
    fn pexp(self) -> Self;
}

/// Implements [`PortableMath`] for a float type with the named `libm` functions.
macro_rules! portable_math {
    ($t:ty: $sin:ident, $cos:ident, $sincos:ident, $tan:ident, $atan:ident, $atan2:ident, $exp:ident) => {
        impl PortableMath for $t {
            fn psin(self) -> $t {
                libm::$sin(self)
            }
            fn pcos(self) -> $t {
                libm::$cos(self)
            }
            fn psin_cos(self) -> ($t, $t) {
                libm::$sincos(self)
            }
            fn ptan(self) -> $t {
                libm::$tan(self)
            }
            fn patan(self) -> $t {
                libm::$atan(self)
            }
            fn patan2(self, x: $t) -> $t {
                libm::$atan2(self, x)
            }
            fn pexp(self) -> $t {
                libm::$exp(self)
            }
        }
    };
}

portable_math!(f64: sin, cos, sincos, tan, atan, atan2, exp);
portable_math!(f32: sinf, cosf, sincosf, tanf, atanf, atan2f, expf);

#[cfg(test)]
mod tests {
    use super::PortableMath;

    #[test]
    fn agrees_with_std_to_an_ulp_or_two() {
        let mut x = 0.1234_f64;
        for _ in 0..10_000 {
            x = (x * 1.618_033 + 0.37).rem_euclid(20.0) - 10.0;
            let close = |a: f64, b: f64| (a - b).abs() <= 4.0 * f64::EPSILON * b.abs().max(1.0);
            assert!(close(x.psin(), x.sin()), "sin {x}");
            assert!(close(x.pcos(), x.cos()), "cos {x}");
            assert_eq!(x.psin_cos(), (x.psin(), x.pcos()), "sincos {x}");
            assert!(close(x.patan(), x.atan()), "atan {x}");
            assert!(close(x.patan2(0.7), x.atan2(0.7)), "atan2 {x}");
            assert!(close(x.pexp(), x.exp()), "exp {x}");
            let xf = x as f32;
            assert!((xf.pexp() - xf.exp()).abs() <= 4.0 * f32::EPSILON * xf.exp().max(1.0));
        }
        assert!((1.0_f64.ptan() - 1.0_f64.tan()).abs() < 1e-15);
    }
}
