//! Sparse perception: ResNet + FPN on all cameras, then the detection and map heads.
//!
//! Dimension legend: B batch, N cameras, H×W input size, D embedding.

use burn::prelude::*;

use crate::anchor_set::AnchorSet;
use crate::backbone::{Fpn, FpnConfig, ResNet, ResNetConfig};
use crate::config::{DenoiseTarget, ModelConfig};
use crate::dfa::{CameraGeometry, FeatureMaps};
use crate::error::{AnchorError, InputError};
use crate::head::{
    CenterHeatmapHead, CenterHeatmapHeadConfig, DenseDepthHead, DenseDepthHeadConfig, DetHead,
    DetHeadConfig, DetHeadInput, DetHeadOutput, MapHead, MapHeadConfig, MapHeadInput,
    MapHeadOutput, SparseHeadCommon,
};
use crate::model_input::ModelInput;
use crate::param_init::initialize_eagerly;
use crate::temporal::{InstanceBankState, SlotState};

/// Configuration of a [`Perception`]: the model section plus resolved initial anchors.
#[derive(Debug, Clone)]
pub struct PerceptionConfig {
    /// The `[model]` section.
    pub model: ModelConfig,
    /// Anchors (from a k-means file or [`AnchorSet::default_for`]).
    pub anchors: AnchorSet,
}

/// The perception half of MomAD.
#[derive(Module, Debug)]
pub struct Perception {
    /// Image backbone.
    pub backbone: ResNet,
    /// Feature pyramid.
    pub neck: Fpn,
    /// Detection head.
    pub det: DetHead,
    /// Map head.
    pub map: MapHead,
    /// Auxiliary dense depth branch (`model.depth.enabled`; training only).
    pub depth: Option<DenseDepthHead>,
    /// Auxiliary centre heatmap branch (`model.center.enabled`; training only).
    pub center: Option<CenterHeatmapHead>,
    first_stage: usize,
    num_cameras: usize,
    image_height: usize,
    image_width: usize,
}

/// Outputs of [`Perception::forward`].
#[derive(Debug, Clone)]
pub struct PerceptionOutput {
    /// Detection outputs.
    pub det: DetHeadOutput,
    /// Map outputs.
    pub map: MapHeadOutput,
    /// The packed FPN features (stage 2 reads the front camera's coarsest level).
    pub features: FeatureMaps,
    /// Dense depth per supervised level `[B·N, 1, H_l, W_l]` (training with the branch on).
    pub depth: Option<Vec<Tensor<4>>>,
    /// Centre heatmap logits per supervised level `[B·N, 10, H_l, W_l]` (training with the
    /// branch on).
    pub center: Option<Vec<Tensor<4>>>,
}

impl PerceptionConfig {
    /// Resolves the anchors: `anchors` when given (checked against the config), the default
    /// grids otherwise.
    ///
    /// # Errors
    /// [`AnchorError::Shape`] when the file does not fit the config.
    pub fn new(model: ModelConfig, anchors: Option<&AnchorSet>) -> Result<Self, AnchorError> {
        let anchors = match anchors {
            Some(a) => {
                a.check_fits(&model)?;
                a.clone()
            }
            None => AnchorSet::default_for(&model),
        };
        Ok(Self { model, anchors })
    }

    /// The backbone configuration.
    pub fn resnet(&self) -> ResNetConfig {
        let m = &self.model;
        ResNetConfig::new(m.resnet.depth, m.norm)
            .with_width_multiplier(m.resnet.width_multiplier)
            .with_norm_groups(m.norm_groups)
    }

    /// Builds the module, with every parameter initialised eagerly from the device RNG (so
    /// `device.seed(s)` followed by `init` gives bit-identical weights).
    pub fn init(&self, device: &Device) -> Perception {
        let m = &self.model;
        let resnet = self.resnet();
        let channels = resnet.stage_channels()[m.fpn.first_stage..].to_vec();
        let perception = Perception {
            backbone: resnet.init(device),
            neck: FpnConfig::new(channels, m.embed_dims).init(device),
            det: DetHeadConfig {
                common: SparseHeadCommon::from_model(m, DenoiseTarget::Det),
                det: m.det.clone(),
                anchors: self.anchors.det.data.clone(),
            }
            .init(device),
            map: MapHeadConfig {
                common: SparseHeadCommon::from_model(m, DenoiseTarget::Map),
                map: m.map.clone(),
                anchors: self.anchors.map.data.clone(),
            }
            .init(device),
            depth: m
                .depth
                .enabled
                .then(|| DenseDepthHeadConfig::new(m.embed_dims, m.depth.levels).init(device)),
            center: m
                .center
                .enabled
                .then(|| CenterHeatmapHeadConfig::new(m.embed_dims, m.center.levels).init(device)),
            first_stage: m.fpn.first_stage,
            num_cameras: m.num_cameras,
            image_height: m.image_height,
            image_width: m.image_width,
        };
        initialize_eagerly(&perception);
        perception
    }
}

/// Checks the input tensors and per-slot vectors against the model.
fn check_input(p: &Perception, input: &ModelInput, states: usize) -> Result<(), InputError> {
    let [b, n, c, h, w] = input.images.dims();
    let expected = format!(
        "[B, {}, 3, {}, {}]",
        p.num_cameras, p.image_height, p.image_width
    );
    if n != p.num_cameras || c != 3 || h != p.image_height || w != p.image_width {
        return Err(InputError::Shape {
            what: "images",
            expected,
            got: format!("{:?}", [b, n, c, h, w]),
        });
    }
    let proj = input.projection.dims();
    if proj != [b, n, 4, 4] {
        return Err(InputError::Shape {
            what: "projection",
            expected: format!("[{b}, {n}, 4, 4]"),
            got: format!("{proj:?}"),
        });
    }
    if input.frames.len() != b {
        return Err(InputError::Shape {
            what: "frames",
            expected: b.to_string(),
            got: input.frames.len().to_string(),
        });
    }
    if let Some(seeds) = &input.noise_seeds
        && seeds.len() != b
    {
        return Err(InputError::Shape {
            what: "noise_seeds",
            expected: b.to_string(),
            got: seeds.len().to_string(),
        });
    }
    if states != b {
        return Err(InputError::StateCount { batch: b, states });
    }
    Ok(())
}

impl Perception {
    /// Image features of all cameras.
    ///
    /// # Shapes
    /// - images: `[B, N, 3, H, W]`
    /// - output levels: `[B·N, D, H_l, W_l]`, packed
    pub fn features(&self, images: Tensor<5>) -> FeatureMaps {
        let [b, n, c, h, w] = images.dims();
        let stages = self
            .backbone
            .forward(images.reshape([b * n, c, h, w]), self.first_stage);
        FeatureMaps::new(self.neck.forward(stages), b, n)
    }

    /// Runs perception and returns the outputs and every slot's new state (detached host data).
    ///
    /// # Shapes
    /// - input: see [`ModelInput`]
    /// - output: see [`PerceptionOutput`]
    ///
    /// # Errors
    /// [`InputError`] when shapes or per-slot vectors do not fit the model.
    pub fn forward(
        &self,
        input: &ModelInput,
        states: &[SlotState],
    ) -> Result<(PerceptionOutput, Vec<SlotState>), InputError> {
        check_input(self, input, states.len())?;
        let features = self.features(input.images.clone());
        let cameras = CameraGeometry {
            projection: input.projection.clone(),
            image_wh: [self.image_width as f32, self.image_height as f32],
        };
        let det_states: Vec<InstanceBankState> =
            states.iter().map(|s| s.det_bank.clone()).collect();
        let map_states: Vec<InstanceBankState> =
            states.iter().map(|s| s.map_bank.clone()).collect();
        let seeds = input.noise_seeds.as_deref();
        let det = self.det.forward(DetHeadInput {
            features: &features,
            cameras: &cameras,
            states: &det_states,
            frames: &input.frames,
            noise_seeds: seeds,
        })?;
        let map = self.map.forward(MapHeadInput {
            features: &features,
            cameras: &cameras,
            states: &map_states,
            frames: &input.frames,
            noise_seeds: seeds,
        })?;
        let new_states = states
            .iter()
            .zip(det.states.iter().zip(&map.states))
            .map(|(old, (d, m))| {
                let mut state = old.clone();
                state.det_bank = d.clone();
                state.map_bank = m.clone();
                state
            })
            .collect();
        let depth = match (&self.depth, &input.depth_focal) {
            (Some(head), Some(focal)) => Some(head.forward(&features.levels, focal)),
            _ => None,
        };
        let center = match (&self.center, &input.noise_seeds) {
            (Some(head), Some(_)) => Some(head.forward(&features.levels)),
            _ => None,
        };
        Ok((
            PerceptionOutput {
                det,
                map,
                features,
                depth,
                center,
            },
            new_states,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::synthetic_batch;
    use crate::host::to_f32;
    use crate::loss::stage_one_loss;
    use burn::module::{ModuleVisitor, Param};

    fn small_config() -> ModelConfig {
        let mut cfg = ModelConfig {
            image_height: 32,
            image_width: 88,
            ..ModelConfig::default()
        };
        cfg.det.num_anchors = 24;
        cfg.det.num_temporal = 8;
        cfg.map.num_anchors = 8;
        cfg.map.num_temporal = 3;
        cfg
    }

    fn params(model: &Perception) -> Vec<f32> {
        struct Collect(Vec<f32>);
        impl ModuleVisitor for Collect {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.0.extend(to_f32(p.val()));
            }
        }
        let mut c = Collect(Vec::new());
        model.visit(&mut c);
        c.0
    }

    #[test]
    fn forward_shapes_state_and_determinism() {
        let _rng = crate::rng_lock();
        let cfg = small_config();
        let device = Device::flex();
        let pc = PerceptionConfig::new(cfg.clone(), None).unwrap();
        device.seed(42);
        let model = pc.init(&device);
        device.seed(42);
        let again = pc.init(&device);
        assert_eq!(
            params(&model),
            params(&again),
            "seeded init must be bit-identical"
        );

        let (input, _) = synthetic_batch(&cfg, 2, 0, 1, &device);
        let states = vec![SlotState::new_group(); 2];
        let (out, new_states) = model.forward(&input, &states).unwrap();
        assert_eq!(out.det.layers.len(), cfg.det.num_layers);
        assert_eq!(out.map.layers.len(), cfg.map.num_layers);
        assert_eq!(out.det.layers[0].cls.dims(), [2, 24, 10]);
        assert_eq!(out.det.layers[2].boxes.dims(), [2, 24, 11]);
        assert_eq!(out.det.layers[1].quality.dims(), [2, 24, 2]);
        assert_eq!(
            out.map.layers[1].points.dims(),
            [2, 8, 2 * cfg.map.num_points]
        );
        assert_eq!(out.det.instance_feature.dims(), [2, 24, cfg.embed_dims]);
        assert_eq!(out.det.temporal_mask, vec![false, false]);
        let cache = new_states[0].det_bank.cache.as_ref().unwrap();
        assert_eq!(
            (cache.num, cache.feature_dims, cache.anchor_dims),
            (8, cfg.embed_dims, 11)
        );
        assert_eq!(new_states[1].map_bank.cache.as_ref().unwrap().num, 3);

        // same inputs and states → identical outputs (no hidden state, no global-RNG dropout)
        let (out2, states2) = model.forward(&input, &states).unwrap();
        assert_eq!(
            to_f32(out.det.layers[2].cls.clone()),
            to_f32(out2.det.layers[2].cls.clone())
        );
        assert_eq!(new_states, states2);

        // the next frame merges the cache: temporal slots come first
        let (input1, _) = synthetic_batch(&cfg, 2, 1, 1, &device);
        let (out1, _) = model.forward(&input1, &new_states).unwrap();
        assert_eq!(out1.det.temporal_mask, vec![true, true]);
        assert_eq!(out1.det.instance_ids[0][..8], cache.instance_ids[..]);

        // a slot's result does not depend on its neighbour: slot 0 alone (cached) equals slot 0
        // in a batch whose slot 1 starts a new group
        let mixed = vec![new_states[0].clone(), SlotState::new_group()];
        let (out_mixed, _) = model.forward(&input1, &mixed).unwrap();
        assert_eq!(out_mixed.det.temporal_mask, vec![true, false]);
        let a = to_f32(out1.det.layers[2].boxes.clone());
        let b = to_f32(out_mixed.det.layers[2].boxes.clone());
        let n = 24 * 11;
        let diff = a[..n]
            .iter()
            .zip(&b[..n])
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(
            diff < 1e-4,
            "slot 0 changed by {diff} when slot 1 lost its cache"
        );
        assert!(
            a[n..]
                .iter()
                .zip(&b[n..])
                .any(|(x, y)| (x - y).abs() > 1e-4),
            "slot 1 should differ"
        );

        // wrong state count is an error naming both numbers
        let e = model.forward(&input1, &new_states[..1]).unwrap_err();
        assert_eq!(e.to_string(), "got 1 slot states for a batch of 2");
    }

    #[test]
    fn loss_gradients_reach_every_part() {
        let _rng = crate::rng_lock();
        let cfg = small_config();
        let device = Device::flex().autodiff();
        device.seed(3);
        let model = PerceptionConfig::new(cfg.clone(), None)
            .unwrap()
            .init(&device);
        let (input, targets) = synthetic_batch(&cfg, 1, 0, 5, &device);
        let (out, _) = model.forward(&input, &[SlotState::new_group()]).unwrap();
        let loss = stage_one_loss(&out, &targets, &cfg, None).unwrap();
        let names: Vec<String> = loss.terms.iter().map(|t| t.name.clone()).collect();
        assert_eq!(names.len(), 4 * cfg.det.num_layers + 2 * cfg.map.num_layers);
        assert_eq!(names[0], "det_loss_cls_0");
        assert_eq!(
            names[4 * cfg.det.num_layers - 1],
            format!("det_loss_yns_{}", cfg.det.num_layers - 1)
        );
        assert_eq!(
            names.last().unwrap(),
            &format!("map_loss_line_{}", cfg.map.num_layers - 1)
        );
        let values = loss.values();
        let sum: f32 = values[1..].iter().map(|(_, v)| v).sum();
        assert!((values[0].1 - sum).abs() < 1e-4 * sum.abs().max(1.0));
        let grads = loss.total.backward();
        let g = |t: Tensor<2>| -> f32 {
            t.grad(&grads)
                .map(|g| g.abs().sum().into_scalar())
                .unwrap_or(0.0)
        };
        let g4 = |t: Tensor<4>| -> f32 {
            t.grad(&grads)
                .map(|g| g.abs().sum().into_scalar())
                .unwrap_or(0.0)
        };
        assert!(g4(model.backbone.stem_conv.weight.val()) > 0.0, "backbone");
        assert!(
            g(model.det.layers[0].aggregation.output_proj.weight.val()) > 0.0,
            "det aggregation"
        );
        assert!(
            g(model.det.layers[0].aggregation.weights_fc.weight.val()) > 0.0,
            "det attention weights"
        );
        assert!(
            g(model.map.bank.instance_feature.as_ref().unwrap().val()) > 0.0,
            "map instance features"
        );
        assert!(g(model.det.bank.anchor.val()) > 0.0, "det anchors");
        let kp = model.det.layers[1]
            .key_points
            .learnable_fc
            .as_ref()
            .unwrap();
        assert!(
            g(kp.weight.val()) > 0.0,
            "learnable key points (through sampling locations)"
        );
    }
}
