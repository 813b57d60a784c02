//! Parameters as flat buffers: the deterministic parameter layout every rank shares, flattening
//! gradients into (and back out of) the collective's buffer, deterministic parameter ids, and
//! parameter hashes for the cross-rank divergence check.
//!
//! Burn gives every parameter a random [`ParamId`], and the optimiser keys its state by that id.
//! [`assign_deterministic_ids`] replaces them with ids derived from the parameter's module path,
//! so every rank, every restart and every resume agree on them and optimiser state saved by one
//! process loads into another.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::prelude::*;

/// One trainable parameter's place in the flat buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamEntry {
    /// Module path (`perception.backbone.stem.conv.weight`).
    pub path: String,
    /// Parameter id.
    pub id: ParamId,
    /// Shape.
    pub shape: Vec<usize>,
    /// Offset in the flat buffer (floats).
    pub offset: usize,
}

impl ParamEntry {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    /// Whether the parameter is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The trainable parameters of a module in visit order (identical on every rank).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamLayout {
    entries: Vec<ParamEntry>,
    total: usize,
}

struct PathStack(Vec<String>);

impl PathStack {
    fn enter(&mut self, name: &str, container: &str) {
        let _ = container;
        self.0.push(name.to_string());
    }
    fn exit(&mut self) {
        self.0.pop();
    }
    fn leaf(&self, name: &str) -> String {
        let mut p = self
            .0
            .iter()
            .filter(|s| !s.is_empty())
            .cloned()
            .collect::<Vec<_>>()
            .join(".");
        if !p.is_empty() {
            p.push('.');
        }
        p.push_str(name);
        p
    }
}

/// Burn reports a parameter only through `visit_float`; its own name is the last `enter_module`
/// of a leaf (the tensor field), so the path stack's top is the parameter name.
fn current_path(stack: &PathStack) -> String {
    stack
        .0
        .iter()
        .filter(|s| !s.is_empty())
        .cloned()
        .collect::<Vec<_>>()
        .join(".")
}

impl ParamLayout {
    /// The layout of `module`'s trainable parameters (`require_grad`; BatchNorm running statistics
    /// are skipped).
    pub fn of<M: Module>(module: &M) -> Self {
        struct V {
            stack: PathStack,
            entries: Vec<ParamEntry>,
            total: usize,
        }
        impl ModuleVisitor for V {
            fn enter_module(&mut self, name: &str, container_type: &str) {
                self.stack.enter(name, container_type);
            }
            fn exit_module(&mut self, _name: &str, _container_type: &str) {
                self.stack.exit();
            }
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                if !p.is_require_grad() {
                    return;
                }
                let shape = p.lazy_shape().to_vec();
                let len: usize = shape.iter().product();
                self.entries.push(ParamEntry {
                    path: current_path(&self.stack),
                    id: p.id,
                    shape,
                    offset: self.total,
                });
                self.total += len;
            }
        }
        let mut v = V {
            stack: PathStack(Vec::new()),
            entries: Vec::new(),
            total: 0,
        };
        module.visit(&mut v);
        Self {
            entries: v.entries,
            total: v.total,
        }
    }

    /// Entries in visit order.
    pub fn entries(&self) -> &[ParamEntry] {
        &self.entries
    }

    /// Total trainable floats.
    pub fn total(&self) -> usize {
        self.total
    }

    /// Copies the gradients of `grads` into `out[..total]` in layout order (missing gradients —
    /// parameters that did not take part in this step — become zeros). The gradients are removed
    /// from `grads`. They are concatenated on their device first, so a GPU backend makes one
    /// device → host transfer per step, not one per parameter.
    pub fn flatten_into(&self, grads: &mut GradientsParams, out: &mut [f32]) {
        assert!(
            out.len() >= self.total,
            "flat buffer holds {} floats, layout needs {}",
            out.len(),
            self.total
        );
        let got: Vec<Option<Tensor<1>>> = self
            .entries
            .iter()
            .map(|e| {
                let n = e.len();
                match e.shape.len() {
                    1 => grads.remove::<1>(e.id),
                    2 => grads.remove::<2>(e.id).map(|g| g.reshape([n])),
                    3 => grads.remove::<3>(e.id).map(|g| g.reshape([n])),
                    4 => grads.remove::<4>(e.id).map(|g| g.reshape([n])),
                    5 => grads.remove::<5>(e.id).map(|g| g.reshape([n])),
                    6 => grads.remove::<6>(e.id).map(|g| g.reshape([n])),
                    r => panic!("parameter {} has unsupported rank {r}", e.path),
                }
            })
            .collect();
        let out = &mut out[..self.total];
        let Some(device) = got.iter().flatten().next().map(Tensor::device) else {
            out.fill(0.0);
            return;
        };
        let parts: Vec<Tensor<1>> = self
            .entries
            .iter()
            .zip(got)
            .map(|(e, g)| g.unwrap_or_else(|| Tensor::zeros([e.len()], &device)))
            .collect();
        let flat = Tensor::cat(parts, 0)
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .expect("f32 gradients");
        out.copy_from_slice(&flat);
    }

    /// Builds gradients from a flat buffer, on the plain (non-autodiff) `device`, split into
    /// those whose path satisfies `first` and the rest. The buffer is uploaded once and sliced on
    /// the device (one host → device transfer per step).
    pub fn unflatten_split(
        &self,
        flat: &[f32],
        device: &Device,
        first: impl Fn(&str) -> bool,
    ) -> (GradientsParams, GradientsParams) {
        let all = Tensor::<1>::from_data(
            TensorData::new(flat[..self.total].to_vec(), [self.total]),
            device,
        );
        let (mut a, mut b) = (GradientsParams::new(), GradientsParams::new());
        for e in &self.entries {
            let g = if first(&e.path) { &mut a } else { &mut b };
            let t = all.clone().slice(e.offset..e.offset + e.len());
            let s = &e.shape;
            match s.len() {
                1 => g.register::<1>(e.id, t),
                2 => g.register::<2>(e.id, t.reshape([s[0], s[1]])),
                3 => g.register::<3>(e.id, t.reshape([s[0], s[1], s[2]])),
                4 => g.register::<4>(e.id, t.reshape([s[0], s[1], s[2], s[3]])),
                5 => g.register::<5>(e.id, t.reshape([s[0], s[1], s[2], s[3], s[4]])),
                6 => g.register::<6>(e.id, t.reshape([s[0], s[1], s[2], s[3], s[4], s[5]])),
                r => panic!("parameter {} has unsupported rank {r}", e.path),
            }
        }
        (a, b)
    }

    /// Builds gradients from a flat buffer for the parameters whose path satisfies `keep`, on the
    /// plain (non-autodiff) `device` (the tests' one-group form of [`Self::unflatten_split`]).
    #[cfg(test)]
    pub fn unflatten(
        &self,
        flat: &[f32],
        device: &Device,
        keep: impl Fn(&str) -> bool,
    ) -> GradientsParams {
        self.unflatten_split(flat, device, keep).0
    }
}

/// FNV-1a 64 over the bytes of every float parameter (trainable or not) in visit order: equal
/// hashes ⇔ (with overwhelming probability) bit-identical parameters.
pub fn params_hash<M: Module>(module: &M) -> u64 {
    struct V(u64);
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            let data = p.val().into_data().convert::<f32>();
            if let Ok(v) = data.try_into_vec::<f32>() {
                for x in v {
                    for b in x.to_bits().to_le_bytes() {
                        self.0 ^= b as u64;
                        self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
                    }
                }
            }
        }
    }
    let mut v = V(0xcbf2_9ce4_8422_2325);
    module.visit(&mut v);
    v.0
}

/// Every float parameter's values in visit order (tests and bit-identity checks).
pub fn params_flat<M: Module>(module: &M) -> Vec<f32> {
    struct V(Vec<f32>);
    impl ModuleVisitor for V {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            if let Ok(v) = p.val().into_data().convert::<f32>().try_into_vec::<f32>() {
                self.0.extend(v);
            }
        }
    }
    let mut v = V(Vec::new());
    module.visit(&mut v);
    v.0
}

/// Replaces every parameter id with one derived from its module path (FNV-1a of the path), so ids
/// are identical across processes and runs.
///
/// # Panics
/// If two parameters share a path (impossible for derived modules).
pub fn assign_deterministic_ids<M: Module>(module: M) -> M {
    struct Mapper {
        stack: PathStack,
        seen: std::collections::BTreeSet<u64>,
    }
    fn id_of(path: &str) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        for b in path.bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
        h
    }
    impl Mapper {
        fn next_id(&mut self) -> ParamId {
            let path = current_path(&self.stack);
            let id = id_of(&path);
            assert!(
                self.seen.insert(id),
                "two parameters map to the id of {path}"
            );
            ParamId::from(id)
        }
    }
    impl ModuleMapper for Mapper {
        fn enter_module(&mut self, name: &str, container_type: &str) {
            self.stack.enter(name, container_type);
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.stack.exit();
        }
        fn map_float<const D: usize>(&mut self, p: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let id = self.next_id();
            let (_, v, m) = p.consume();
            Param::from_mapped_value(id, v, m)
        }
        fn map_int<const D: usize>(&mut self, p: Param<Tensor<D, Int>>) -> Param<Tensor<D, Int>> {
            let id = self.next_id();
            let (_, v, m) = p.consume();
            Param::from_mapped_value(id, v, m)
        }
        fn map_bool<const D: usize>(
            &mut self,
            p: Param<Tensor<D, Bool>>,
        ) -> Param<Tensor<D, Bool>> {
            let id = self.next_id();
            let (_, v, m) = p.consume();
            Param::from_mapped_value(id, v, m)
        }
    }
    let _ = PathStack::leaf;
    module.map(&mut Mapper {
        stack: PathStack(Vec::new()),
        seen: Default::default(),
    })
}

#[cfg(test)]
mod tests {
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::{AdamWConfig, GradientsParams};

    use super::*;

    #[derive(Module, Debug)]
    struct Toy {
        a: Linear,
        b: Linear,
        scale: Param<Tensor<1>>,
    }

    fn toy(device: &Device) -> Toy {
        Toy {
            a: LinearConfig::new(3, 4).init(device),
            b: LinearConfig::new(4, 2).init(device),
            scale: Param::from_tensor(Tensor::ones([2], device)),
        }
    }

    fn loss(m: &Toy, x: Tensor<2>) -> Tensor<1> {
        (m.b.forward(m.a.forward(x)) * m.scale.val().unsqueeze::<2>())
            .powf_scalar(2.0)
            .mean()
    }

    #[test]
    fn layout_paths_and_offsets() {
        let device = Device::flex().autodiff();
        let m = toy(&device);
        let l = ParamLayout::of(&m);
        let paths: Vec<&str> = l.entries().iter().map(|e| e.path.as_str()).collect();
        assert_eq!(paths, ["a.weight", "a.bias", "b.weight", "b.bias", "scale"]);
        assert_eq!(l.total(), 12 + 4 + 8 + 2 + 2);
        assert_eq!(l.entries()[2].offset, 16);
    }

    #[test]
    fn deterministic_ids_are_path_derived_and_keep_values() {
        let device = Device::flex().autodiff();
        let m1 = assign_deterministic_ids(toy(&device));
        let m2 = assign_deterministic_ids(toy(&device));
        let ids1: Vec<ParamId> = ParamLayout::of(&m1)
            .entries()
            .iter()
            .map(|e| e.id)
            .collect();
        let ids2: Vec<ParamId> = ParamLayout::of(&m2)
            .entries()
            .iter()
            .map(|e| e.id)
            .collect();
        assert_eq!(ids1, ids2);
        device.seed(3);
        let base = toy(&device);
        let before = params_flat(&base);
        let after = params_flat(&assign_deterministic_ids(base));
        assert_eq!(before, after);
        // Still trainable after the id change.
        let m = assign_deterministic_ids(toy(&device));
        assert!(ParamLayout::of(&m).total() > 0);
    }

    #[test]
    fn flatten_unflatten_round_trip_matches_direct_step() {
        let device = Device::flex().autodiff();
        device.seed(7);
        let m = assign_deterministic_ids(toy(&device));
        let x = Tensor::<2>::from_floats([[0.5, -1.0, 2.0], [1.5, 0.25, -0.75]], &device);
        let layout = ParamLayout::of(&m);

        let mut direct_opt = AdamWConfig::new().init();
        let g = GradientsParams::from_grads(loss(&m, x.clone()).backward(), &m);
        let direct = direct_opt.step(1e-2, m.clone(), g);

        let mut g = GradientsParams::from_grads(loss(&m, x).backward(), &m);
        let mut flat = vec![f32::NAN; layout.total() + 3];
        layout.flatten_into(&mut g, &mut flat);
        assert!(flat[..layout.total()].iter().all(|v| v.is_finite()));
        let inner = device.clone().inner();
        let back = layout.unflatten(&flat, &inner, |_| true);
        let mut opt = AdamWConfig::new().init();
        let via_flat = opt.step(1e-2, m, back);
        assert_eq!(
            params_flat(&direct),
            params_flat(&via_flat),
            "bit-identical"
        );
        assert_eq!(params_hash(&direct), params_hash(&via_flat));
    }

    #[test]
    fn unflatten_filter_splits_groups() {
        let device = Device::flex().autodiff();
        let m = assign_deterministic_ids(toy(&device));
        let layout = ParamLayout::of(&m);
        let flat = vec![1.0; layout.total()];
        let inner = device.clone().inner();
        let a = layout.unflatten(&flat, &inner, |p| p.starts_with("a."));
        assert_eq!(a.len(), 2);
        let rest = layout.unflatten(&flat, &inner, |p| !p.starts_with("a."));
        assert_eq!(rest.len(), 3);
    }
}
