//! Robust instance denoising (paper §3.3, spec §4 "[SUGGESTION for (B)]"): a registered, trained
//! residual block fed Gaussian-noised instance features in training only:
//!
//! ```text
//! x̃ = x + NS·ε·𝟙_train
//! y = x̃ + dec(enc(attn(x̃)))
//! ```
//!
//! The residual carries the *noisy* features on (paper §3.3: the block learns to correct the
//! perturbation, and the perturbation reaches the planner downstream, which is what the
//! noise-level ablation varies).
//!
//! with single-head self-attention `softmax(QKᵀ/√D)·V`, an encoder `D → D/2 → D/4` and a decoder
//! `D/4 → D/2 → D` (ReLU between, the paper's 256→128→64→128→256 scaled to D). There is no
//! extra loss: the block is trained by the task losses downstream. The noise comes from a
//! ChaCha8 stream seeded per batch slot by the caller, never from Burn's global RNG, so runs are
//! reproducible and a slot's noise does not depend on its batch neighbours.
//!
//! Dimension legend: B batch, A instances, D embedding.

use burn::nn::Linear;
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::host::from_f32;
use crate::nn::xavier_linear;

/// Configuration of an [`InstanceDenoiser`].
#[derive(Config, Debug)]
pub struct InstanceDenoiserConfig {
    /// Embedding width D (a multiple of 4).
    pub embed_dims: usize,
    /// Noise scale NS (standard deviation of the training noise).
    #[config(default = 0.1)]
    pub noise_scale: f64,
}

/// The denoising block.
#[derive(Module, Debug)]
pub struct InstanceDenoiser {
    /// Attention query projection `D → D`.
    pub query: Linear,
    /// Attention key projection `D → D`.
    pub key: Linear,
    /// Attention value projection `D → D`.
    pub value: Linear,
    /// Encoder `D → D/2`.
    pub enc1: Linear,
    /// Encoder `D/2 → D/4`.
    pub enc2: Linear,
    /// Decoder `D/4 → D/2`.
    pub dec1: Linear,
    /// Decoder `D/2 → D`.
    pub dec2: Linear,
    noise_scale: f64,
}

impl InstanceDenoiserConfig {
    /// Builds the block.
    pub fn init(&self, device: &Device) -> InstanceDenoiser {
        let d = self.embed_dims;
        let lin = |i, o| xavier_linear(i, o, true, device);
        InstanceDenoiser {
            query: lin(d, d),
            key: lin(d, d),
            value: lin(d, d),
            enc1: lin(d, d / 2),
            enc2: lin(d / 2, d / 4),
            dec1: lin(d / 4, d / 2),
            dec2: lin(d / 2, d),
            noise_scale: self.noise_scale,
        }
    }
}

/// Standard normal samples from a seeded ChaCha8 stream (Box–Muller).
pub fn gaussian_noise(seed: u64, count: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count + 1);
    while out.len() < count {
        let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
        let u2: f64 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let th = std::f64::consts::TAU * u2;
        out.push((r * th.cos()) as f32);
        out.push((r * th.sin()) as f32);
    }
    out.truncate(count);
    out
}

impl InstanceDenoiser {
    /// Noise scale NS.
    pub fn noise_scale(&self) -> f64 {
        self.noise_scale
    }

    /// Denoises instance features. `noise_seeds` (one per slot) switches training noise on;
    /// `None` is evaluation (no noise). `stream` separates the det and map noise streams.
    ///
    /// # Shapes
    /// - x: `[B, A, D]` → `[B, A, D]`
    pub fn forward(&self, x: Tensor<3>, noise_seeds: Option<&[u64]>, stream: u64) -> Tensor<3> {
        let [b, a, d] = x.dims();
        let noisy = match noise_seeds {
            Some(seeds) if self.noise_scale > 0.0 => {
                let mut noise = Vec::with_capacity(b * a * d);
                for &seed in seeds.iter().take(b) {
                    noise.extend(gaussian_noise(
                        seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15),
                        a * d,
                    ));
                }
                x.clone() + from_f32(noise, [b, a, d], &x.device()) * self.noise_scale
            }
            _ => x.clone(),
        };
        let q = self.query.forward(noisy.clone());
        let k = self.key.forward(noisy.clone());
        let v = self.value.forward(noisy.clone());
        let attn = softmax(q.matmul(k.swap_dims(1, 2)) / (d as f64).sqrt(), 2).matmul(v);
        let z = relu(self.enc2.forward(relu(self.enc1.forward(attn))));
        let y = self.dec2.forward(relu(self.dec1.forward(z)));
        noisy + y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::host::to_f32;
    use burn::module::{Module, ModuleVisitor, Param};
    use burn::tensor::Distribution;

    #[test]
    fn noise_is_seeded_standard_normal() {
        let _rng = crate::rng_lock();
        let a = gaussian_noise(7, 20_000);
        assert_eq!(a, gaussian_noise(7, 20_000));
        assert_ne!(a, gaussian_noise(8, 20_000));
        let mean = a.iter().map(|v| *v as f64).sum::<f64>() / a.len() as f64;
        let var = a.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / a.len() as f64;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "mean {mean} var {var}"
        );
    }

    #[test]
    fn eval_is_deterministic_and_noise_free() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        device.seed(1);
        let den = InstanceDenoiserConfig::new(16)
            .with_noise_scale(0.5)
            .init(&device);
        let x = Tensor::<3>::random([2, 5, 16], Distribution::Normal(0.0, 1.0), &device);
        let e1 = to_f32(den.forward(x.clone(), None, 0));
        let e2 = to_f32(den.forward(x.clone(), None, 0));
        assert_eq!(e1, e2);
        // noise-free computation by hand
        let q = den.query.forward(x.clone());
        let k = den.key.forward(x.clone());
        let v = den.value.forward(x.clone());
        let attn = softmax(q.matmul(k.swap_dims(1, 2)) / 4.0, 2).matmul(v);
        let y = den.dec2.forward(relu(
            den.dec1
                .forward(relu(den.enc2.forward(relu(den.enc1.forward(attn))))),
        ));
        let expect = to_f32(x.clone() + y);
        for (a, b) in e1.iter().zip(&expect) {
            assert!((a - b).abs() < 1e-6);
        }
        // training noise changes the output, reproducibly per seed
        let t1 = to_f32(den.forward(x.clone(), Some(&[3, 4]), 0));
        let t2 = to_f32(den.forward(x.clone(), Some(&[3, 4]), 0));
        assert_eq!(t1, t2);
        assert!(t1.iter().zip(&e1).any(|(a, b)| (a - b).abs() > 1e-4));
        // a slot's noise does not depend on its neighbour
        let t3 = to_f32(den.forward(x, Some(&[3, 99]), 0));
        assert_eq!(t1[..5 * 16], t3[..5 * 16]);
    }

    #[test]
    fn training_noise_passes_through_the_residual() {
        let _rng = crate::rng_lock();
        let device = Device::flex();
        device.seed(3);
        let mut den = InstanceDenoiserConfig::new(16)
            .with_noise_scale(0.3)
            .init(&device);
        // With the correction branch silenced the block is the identity on its (noisy) input.
        den.dec2.weight = Param::from_tensor(Tensor::zeros([8, 16], &device));
        den.dec2.bias = Some(Param::from_tensor(Tensor::zeros([16], &device)));
        let x = Tensor::<3>::random([2, 5, 16], Distribution::Normal(0.0, 1.0), &device);
        let xs = to_f32(x.clone());
        let y = to_f32(den.forward(x.clone(), Some(&[3, 4]), 0));
        let mut noise = gaussian_noise(3, 5 * 16);
        noise.extend(gaussian_noise(4, 5 * 16));
        for ((y, x), e) in y.iter().zip(&xs).zip(&noise) {
            assert!((y - (x + 0.3 * e)).abs() < 1e-5, "{y} vs {x} + 0.3·{e}");
        }
        assert_eq!(to_f32(den.forward(x, None, 0)), xs);
    }

    #[test]
    fn every_parameter_gets_a_gradient() {
        let _rng = crate::rng_lock();
        let device = Device::flex().autodiff();
        device.seed(2);
        let den = InstanceDenoiserConfig::new(16).init(&device);
        let x = Tensor::<3>::random([2, 5, 16], Distribution::Normal(0.0, 1.0), &device);
        let loss = den.forward(x, Some(&[1, 2]), 1).powi_scalar(2).mean();
        let grads = loss.backward();
        struct Check<'a> {
            grads: &'a burn::tensor::Gradients,
            count: usize,
        }
        impl ModuleVisitor for Check<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                let g = p
                    .val()
                    .grad(self.grads)
                    .expect("every denoiser parameter is in the graph");
                let norm: f32 = g.abs().sum().into_scalar();
                assert!(
                    norm > 0.0,
                    "zero gradient for a parameter of shape {:?}",
                    p.lazy_shape()
                );
                self.count += 1;
            }
        }
        let mut check = Check {
            grads: &grads,
            count: 0,
        };
        den.visit(&mut check);
        assert_eq!(check.count, 14);
    }
}
