//! Small building blocks shared by the heads.

pub mod asymmetric_ffn;
pub mod linear_relu_ln;

pub use asymmetric_ffn::{AsymmetricFfn, AsymmetricFfnConfig};
pub use linear_relu_ln::{LinearReluLn, LinearReluLnConfig, xavier_linear};
