//! Temporal instance bank (spec §1.5), shared by the detection and map heads: the learnable
//! anchors (and map instance features), propagation of the previous frame's top instances into
//! the current frame, the top-k merge after the single-frame layers, and the confidence-decayed
//! cache at the end of the forward pass.
//!
//! Dimension legend: B batch, A anchors, T temporal instances (`num_temporal`), S anchor width
//! (11 for boxes, 2M for polylines), D embedding, C classes.
//!
//! All state lives in [`InstanceBankState`] values passed in and returned; the module holds only
//! parameters. Every slot is handled independently of the others, so a slot's result does not
//! depend on the rest of its batch.

use burn::module::Param;
use burn::prelude::*;

use super::instance_bank_state::{CachedInstances, InstanceBankState};
use crate::error::InputError;
use crate::frame_meta::{FrameMeta, prev_to_current};
use crate::host::{from_f32, from_i64, to_f32};

/// Time interval used where none is known (first frame, masked, or Δt = 0), in seconds.
pub const DEFAULT_TIME_INTERVAL_S: f32 = 0.5;

/// How cached anchors are moved into the current frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum AnchorKind {
    /// 11-d boxes: centre += v·Δt, then rigid transform; yaw and velocity rotated.
    Box,
    /// Polylines `[x0, y0, …]`: 2-D rigid transform of every point.
    Polyline,
}

/// Configuration of an [`InstanceBank`].
#[derive(Config, Debug)]
pub struct InstanceBankConfig {
    /// Anchors A.
    pub num_anchors: usize,
    /// Cached instances T.
    pub num_temporal: usize,
    /// Anchor width S.
    pub anchor_dims: usize,
    /// Embedding width D.
    pub embed_dims: usize,
    /// Anchor kind.
    pub kind: AnchorKind,
    /// Initial anchors, row-major `[A, S]`.
    pub initial_anchors: Vec<f32>,
    /// Whether the initial instance features are learnable (map) or fixed zeros (det).
    #[config(default = false)]
    pub learnable_features: bool,
    /// Confidence decay per frame.
    #[config(default = 0.6)]
    pub confidence_decay: f64,
    /// Largest |Δt| (s) for a merge.
    #[config(default = 2.0)]
    pub max_time_interval_s: f64,
    /// Label for error messages (`det` / `map`).
    #[config(default = "String::from(\"det\")")]
    pub name: String,
}

/// The bank's parameters and settings.
#[derive(Module, Debug)]
pub struct InstanceBank {
    /// Learnable anchors, `[A, S]`.
    pub anchor: Param<Tensor<2>>,
    /// Learnable initial instance features `[A, D]` (map); `None` means zeros (det).
    pub instance_feature: Option<Param<Tensor<2>>>,
    num_temporal: usize,
    embed_dims: usize,
    confidence_decay: f64,
    max_time_interval_s: f64,
    #[module(skip)]
    kind: AnchorKind,
    #[module(skip)]
    name: String,
}

/// The previous frames' instances of a batch, moved into the current frames.
#[derive(Debug, Clone)]
pub struct TemporalInstances {
    /// Per slot: a cache exists.
    pub has_cache: Vec<bool>,
    /// Per slot: a cache exists and `|Δt| ≤ max_time_interval_s` (the merge happens).
    pub merge: Vec<bool>,
    /// Per slot Δt (s) for velocity refinement: 0.5 where unknown, masked or zero.
    pub time_interval: Vec<f32>,
    /// Cached features `[B, T, D]` (zeros for slots without a cache); `None` when no slot has one.
    pub feature: Option<Tensor<3>>,
    /// Cached anchors in the current frame, `[B, T, S]`.
    pub anchor: Option<Tensor<3>>,
    /// Per slot cached confidences (zero where not merged).
    pub confidence: Vec<Vec<f32>>,
    /// Per slot cached ids.
    pub instance_ids: Vec<Vec<i64>>,
    /// Per slot next fresh id.
    pub next_instance_id: Vec<i64>,
}

impl TemporalInstances {
    /// Whether any slot has cached instances.
    pub fn any(&self) -> bool {
        self.feature.is_some()
    }
}

impl InstanceBankConfig {
    /// Builds the bank.
    ///
    /// # Panics
    /// If `initial_anchors` is not `A·S` long (the caller builds it from the config).
    pub fn init(&self, device: &Device) -> InstanceBank {
        assert_eq!(
            self.initial_anchors.len(),
            self.num_anchors * self.anchor_dims,
            "{} bank: {} initial anchor values for [{}, {}]",
            self.name,
            self.initial_anchors.len(),
            self.num_anchors,
            self.anchor_dims
        );
        let anchor = from_f32(
            self.initial_anchors.clone(),
            [self.num_anchors, self.anchor_dims],
            device,
        );
        let instance_feature = self.learnable_features.then(|| {
            burn::nn::Initializer::XavierUniform { gain: 1.0 }.init_with(
                [self.num_anchors, self.embed_dims],
                Some(self.embed_dims),
                Some(self.num_anchors),
                device,
            )
        });
        InstanceBank {
            anchor: Param::from_tensor(anchor),
            instance_feature,
            num_temporal: self.num_temporal,
            embed_dims: self.embed_dims,
            confidence_decay: self.confidence_decay,
            max_time_interval_s: self.max_time_interval_s,
            kind: self.kind,
            name: self.name.clone(),
        }
    }
}

impl InstanceBank {
    /// Cached instances T.
    pub fn num_temporal(&self) -> usize {
        self.num_temporal
    }

    /// Anchors A.
    pub fn num_anchors(&self) -> usize {
        self.anchor.dims()[0]
    }

    /// The learnable anchors and initial features tiled over the batch.
    ///
    /// # Shapes
    /// - output: (features `[B, A, D]`, anchors `[B, A, S]`)
    pub fn initial(&self, batch: usize) -> (Tensor<3>, Tensor<3>) {
        let anchor = self.anchor.val();
        let [a, s] = anchor.dims();
        let anchor = anchor.unsqueeze_dim::<3>(0).expand([batch, a, s]);
        let feature = match &self.instance_feature {
            Some(f) => f
                .val()
                .unsqueeze_dim::<3>(0)
                .expand([batch, a, self.embed_dims]),
            None => Tensor::zeros([batch, a, self.embed_dims], &anchor.device()),
        };
        (feature, anchor)
    }

    /// Moves each slot's cached instances into its current frame (the reference's `get`).
    ///
    /// # Errors
    /// [`InputError::StateCount`] when `states` and `frames` differ in length, and
    /// [`InputError::BankState`] when a cache has sizes that do not fit this bank.
    pub fn temporal(
        &self,
        states: &[InstanceBankState],
        frames: &[FrameMeta],
        device: &Device,
    ) -> Result<TemporalInstances, InputError> {
        if states.len() != frames.len() {
            return Err(InputError::StateCount {
                batch: frames.len(),
                states: states.len(),
            });
        }
        let b = frames.len();
        let t = self.num_temporal;
        let s = self.anchor.dims()[1];
        let d = self.embed_dims;
        let mut out = TemporalInstances {
            has_cache: vec![false; b],
            merge: vec![false; b],
            time_interval: vec![DEFAULT_TIME_INTERVAL_S; b],
            feature: None,
            anchor: None,
            confidence: vec![vec![0.0; t]; b],
            instance_ids: vec![vec![-1; t]; b],
            next_instance_id: states.iter().map(|st| st.next_instance_id).collect(),
        };
        let mut feats = vec![0.0f32; b * t * d];
        let mut anchors = vec![0.0f32; b * t * s];
        for (slot, (state, frame)) in states.iter().zip(frames).enumerate() {
            let Some(cache) = &state.cache else { continue };
            let bank = if self.kind == AnchorKind::Box {
                "det"
            } else {
                "map"
            };
            if cache.num != t || cache.feature_dims != d || cache.anchor_dims != s {
                return Err(InputError::BankState {
                    slot,
                    bank,
                    message: format!(
                        "cache holds [{}, {}] features and {}-d anchors, the bank needs [{t}, {d}] and {s}-d",
                        cache.num, cache.feature_dims, cache.anchor_dims
                    ),
                });
            }
            if cache.features.len() != t * d
                || cache.anchors.len() != t * s
                || cache.confidence.len() != t
                || cache.instance_ids.len() != t
            {
                return Err(InputError::BankState {
                    slot,
                    bank,
                    message: "cache vectors do not match their sizes".into(),
                });
            }
            out.has_cache[slot] = true;
            let dt = (frame.timestamp_us - cache.frame.timestamp_us) as f64 * 1e-6;
            let within = dt.abs() <= self.max_time_interval_s;
            out.merge[slot] = within;
            if within && dt != 0.0 {
                out.time_interval[slot] = dt as f32;
            }
            let transform = prev_to_current(&cache.frame, frame);
            for i in 0..t {
                let src = &cache.anchors[i * s..(i + 1) * s];
                let dst = &mut anchors[(slot * t + i) * s..(slot * t + i + 1) * s];
                project_anchor(self.kind, src, dst, &transform, dt);
            }
            feats[slot * t * d..(slot + 1) * t * d].copy_from_slice(&cache.features);
            if within {
                out.confidence[slot].copy_from_slice(&cache.confidence);
            }
            out.instance_ids[slot].copy_from_slice(&cache.instance_ids);
        }
        if out.has_cache.iter().any(|h| *h) {
            out.feature = Some(from_f32(feats, [b, t, d], device));
            out.anchor = Some(from_f32(anchors, [b, t, s], device));
        }
        Ok(out)
    }

    /// Merges the cached instances with the current ones after the single-frame layers (the
    /// reference's `update`): where a slot merges, its output is the T cached instances followed
    /// by the top `A − T` current instances by max class logit; elsewhere the current instances
    /// are kept. Also returns the per-slot instance ids of the merged layout (−1 = new).
    ///
    /// # Shapes
    /// - feature: `[B, A, D]`, anchor: `[B, A, S]`, cls: `[B, A, C]`
    /// - output: (`[B, A, D]`, `[B, A, S]`, ids)
    pub fn merge(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        cls: Tensor<3>,
        temporal: &TemporalInstances,
    ) -> (Tensor<3>, Tensor<3>, Vec<Vec<i64>>) {
        let [b, a, d] = feature.dims();
        let [_, _, s] = anchor.dims();
        let [_, _, c] = cls.dims();
        let t = self.num_temporal;
        let (Some(temp_feature), Some(temp_anchor)) = (&temporal.feature, &temporal.anchor) else {
            return (feature, anchor, vec![vec![-1; a]; b]);
        };
        let logits = to_f32(cls.detach());
        let mut index = Vec::with_capacity(b * a);
        let mut ids = Vec::with_capacity(b);
        for slot in 0..b {
            if temporal.merge[slot] {
                let conf: Vec<f32> = (0..a)
                    .map(|i| {
                        logits[(slot * a + i) * c..(slot * a + i + 1) * c]
                            .iter()
                            .copied()
                            .fold(f32::NEG_INFINITY, f32::max)
                    })
                    .collect();
                index.extend((0..t).map(|i| i as i64));
                index.extend(top_k(&conf, a - t).into_iter().map(|i| (t + i) as i64));
                let mut slot_ids = temporal.instance_ids[slot].clone();
                slot_ids.resize(a, -1);
                ids.push(slot_ids);
            } else {
                index.extend((0..a).map(|i| (t + i) as i64));
                ids.push(vec![-1; a]);
            }
        }
        let device = feature.device();
        let index = from_i64(index, [b, a, 1], &device);
        let feature = Tensor::cat(vec![temp_feature.clone(), feature], 1)
            .gather(1, index.clone().expand([b, a, d]));
        let anchor =
            Tensor::cat(vec![temp_anchor.clone(), anchor], 1).gather(1, index.expand([b, a, s]));
        (feature, anchor, ids)
    }

    /// Caches the final instances of every slot for its next frame (the reference's `cache`):
    /// confidence = max-class sigmoid, fused with the decayed cached confidence on the temporal
    /// slots of merged samples, top-T kept; fresh ids are assigned to new instances first.
    /// Returns the new states and the ids of all A final instances per slot.
    ///
    /// # Shapes
    /// - feature: `[B, A, D]`, anchor: `[B, A, S]`, cls: `[B, A, C]`
    pub fn cache(
        &self,
        feature: Tensor<3>,
        anchor: Tensor<3>,
        cls: Tensor<3>,
        temporal: &TemporalInstances,
        merged_ids: &[Vec<i64>],
        frames: &[FrameMeta],
    ) -> (Vec<InstanceBankState>, Vec<Vec<i64>>) {
        let [b, a, d] = feature.dims();
        let [_, _, s] = anchor.dims();
        let [_, _, c] = cls.dims();
        let t = self.num_temporal;
        let feats = to_f32(feature.detach());
        let anchors = to_f32(anchor.detach());
        let logits = to_f32(cls.detach());
        let mut states = Vec::with_capacity(b);
        let mut all_ids = Vec::with_capacity(b);
        for slot in 0..b {
            let mut next_id = temporal.next_instance_id[slot];
            let ids: Vec<i64> = merged_ids[slot]
                .iter()
                .map(|&id| {
                    if id >= 0 {
                        id
                    } else {
                        next_id += 1;
                        next_id - 1
                    }
                })
                .collect();
            let mut conf: Vec<f32> = (0..a)
                .map(|i| {
                    let m = logits[(slot * a + i) * c..(slot * a + i + 1) * c]
                        .iter()
                        .copied()
                        .fold(f32::NEG_INFINITY, f32::max);
                    1.0 / (1.0 + (-m).exp())
                })
                .collect();
            if temporal.merge[slot] {
                for (i, cv) in conf.iter_mut().enumerate().take(t) {
                    *cv = cv.max(temporal.confidence[slot][i] * self.confidence_decay as f32);
                }
            }
            let keep = top_k(&conf, t);
            let mut cache = CachedInstances {
                features: Vec::with_capacity(t * d),
                anchors: Vec::with_capacity(t * s),
                confidence: Vec::with_capacity(t),
                instance_ids: Vec::with_capacity(t),
                num: t,
                feature_dims: d,
                anchor_dims: s,
                frame: frames[slot],
            };
            for &i in &keep {
                let row = slot * a + i;
                cache
                    .features
                    .extend_from_slice(&feats[row * d..(row + 1) * d]);
                cache
                    .anchors
                    .extend_from_slice(&anchors[row * s..(row + 1) * s]);
                cache.confidence.push(conf[i]);
                cache.instance_ids.push(ids[i]);
            }
            states.push(InstanceBankState {
                cache: (t > 0).then_some(cache),
                next_instance_id: next_id,
            });
            all_ids.push(ids);
        }
        (states, all_ids)
    }

    /// Per-slot Δt as a tensor for the velocity refinement.
    ///
    /// # Shapes
    /// - output: `[B, 1, 1]`
    pub fn time_interval_tensor(temporal: &TemporalInstances, device: &Device) -> Tensor<3> {
        let b = temporal.time_interval.len();
        from_f32(temporal.time_interval.clone(), [b, 1, 1], device)
    }
}

/// Indices of the `k` largest values, largest first; ties keep the lower index first.
pub fn top_k(values: &[f32], k: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..values.len()).collect();
    idx.sort_by(|&i, &j| values[j].total_cmp(&values[i]).then(i.cmp(&j)));
    idx.truncate(k);
    idx
}

/// Moves one cached anchor from the previous lidar frame into the current one.
///
/// Box: `centre' = R·(centre + v·Δt) + t`, `(cos', sin') = R₂·(cos, sin)`, `v' = R·v`.
/// Polyline: `p' = R₂·p + t₂` for every point.
pub fn project_anchor(kind: AnchorKind, src: &[f32], dst: &mut [f32], t: &[[f64; 4]; 4], dt: f64) {
    match kind {
        AnchorKind::Box => {
            let v = [src[8] as f64, src[9] as f64, src[10] as f64];
            let c = [
                src[0] as f64 + v[0] * dt,
                src[1] as f64 + v[1] * dt,
                src[2] as f64 + v[2] * dt,
            ];
            for r in 0..3 {
                dst[r] = (t[r][0] * c[0] + t[r][1] * c[1] + t[r][2] * c[2] + t[r][3]) as f32;
                dst[8 + r] = (t[r][0] * v[0] + t[r][1] * v[1] + t[r][2] * v[2]) as f32;
            }
            dst[3..6].copy_from_slice(&src[3..6]);
            let (sin, cos) = (src[6] as f64, src[7] as f64);
            let cos2 = t[0][0] * cos + t[0][1] * sin;
            let sin2 = t[1][0] * cos + t[1][1] * sin;
            dst[6] = sin2 as f32;
            dst[7] = cos2 as f32;
        }
        AnchorKind::Polyline => {
            for (p, q) in src.chunks_exact(2).zip(dst.chunks_exact_mut(2)) {
                let (x, y) = (p[0] as f64, p[1] as f64);
                q[0] = (t[0][0] * x + t[0][1] * y + t[0][3]) as f32;
                q[1] = (t[1][0] * x + t[1][1] * y + t[1][3]) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, y: f64, yaw: f64) -> [[f64; 4]; 4] {
        let (c, s) = (yaw.cos(), yaw.sin());
        [
            [c, -s, 0.0, x],
            [s, c, 0.0, y],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    fn bank(device: &Device, a: usize, t: usize, d: usize) -> InstanceBank {
        let mut anchors = Vec::new();
        for i in 0..a {
            anchors
                .extend_from_slice(&[i as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        }
        InstanceBankConfig::new(a, t, 11, d, AnchorKind::Box, anchors).init(device)
    }

    /// Runs one frame through `merge` and `cache` with the given class logits and returns the
    /// new state and the ids.
    fn step(
        bank: &InstanceBank,
        device: &Device,
        state: &InstanceBankState,
        frame: FrameMeta,
        logits: Vec<f32>,
        feature_base: f32,
    ) -> (TemporalInstances, InstanceBankState, Tensor<3>) {
        let (a, d) = (bank.num_anchors(), 4);
        let temporal = bank
            .temporal(std::slice::from_ref(state), &[frame], device)
            .unwrap();
        let (_, anchor) = bank.initial(1);
        let feature = from_f32(
            (0..a * d).map(|i| feature_base + i as f32).collect(),
            [1, a, d],
            device,
        );
        let cls = from_f32(logits, [1, a, 1], device);
        let (feature, anchor, ids) = bank.merge(feature, anchor, cls.clone(), &temporal);
        let (states, _) = bank.cache(feature, anchor.clone(), cls, &temporal, &ids, &[frame]);
        (temporal, states.into_iter().next().unwrap(), anchor)
    }

    #[test]
    fn two_frames_with_known_ego_motion() {
        let device = Device::flex();
        let b = bank(&device, 5, 2, 4);
        // frame 0 at the origin; instances 3 and 1 score highest.
        let f0 = FrameMeta {
            timestamp_us: 1_000_000,
            lidar2global: pose(0.0, 0.0, 0.0),
        };
        let (t0, s0, _) = step(
            &b,
            &device,
            &InstanceBankState::empty(),
            f0,
            vec![-3.0, 1.0, -2.0, 2.0, -1.0],
            0.0,
        );
        assert!(!t0.any());
        let cache = s0.cache.clone().unwrap();
        assert_eq!(cache.instance_ids, vec![3, 1]);
        assert_eq!(s0.next_instance_id, 5);
        let sig = |x: f32| 1.0 / (1.0 + (-x).exp());
        assert!((cache.confidence[0] - sig(2.0)).abs() < 1e-6);
        assert_eq!(&cache.features[..4], &[12.0, 13.0, 14.0, 15.0]);

        // give cached instance 0 (id 3, at x = 3) a velocity; move the ego 2 m along +x and
        // turn it by 90°, 0.5 s later.
        let mut s0 = s0;
        if let Some(c) = s0.cache.as_mut() {
            c.anchors[8] = 2.0;
            c.anchors[9] = 1.0;
        }
        let yaw = std::f64::consts::FRAC_PI_2;
        let f1 = FrameMeta {
            timestamp_us: 1_500_000,
            lidar2global: pose(2.0, 0.0, yaw),
        };
        let t1 = b
            .temporal(std::slice::from_ref(&s0), &[f1], &device)
            .unwrap();
        assert_eq!(t1.merge, vec![true]);
        assert!((t1.time_interval[0] - 0.5).abs() < 1e-6);
        let moved = to_f32(t1.anchor.clone().unwrap());
        // centre (3 + 2·0.5, 0 + 1·0.5) = (4, 0.5) in the old frame; in the new frame
        // p' = Rᵀ(p − (2, 0)) with R = rot(90°): (0.5, −2).
        assert!((moved[0] - 0.5).abs() < 1e-5, "{}", moved[0]);
        assert!((moved[1] + 2.0).abs() < 1e-5, "{}", moved[1]);
        // heading along old +x → new −y: (cos, sin) = (0, −1); velocity (2, 1) → (1, −2)
        assert!((moved[7] - 0.0).abs() < 1e-6 && (moved[6] + 1.0).abs() < 1e-6);
        assert!((moved[8] - 1.0).abs() < 1e-5 && (moved[9] + 2.0).abs() < 1e-5);

        // merge: temporal slots first, then the top-3 current by logit.
        let (_, anchor) = b.initial(1);
        let feature = from_f32(
            (0..20).map(|i| 100.0 + i as f32).collect(),
            [1, 5, 4],
            &device,
        );
        let cls = from_f32(vec![0.5, -1.0, 3.0, 0.0, 1.0], [1, 5, 1], &device);
        let (mf, ma, ids) = b.merge(feature, anchor, cls, &t1);
        let mf = to_f32(mf);
        assert_eq!(&mf[..4], &cache.features[..4]);
        assert_eq!(&mf[8..12], &[108.0, 109.0, 110.0, 111.0]); // current #2 (logit 3)
        assert_eq!(&mf[12..16], &[116.0, 117.0, 118.0, 119.0]); // current #4 (logit 1)
        assert_eq!(&mf[16..20], &[100.0, 101.0, 102.0, 103.0]); // current #0 (logit 0.5)
        assert_eq!(to_f32(ma.clone())[..2], moved[..2]);
        assert_eq!(ids[0], vec![3, 1, -1, -1, -1]);

        // cache: decay 0.6 on the temporal slots; low current scores there keep the decayed value.
        let low = from_f32(vec![-9.0, -9.0, -9.0, -9.0, -9.0], [1, 5, 1], &device);
        let (states, all_ids) =
            b.cache(from_f32(mf, [1, 5, 4], &device), ma, low, &t1, &ids, &[f1]);
        let c1 = states[0].cache.clone().unwrap();
        assert!((c1.confidence[0] - 0.6 * sig(2.0)).abs() < 1e-6);
        assert!((c1.confidence[1] - 0.6 * sig(1.0)).abs() < 1e-6);
        assert_eq!(c1.instance_ids, vec![3, 1]);
        assert_eq!(all_ids[0], vec![3, 1, 5, 6, 7]);
        assert_eq!(states[0].next_instance_id, 8);
    }

    #[test]
    fn long_gap_does_not_merge() {
        let device = Device::flex();
        let b = bank(&device, 4, 2, 4);
        let f0 = FrameMeta::identity(0);
        let (_, s0, _) = step(
            &b,
            &device,
            &InstanceBankState::empty(),
            f0,
            vec![1.0, 2.0, 3.0, 4.0],
            0.0,
        );
        let f1 = FrameMeta::identity(2_500_000);
        let t1 = b
            .temporal(std::slice::from_ref(&s0), &[f1], &device)
            .unwrap();
        assert!(t1.has_cache[0] && !t1.merge[0]);
        assert_eq!(t1.time_interval[0], DEFAULT_TIME_INTERVAL_S);
        assert_eq!(t1.confidence[0], vec![0.0, 0.0]);
        let (_, anchor) = b.initial(1);
        let feature = from_f32((0..16).map(|i| i as f32).collect(), [1, 4, 4], &device);
        let cls = from_f32(vec![0.0; 4], [1, 4, 1], &device);
        let (mf, _, ids) = b.merge(feature.clone(), anchor, cls, &t1);
        assert_eq!(to_f32(mf), to_f32(feature));
        assert_eq!(ids[0], vec![-1; 4]);
    }

    #[test]
    fn mismatched_cache_is_an_error() {
        let device = Device::flex();
        let b = bank(&device, 4, 2, 4);
        let other = bank(&device, 4, 3, 4);
        let (_, s0, _) = step(
            &other,
            &device,
            &InstanceBankState::empty(),
            FrameMeta::identity(0),
            vec![0.0; 4],
            0.0,
        );
        let e = b
            .temporal(&[s0], &[FrameMeta::identity(1)], &device)
            .unwrap_err();
        assert!(e.to_string().contains("slot 0 det bank"), "{e}");
    }
}
