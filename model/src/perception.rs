//! Sparse perception: ResNet + FPN on all cameras, then the detection and map heads.
//!
//! Dimension legend: B batch, N cameras, H×W input size, D embedding.

use burn::prelude::*;

use crate::anchor_set::AnchorSet;
use crate::backbone::{Fpn, FpnConfig, ResNet, ResNetConfig};
use crate::config::ModelConfig;
use crate::dfa::{CameraGeometry, FeatureMaps};
use crate::error::{AnchorError, InputError};
use crate::head::{DetHead, DetHeadConfig, DetHeadInput, DetHeadOutput, MapHead, MapHeadConfig, MapHeadInput, MapHeadOutput};
use crate::model_input::ModelInput;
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

    /// Builds the module.
    pub fn init(&self, device: &Device) -> Perception {
        let m = &self.model;
        let resnet = self.resnet();
        let channels = resnet.stage_channels()[m.fpn.first_stage..].to_vec();
        Perception {
            backbone: resnet.init(device),
            neck: FpnConfig::new(channels, m.embed_dims).init(device),
            det: DetHeadConfig { model: m.clone(), anchors: self.anchors.det.data.clone() }.init(device),
            map: MapHeadConfig { model: m.clone(), anchors: self.anchors.map.data.clone() }.init(device),
            first_stage: m.fpn.first_stage,
            num_cameras: m.num_cameras,
            image_height: m.image_height,
            image_width: m.image_width,
        }
    }
}

/// Checks the input tensors and per-slot vectors against the model.
fn check_input(p: &Perception, input: &ModelInput, states: usize) -> Result<(), InputError> {
    let [b, n, c, h, w] = input.images.dims();
    let expected = format!("[B, {}, 3, {}, {}]", p.num_cameras, p.image_height, p.image_width);
    if n != p.num_cameras || c != 3 || h != p.image_height || w != p.image_width {
        return Err(InputError::Shape { what: "images", expected, got: format!("{:?}", [b, n, c, h, w]) });
    }
    let proj = input.projection.dims();
    if proj != [b, n, 4, 4] {
        return Err(InputError::Shape { what: "projection", expected: format!("[{b}, {n}, 4, 4]"), got: format!("{proj:?}") });
    }
    if input.frames.len() != b {
        return Err(InputError::Shape { what: "frames", expected: b.to_string(), got: input.frames.len().to_string() });
    }
    if let Some(seeds) = &input.noise_seeds {
        if seeds.len() != b {
            return Err(InputError::Shape { what: "noise_seeds", expected: b.to_string(), got: seeds.len().to_string() });
        }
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
        let stages = self.backbone.forward(images.reshape([b * n, c, h, w]), self.first_stage);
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
    pub fn forward(&self, input: &ModelInput, states: &[SlotState]) -> Result<(PerceptionOutput, Vec<SlotState>), InputError> {
        check_input(self, input, states.len())?;
        let features = self.features(input.images.clone());
        let cameras = CameraGeometry {
            projection: input.projection.clone(),
            image_wh: [self.image_width as f32, self.image_height as f32],
        };
        let det_states: Vec<InstanceBankState> = states.iter().map(|s| s.det_bank.clone()).collect();
        let map_states: Vec<InstanceBankState> = states.iter().map(|s| s.map_bank.clone()).collect();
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
        Ok((PerceptionOutput { det, map, features }, new_states))
    }
}
