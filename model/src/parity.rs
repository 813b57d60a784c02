//! Backend parity: the tiny stage-1 and stage-2 models compute the same forward outputs, loss
//! terms, gradients and 3-step AdamW trajectory on another backend as on flex, from the same
//! weights (initialised on flex and copied) and inputs. Used by `worker/tests/backend_parity.rs`
//! (LibTorch on CPU, in CI) and by `momad bench parity --device …` (GPU machines).
//!
//! # Tolerances
//! Both backends compute in f32 and differ only in the order of additions (blocked GEMM and
//! convolution kernels, reduction trees, fused vs separate ops). One reordered sum of `n` terms
//! has a relative error of order `sqrt(n)·2⁻²⁴` ≈ 3·10⁻⁶ for the longest sums here (3×3×64
//! convolution taps, 256-wide attention); each of the model's ~40 sequential layers can pass such
//! an error on, amplified by its local conditioning. Errors are taken relative to each tensor's
//! largest magnitude: forward outputs and loss terms [`FORWARD_TOL`], gradients [`GRAD_TOL`] (a
//! gradient is a longer chain of such sums, and small entries next to large ones carry the large
//! ones' absolute error). After 3 AdamW steps the parameter *updates* are compared in aggregate,
//! `‖Δθ_other − Δθ_flex‖₂ / ‖Δθ_flex‖₂` ≤ [`TRAIN_TOL`]: Adam normalises each entry's step by its
//! own gradient scale, so an entry whose gradient is rounding-sized takes a step of up to `lr` whose
//! sign is rounding on either backend (no per-entry bound can hold), but such entries are a small
//! share of the update's norm; tensors whose whole gradient is rounding residue
//! ([`ZERO_GRADIENT_FLOOR`]) are left out. Loss per step stays within [`FORWARD_TOL`]. A real
//! bug — a wrong op, a transposed kernel, a missing term — gives errors of order 1.

use burn::module::{ModuleMapper, ModuleVisitor, Param};
use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use burn::tensor::Gradients;
use serde::Serialize;

use crate::bench::{synthetic_batch, synthetic_stage_two_targets};
use crate::loss::{stage_one_loss, stage_two_loss};
use crate::{
    ModelConfig, ModelInput, MomadModel, MomadModelConfig, PerceptionConfig, PlannerConfig,
    SlotState,
};

/// Bound on forward outputs and loss terms (relative to the tensor's largest magnitude).
pub const FORWARD_TOL: f32 = 1e-3;
/// Bound on gradients (relative to the gradient's largest magnitude).
pub const GRAD_TOL: f32 = 1e-2;
/// Bound on the difference of the parameter updates after the training steps (relative to the
/// update's norm, over all compared tensors).
pub const TRAIN_TOL: f32 = 1e-2;
/// A gradient whose entries all lie below this fraction of the model's largest gradient entry is
/// the rounding residue of an exact zero (e.g. a bias in front of a normalisation, whose true
/// gradient is 0): its differences are measured against this floor instead of its own scale, and
/// in training it is left out (Adam turns such residue into ±lr steps whose sign is rounding).
pub const ZERO_GRADIENT_FLOOR: f32 = 1e-4;

/// How far another backend is from flex on one forward + loss + backward.
#[derive(Debug, Clone, Serialize)]
pub struct StageParity {
    /// 1 or 2.
    pub stage: u8,
    /// Relative difference per forward output.
    pub outputs: Vec<(String, f32)>,
    /// Relative difference per loss term.
    pub terms: Vec<(String, f32)>,
    /// Worst relative gradient difference and the parameter (visit index) it is at.
    pub worst_gradient: (f32, usize),
    /// The five largest gradient differences: (parameter visit index, relative difference, the
    /// gradient's largest magnitude on flex).
    pub worst_gradients: Vec<(usize, f32, f32)>,
    /// Parameters with a gradient on both backends.
    pub gradients_compared: usize,
    /// Parameters with a gradient on one backend only.
    pub gradient_presence_mismatch: Vec<usize>,
}

/// How far another backend is from flex after a few training steps.
#[derive(Debug, Clone, Serialize)]
pub struct TrainingParity {
    /// Loss per step on flex.
    pub flex_losses: Vec<f32>,
    /// Loss per step on the other backend.
    pub other_losses: Vec<f32>,
    /// How far the other backend's parameter updates (final − initial) are from flex's:
    /// `‖Δθ_other − Δθ_flex‖₂ / ‖Δθ_flex‖₂` over every compared tensor.
    pub update_difference: f32,
    /// The tensor whose update differs most: (parameter visit index, `‖Δ_other − Δ_flex‖₂ /
    /// ‖Δ_flex‖₂` of that tensor). Diagnostic only: a single tensor can hold entries whose
    /// gradient is rounding-sized, whose Adam step direction is then rounding too.
    pub worst_tensor: (usize, f32),
    /// Parameter tensors that changed from their initial values (on flex).
    pub changed: usize,
    /// Tensors left out of `worst_parameter` because their first gradient is below
    /// [`ZERO_GRADIENT_FLOOR`] (rounding residue of an exact zero).
    pub zero_gradient: usize,
}

impl StageParity {
    /// Every bound that does not hold, as one message each.
    pub fn violations(&self) -> Vec<String> {
        let mut v = Vec::new();
        for (name, e) in self.outputs.iter().chain(&self.terms) {
            if !(*e < FORWARD_TOL) {
                v.push(format!(
                    "stage {}: {name} differs by {e:.2e} (bound {FORWARD_TOL:.0e})",
                    self.stage
                ));
            }
        }
        let (e, i) = self.worst_gradient;
        if !(e < GRAD_TOL) {
            v.push(format!(
                "stage {}: gradient of parameter #{i} differs by {e:.2e} (bound {GRAD_TOL:.0e})",
                self.stage
            ));
        }
        if !self.gradient_presence_mismatch.is_empty() {
            v.push(format!(
                "stage {}: parameters {:?} have a gradient on one backend only",
                self.stage, self.gradient_presence_mismatch
            ));
        }
        if self.gradients_compared < 50 {
            v.push(format!(
                "stage {}: only {} parameters got gradients",
                self.stage, self.gradients_compared
            ));
        }
        v
    }

    /// One line: the worst figure of each kind.
    pub fn summary(&self) -> String {
        let worst = |xs: &[(String, f32)]| xs.iter().map(|(_, e)| *e).fold(0.0f32, f32::max);
        let top: Vec<String> = self
            .worst_gradients
            .iter()
            .map(|(i, e, m)| format!("#{i} {e:.1e} (max |g| {m:.1e})"))
            .collect();
        format!(
            "stage {}: outputs {:.1e}, loss terms {:.1e}, gradients {:.1e} over {} parameters \
             (worst: {})",
            self.stage,
            worst(&self.outputs),
            worst(&self.terms),
            self.worst_gradient.0,
            self.gradients_compared,
            top.join(", ")
        )
    }
}

impl TrainingParity {
    /// Every bound that does not hold.
    pub fn violations(&self) -> Vec<String> {
        let mut v = Vec::new();
        for (step, (x, y)) in self.flex_losses.iter().zip(&self.other_losses).enumerate() {
            let e = (x - y).abs() / x.abs().max(1e-3);
            if !(e < FORWARD_TOL) {
                v.push(format!(
                    "training: loss of step {step} is {x} on flex, {y} on the other backend"
                ));
            }
        }
        if !(self.update_difference < TRAIN_TOL) {
            v.push(format!(
                "training: parameter updates differ by {:.2e} of their norm (bound {TRAIN_TOL:.0e})",
                self.update_difference
            ));
        }
        if self.changed < 50 {
            v.push(format!("training moved only {} tensors", self.changed));
        }
        v
    }

    /// One line.
    pub fn summary(&self) -> String {
        format!(
            "{} training steps: losses {:?} on flex, {:?} on the other; updates differ by {:.1e} \
             of their norm (most in tensor #{}: {:.1e}; {} zero-gradient tensors left out)",
            self.flex_losses.len(),
            self.flex_losses,
            self.other_losses,
            self.update_difference,
            self.worst_tensor.0,
            self.worst_tensor.1,
            self.zero_gradient
        )
    }
}

/// The tiny model shrunk further (32 × 88 input, fewer anchors, one planner layer): the model
/// the parity comparisons and the model's own unit tests run.
pub(crate) fn small() -> (ModelConfig, PlannerConfig) {
    let mut m = ModelConfig {
        image_height: 32,
        image_width: 88,
        ..ModelConfig::default()
    };
    m.det.num_anchors = 24;
    m.det.num_temporal = 8;
    m.map.num_anchors = 8;
    m.map.num_temporal = 3;
    let p = PlannerConfig {
        num_det_context: 6,
        num_map_context: 4,
        queue_length: 3,
        num_layers: 1,
        ffn_dims: 64,
        ..PlannerConfig::default()
    };
    (m, p)
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("f32 data")
}

/// Every float parameter (and running statistic) in visit order.
fn values<M: Module>(m: &M) -> Vec<Vec<f32>> {
    struct V(Vec<Vec<f32>>);
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0.push(host(p.val()));
        }
    }
    let mut v = V(Vec::new());
    m.visit(&mut v);
    v.0
}

/// `m` with its values replaced, in visit order, by `values` (on `m`'s own devices).
fn with_values<M: Module>(m: M, values: &[Vec<f32>]) -> M {
    struct Load<'a>(&'a [Vec<f32>], usize);
    impl ModuleMapper for Load<'_> {
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let v = self.0[self.1].clone();
            self.1 += 1;
            p.map(move |t| {
                let (shape, device, grad) = (t.shape(), t.device(), t.is_require_grad());
                let fresh = Tensor::<D>::from_data(TensorData::new(v, shape), &device);
                if grad { fresh.require_grad() } else { fresh }
            })
        }
    }
    let mut load = Load(values, 0);
    let m = m.map(&mut load);
    assert_eq!(load.1, values.len(), "parameter count differs");
    m
}

/// Gradient of every float parameter in visit order (`None` where it has none).
fn gradients<M: Module>(m: &M, grads: &Gradients) -> Vec<Option<Vec<f32>>> {
    struct G<'a>(&'a Gradients, Vec<Option<Vec<f32>>>);
    impl ModuleVisitor for G<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.1.push(p.val().grad(self.0).map(host));
        }
    }
    let mut g = G(grads, Vec::new());
    m.visit(&mut g);
    g.1
}

fn moved(input: &ModelInput, device: &Device) -> ModelInput {
    let mut copy = input.clone();
    copy.images = Tensor::from_data(input.images.clone().into_data(), device);
    copy.projection = Tensor::from_data(input.projection.clone().into_data(), device);
    copy
}

fn max_abs(a: &[f32]) -> f32 {
    a.iter().fold(0.0f32, |m, x| m.max(x.abs()))
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "lengths differ");
    let d = a
        .iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    if d.is_finite() { d } else { f32::INFINITY }
}

/// The largest gradient entry over all parameters.
fn global_max(grads: &[Option<Vec<f32>>]) -> f32 {
    grads
        .iter()
        .flatten()
        .map(|g| max_abs(g))
        .fold(0.0f32, f32::max)
}

/// Largest difference relative to the largest magnitude of `a` (an absolute floor of 1e-6 keeps
/// all-zero tensors from dividing by zero).
fn rel(a: &[f32], b: &[f32]) -> f32 {
    max_diff(a, b) / max_abs(a).max(1e-6)
}

fn build(m: &ModelConfig, p: Option<&PlannerConfig>, device: &Device) -> MomadModel {
    MomadModelConfig {
        perception: PerceptionConfig::new(m.clone(), None).expect("the tiny config is valid"),
        planner: p.cloned(),
    }
    .init(device)
}

/// The same model on flex and on `other` (both with autodiff), initialised on flex.
fn pair(
    m: &ModelConfig,
    p: Option<&PlannerConfig>,
    seed: u64,
    other: &Device,
    perturb: Option<usize>,
) -> [(Device, MomadModel); 2] {
    let flex = Device::flex().autodiff();
    flex.seed(seed);
    let reference = build(m, p, &flex);
    let torch = other.clone().autodiff();
    torch.seed(seed);
    let mut copied = values(&reference);
    if let Some(i) = perturb {
        copied[i].iter_mut().for_each(|v| *v = *v * 1.1 + 0.01);
    }
    let copy = with_values(build(m, p, &torch), &copied);
    [(flex, reference), (torch, copy)]
}

struct Run {
    outputs: Vec<(&'static str, Vec<f32>)>,
    terms: Vec<(String, f32)>,
    grads: Vec<Option<Vec<f32>>>,
}

fn run(model: &MomadModel, device: &Device, stage_two: Option<&PlannerConfig>) -> Run {
    let (m, _) = small();
    let flex = Device::flex();
    flex.seed(99);
    let (input, targets) = synthetic_batch(&m, 2, 0, 5, &flex);
    let input = moved(&input, device);
    let states = vec![SlotState::new_group(); 2];
    let out = model
        .forward(&input, &states)
        .expect("synthetic input fits the model");
    let det = out.perception.det.layers.last().unwrap();
    let map = out.perception.map.layers.last().unwrap();
    let mut outputs = vec![
        ("det cls", host(det.cls.clone())),
        ("det boxes", host(det.boxes.clone())),
        ("map cls", host(map.cls.clone())),
        ("map points", host(map.points.clone())),
    ];
    let (total, terms) = match stage_two {
        None => {
            let loss =
                stage_one_loss(&out.perception, &targets, &m, None).expect("synthetic targets fit");
            (loss.total, loss.terms)
        }
        Some(p) => {
            let mp = out.motion_planning.as_ref().unwrap();
            outputs.push(("plan cls", host(mp.plan.cls.clone())));
            outputs.push(("plan reg", host(mp.plan.reg.clone())));
            outputs.push(("plan status", host(mp.plan.status.clone())));
            let targets = synthetic_stage_two_targets(targets, p);
            let loss = stage_two_loss(&out, &targets, &m, p, None).expect("synthetic targets fit");
            (loss.total, loss.terms)
        }
    };
    let terms = terms
        .into_iter()
        .map(|t| (t.name, host(t.value)[0]))
        .collect();
    let grads = total.backward();
    Run {
        outputs,
        terms,
        grads: gradients(model, &grads),
    }
}

/// One forward, loss and backward of the tiny stage-1 (`stage_two = false`) or stage-2 model on
/// flex and on `other`.
pub fn stage_parity(other: &Device, stage_two: bool) -> StageParity {
    stage_parity_perturbed(other, stage_two, None)
}

fn stage_parity_perturbed(other: &Device, stage_two: bool, perturb: Option<usize>) -> StageParity {
    let (m, p) = small();
    let planner = stage_two.then_some(&p);
    let [(fd, flex), (td, torch)] = pair(&m, planner, 7, other, perturb);
    let a = run(&flex, &fd, planner);
    let b = run(&torch, &td, planner);
    let outputs = a
        .outputs
        .iter()
        .zip(&b.outputs)
        .map(|((name, x), (_, y))| (name.to_string(), rel(x, y)))
        .collect();
    let terms = a
        .terms
        .iter()
        .zip(&b.terms)
        .map(|((name, x), (_, y))| (name.clone(), (x - y).abs() / x.abs().max(1e-3)))
        .collect();
    let mut worst_gradient = (0.0f32, 0usize);
    let mut gradients_compared = 0;
    let mut gradient_presence_mismatch = Vec::new();
    let mut all = Vec::new();
    let floor = ZERO_GRADIENT_FLOOR * global_max(&a.grads);
    for (i, (x, y)) in a.grads.iter().zip(&b.grads).enumerate() {
        match (x, y) {
            (Some(x), Some(y)) => {
                gradients_compared += 1;
                let own = max_abs(x);
                let e = max_diff(x, y) / own.max(floor);
                all.push((i, e, own));
                if !(e <= worst_gradient.0) {
                    worst_gradient = (e, i);
                }
            }
            (None, None) => {}
            _ => gradient_presence_mismatch.push(i),
        }
    }
    all.sort_by(|p, q| q.1.total_cmp(&p.1));
    all.truncate(5);
    StageParity {
        stage: 1 + u8::from(stage_two),
        outputs,
        terms,
        worst_gradient,
        worst_gradients: all,
        gradients_compared,
        gradient_presence_mismatch,
    }
}

/// `steps` AdamW steps (lr 1e-3) of the tiny stage-2 model over consecutive frames, temporal
/// state carried, on flex and on `other`.
pub fn training_parity(other: &Device, steps: usize) -> TrainingParity {
    let (m, p) = small();
    let pairs = pair(&m, Some(&p), 11, other, None);
    let flex = Device::flex();
    flex.seed(5);
    let frames: Vec<_> = (0..steps)
        .map(|f| synthetic_batch(&m, 1, f, 3, &flex))
        .collect();
    let initial = values(&pairs[0].1);
    let mut finals = Vec::new();
    let mut losses = Vec::new();
    let mut first_grads = Vec::new();
    for (device, mut model) in pairs {
        let mut optim = AdamWConfig::new().init();
        let mut states = vec![SlotState::new_group()];
        let mut trace = Vec::new();
        for (step, (input, targets)) in frames.iter().enumerate() {
            let input = moved(input, &device);
            let out = model
                .forward(&input, &states)
                .expect("synthetic input fits the model");
            states = out.states.clone();
            let targets = synthetic_stage_two_targets(targets.clone(), &p);
            let loss = stage_two_loss(&out, &targets, &m, &p, None).expect("synthetic targets fit");
            trace.push(host(loss.total.clone())[0]);
            let grads = loss.total.backward();
            if step == 0 && first_grads.is_empty() {
                first_grads = gradients(&model, &grads);
            }
            let grads = GradientsParams::from_grads(grads, &model);
            model = optim.step(1e-3, model, grads);
        }
        losses.push(trace);
        finals.push(values(&model));
    }
    let floor = ZERO_GRADIENT_FLOOR * global_max(&first_grads);
    let (mut changed, mut zero_gradient) = (0usize, 0usize);
    let (mut diff_sq, mut norm_sq) = (0.0f64, 0.0f64);
    let mut worst_tensor = (0usize, 0.0f32);
    for (index, (((a, b), init), g)) in finals[0]
        .iter()
        .zip(&finals[1])
        .zip(&initial)
        .zip(first_grads.iter().map(Some).chain(std::iter::repeat(None)))
        .enumerate()
    {
        changed += usize::from(a != init);
        if g.and_then(|g| g.as_ref())
            .is_some_and(|g| max_abs(g) < floor)
        {
            zero_gradient += 1;
            continue;
        }
        let (mut d, mut n) = (0.0f64, 0.0f64);
        for ((x, y), x0) in a.iter().zip(b).zip(init) {
            let (ux, uy) = (f64::from(x - x0), f64::from(y - x0));
            d += (uy - ux).powi(2);
            n += ux.powi(2);
        }
        diff_sq += d;
        norm_sq += n;
        let e = (d / n.max(1e-30)).sqrt() as f32;
        if n > 0.0 && e > worst_tensor.1 {
            worst_tensor = (index, e);
        }
    }
    let update_difference = (diff_sq / norm_sq.max(1e-30)).sqrt() as f32;
    TrainingParity {
        zero_gradient,
        other_losses: losses.pop().unwrap_or_default(),
        flex_losses: losses.pop().unwrap_or_default(),
        update_difference: if update_difference.is_finite() {
            update_difference
        } else {
            f32::INFINITY
        },
        worst_tensor,
        changed,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// flex against itself is exact; one perturbed weight tensor (the first, in the backbone
    /// stem) breaks the bounds: the comparison can fail.
    #[test]
    fn flex_matches_itself_and_a_changed_weight_is_caught() {
        let _rng = crate::rng_lock();
        let same = stage_parity(&Device::flex(), false);
        assert!(same.violations().is_empty(), "{:#?}", same.violations());
        assert_eq!(same.worst_gradient.0, 0.0, "{}", same.summary());
        assert!(
            same.outputs.iter().all(|(_, e)| *e == 0.0),
            "{}",
            same.summary()
        );
        let changed = stage_parity_perturbed(&Device::flex(), false, Some(0));
        assert!(!changed.violations().is_empty(), "{}", changed.summary());
    }

    /// Two flex runs of the 3-step training comparison agree exactly (the comparison itself is
    /// deterministic and sees the steps: tensors moved, losses recorded).
    #[test]
    fn flex_training_matches_itself() {
        let _rng = crate::rng_lock();
        let same = training_parity(&Device::flex(), 3);
        assert!(same.violations().is_empty(), "{:#?}", same.violations());
        assert_eq!(same.update_difference, 0.0, "{}", same.summary());
        assert_eq!(same.flex_losses, same.other_losses);
        assert_eq!(same.flex_losses.len(), 3);
    }
}
