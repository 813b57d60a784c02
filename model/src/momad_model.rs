//! The top-level model: sparse perception (stage 1) and, in stage 2, the motion–planning head
//! with MomAD's TTM and MPI. The temporal state of every slot ([`SlotState`]) goes in and comes
//! back out of [`MomadModel::forward`]; no module holds state.

use burn::prelude::*;

use crate::anchor_set::AnchorSet;
use crate::error::InputError;
use crate::model_input::ModelInput;
use crate::motion::{
    MotionPlanningHead, MotionPlanningHeadConfig, MotionPlanningInput, MotionPlanningOutput,
};
use crate::param_init::initialize_eagerly;
use crate::perception::{Perception, PerceptionConfig, PerceptionOutput};
use crate::planner::PlannerConfig;
use crate::prediction::{FramePrediction, PredictOptions, decode_frames};
use crate::temporal::SlotState;

/// Configuration of a [`MomadModel`].
#[derive(Debug, Clone)]
pub struct MomadModelConfig {
    /// Perception (the model section and the resolved anchors).
    pub perception: PerceptionConfig,
    /// The planner section: `None` builds a stage-1 (perception-only) model.
    pub planner: Option<PlannerConfig>,
}

/// MomAD.
#[derive(Module, Debug)]
pub struct MomadModel {
    /// Sparse perception.
    pub perception: Perception,
    /// Motion prediction and planning (stage 2).
    pub motion_planning: Option<MotionPlanningHead>,
}

/// Outputs of [`MomadModel::forward`].
#[derive(Debug, Clone)]
pub struct MomadOutput {
    /// Perception outputs.
    pub perception: PerceptionOutput,
    /// Motion and planning outputs (stage 2).
    pub motion_planning: Option<MotionPlanningOutput>,
    /// New temporal state per slot (detached host data).
    pub states: Vec<SlotState>,
}

impl MomadModelConfig {
    /// A perception-only (stage-1) model.
    pub fn stage_one(perception: PerceptionConfig) -> Self {
        Self {
            perception,
            planner: None,
        }
    }

    /// Builds the model; perception parameters are created first, in the same order as a
    /// stage-1 model, so a seeded stage-2 model starts from the same perception weights.
    pub fn init(&self, device: &Device) -> MomadModel {
        let perception = self.perception.init(device);
        let motion_planning = self.planner.as_ref().map(|planner| {
            let anchors: &AnchorSet = &self.perception.anchors;
            let head = MotionPlanningHeadConfig {
                model: self.perception.model.clone(),
                planner: planner.clone(),
                motion_anchors: anchors.motion.data.clone(),
                plan_anchors: anchors.plan.data.clone(),
            }
            .init(device);
            initialize_eagerly(&head);
            head
        });
        MomadModel {
            perception,
            motion_planning,
        }
    }
}

impl MomadModel {
    /// One forward pass over a batch of slots. In stage 2 the plan selected for every slot
    /// (with `planner.collision_rescore`) is stored in its new state for the next frame's TTM.
    ///
    /// # Shapes
    /// - input: see [`ModelInput`]
    /// - output: see [`PerceptionOutput`] and [`MotionPlanningOutput`]
    ///
    /// # Errors
    /// [`InputError`] when shapes, commands or per-slot states do not fit the model.
    pub fn forward(
        &self,
        input: &ModelInput,
        states: &[SlotState],
    ) -> Result<MomadOutput, InputError> {
        let rescore = self
            .motion_planning
            .as_ref()
            .is_some_and(|h| h.planner().collision_rescore);
        self.run(input, states, rescore)
    }

    /// Predictions for evaluation: a forward pass without training noise, decoded into plain
    /// data ([`FramePrediction`]), and the new slot states. Feed the states to the next frame of
    /// the same sequence exactly as in training (the TTM reference is the previous predicted
    /// plan); use [`SlotState::new_group`] at a new sequence. Stage-1 models predict
    /// `plan: None`. Meant for a plain (non-autodiff) device.
    ///
    /// # Errors
    /// [`InputError`] when shapes, commands or per-slot states do not fit the model.
    pub fn predict(
        &self,
        input: &ModelInput,
        states: &[SlotState],
        opts: &PredictOptions,
    ) -> Result<(Vec<FramePrediction>, Vec<SlotState>), InputError> {
        let mut input = input.clone();
        input.noise_seeds = None;
        let out = self.run(&input, states, opts.collision_rescore)?;
        let frames = decode_frames(&out, opts);
        Ok((frames, out.states))
    }

    fn run(
        &self,
        input: &ModelInput,
        states: &[SlotState],
        collision_rescore: bool,
    ) -> Result<MomadOutput, InputError> {
        let (perception, mut new_states) = self.perception.forward(input, states)?;
        let motion_planning = match &self.motion_planning {
            Some(head) => {
                let out = head.forward(MotionPlanningInput {
                    det: &perception.det,
                    map: &perception.map,
                    features: &perception.features,
                    anchor_encoder: &self.perception.det.anchor_encoder,
                    frames: &input.frames,
                    commands: &input.commands,
                    states,
                    collision_rescore,
                })?;
                for (state, (queue, plan)) in new_states
                    .iter_mut()
                    .zip(out.queues.iter().zip(&out.plan_memory))
                {
                    state.motion_queue = Some(queue.clone());
                    state.plan = plan.clone();
                }
                Some(out)
            }
            None => None,
        };
        Ok(MomadOutput {
            perception,
            motion_planning,
            states: new_states,
        })
    }
}
