//! The top-level model: sparse perception (stage 1) and, in stage 2, the motion–planning head
//! with MomAD's TTM and MPI. The temporal state of every slot ([`SlotState`]) goes in and comes
//! back out of [`MomadModel::forward`]; no module holds state.

use burn::prelude::*;

use crate::anchor_set::AnchorSet;
use crate::error::InputError;
use crate::model_input::ModelInput;
pub use crate::momad_output::MomadOutput;
use crate::motion::{MotionPlanningHead, MotionPlanningHeadConfig, MotionPlanningInput};
use crate::param_init::initialize_eagerly;
use crate::perception::{Perception, PerceptionConfig};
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
    /// - output: see [`crate::PerceptionOutput`] and [`crate::motion::MotionPlanningOutput`]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::{synthetic_batch, synthetic_stage_two_targets};
    use crate::config::ModelConfig;
    use crate::host::to_f32;
    use crate::loss::stage_two_loss;
    use crate::motion::motion_planning_head::cumulative;
    use crate::planner::ttm::{match_trajectory, to_current_frame};
    use crate::planner::{MpiFusion, PlannerVariant};
    use burn::module::{ModuleVisitor, Param};
    use burn::optim::{AdamWConfig, GradientsParams};

    use crate::parity::small;

    fn build(m: &ModelConfig, p: Option<&PlannerConfig>, device: &Device, seed: u64) -> MomadModel {
        device.seed(seed);
        MomadModelConfig {
            perception: PerceptionConfig::new(m.clone(), None).unwrap(),
            planner: p.cloned(),
        }
        .init(device)
    }

    /// `frames` consecutive synthetic frames of `batch` slots (drawn once: the images come from
    /// the device RNG).
    fn frames(
        m: &ModelConfig,
        frames: usize,
        batch: usize,
        device: &Device,
    ) -> Vec<(ModelInput, crate::targets::StageOneTargets)> {
        device.seed(1234);
        (0..frames)
            .map(|f| synthetic_batch(m, batch, f, 3, device))
            .collect()
    }

    /// Runs the frames from a new group; returns the output and the state after each.
    fn stream(
        model: &MomadModel,
        inputs: &[(ModelInput, crate::targets::StageOneTargets)],
    ) -> Vec<(MomadOutput, Vec<SlotState>)> {
        let mut states = vec![SlotState::new_group(); inputs[0].0.batch_size()];
        let mut out = Vec::new();
        for (input, _) in inputs {
            let o = model.forward(input, &states).unwrap();
            states = o.states.clone();
            out.push((o, states.clone()));
        }
        out
    }

    fn host<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
        to_f32(t.clone().detach())
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn stage_two_forward_state_selection_and_predict() {
        let _rng = crate::rng_lock();
        let (m, p) = small();
        let device = Device::flex();
        let model = build(&m, Some(&p), &device, 11);
        let inputs = frames(&m, 3, 2, &device);
        let runs = stream(&model, &inputs);
        let (out, states) = &runs[2];
        let mp = out.motion_planning.as_ref().unwrap();
        let k = p.num_plan_candidates();
        assert_eq!(mp.motion.cls.dims(), [2, 24, 6]);
        assert_eq!(mp.motion.reg.dims(), [2, 24, 6, 12, 2]);
        assert_eq!(mp.plan.reg.dims(), [2, k, 6, 2]);
        let refined = mp.refined_plan.as_ref().unwrap();
        assert_eq!(refined.cls.dims(), [2, k]);
        assert_eq!(refined.status.dims(), [2, 10]);
        // the queue and the plan memory are carried; periods count the tracked frames
        let q = states[0].motion_queue.as_ref().unwrap();
        assert_eq!(
            (q.num_agents, q.history, q.feature_dims),
            (24, 2, m.embed_dims)
        );
        assert!(q.period.iter().all(|v| (1..=3).contains(v)));
        assert_eq!(q.period[24], 3, "the ego is tracked through all 3 frames");
        assert_eq!(states[0].plan.frames.len(), p.history_frames - 1);
        // the reported plan is the best MPI candidate of the command (synthetic batches: straight)
        let cls = host(&refined.cls);
        let cands = cumulative(&host(&refined.reg), 6);
        for slot in 0..2 {
            let plan = &mp.plans[slot];
            assert_eq!(plan.command, 2);
            let range = 12..18;
            let best = range.clone().fold(12, |b, i| {
                if cls[slot * k + i] > cls[slot * k + b] {
                    i
                } else {
                    b
                }
            });
            assert_eq!(plan.selected_mode, best);
            assert_eq!(plan.trajectory, cands[slot * k + best]);
            assert_eq!(
                states[slot].plan.previous.as_ref().unwrap().trajectory,
                plan.trajectory
            );
            // TTM picked the base candidate closest (Hausdorff) to the previous plan moved here
            let prev = runs[1].1[slot].plan.previous.clone().unwrap();
            let reference =
                to_current_frame(&prev.trajectory, &prev.frame, &inputs[2].0.frames[slot]);
            let base = cumulative(&host(&mp.plan.reg), 6);
            let expect =
                match_trajectory(&base[slot * k..(slot + 1) * k], &reference, p.ttm_distance);
            assert_eq!(plan.ttm_index, Some(expect));
        }
        // predict gives the same plan, boxes with motion, map elements; the stage-1 model no plan
        // (the synthetic inputs carry training noise seeds; predict drops them)
        let mut input = inputs[2].0.clone();
        input.noise_seeds = None;
        let (preds, pstates) = model
            .predict(&input, &runs[1].1, &PredictOptions::default())
            .unwrap();
        let noiseless = model.forward(&input, &runs[1].1).unwrap();
        let nmp = noiseless.motion_planning.as_ref().unwrap();
        assert_eq!(preds[0].plan.as_ref(), Some(&nmp.plans[0]));
        assert_eq!(pstates[1].plan, noiseless.states[1].plan);
        let (noisy, _) = model
            .predict(&inputs[2].0, &runs[1].1, &PredictOptions::default())
            .unwrap();
        assert_eq!(noisy, preds, "predict never adds training noise");
        let b0 = &preds[0].boxes;
        assert_eq!(b0.len(), 240, "24 anchors × 10 classes < 300");
        assert!(b0.windows(2).all(|w| w[0].score >= w[1].score));
        let f = b0[0].motion.as_ref().unwrap();
        assert_eq!(
            (f.modes.len(), f.modes[0].len(), f.scores.len()),
            (6, 12, 6)
        );
        assert_eq!(preds[0].map.len(), 24);
        let s1 = build(&m, None, &device, 11);
        let (p1, st1) = s1
            .predict(
                &input,
                &[SlotState::new_group(), SlotState::new_group()],
                &PredictOptions::default(),
            )
            .unwrap();
        assert!(p1[0].plan.is_none() && p1[0].boxes[0].motion.is_none());
        assert!(st1[0].motion_queue.is_none());
        // commands out of range are an error
        let mut bad = input.clone();
        bad.commands = vec![3, 0];
        assert!(
            model
                .forward(&bad, &runs[1].1)
                .unwrap_err()
                .to_string()
                .contains("command")
        );
    }

    #[test]
    fn new_group_resets_the_history() {
        let _rng = crate::rng_lock();
        let (m, p) = small();
        let device = Device::flex();
        let model = build(&m, Some(&p), &device, 5);
        let inputs = frames(&m, 3, 1, &device);
        let runs = stream(&model, &inputs[..2]);
        let carried = &runs[1].1[0];
        assert!(carried.motion_queue.is_some() && carried.plan.previous.is_some());
        assert_eq!(SlotState::new_group(), SlotState::default());
        let input = &inputs[2].0;
        let with_history = model.forward(input, std::slice::from_ref(carried)).unwrap();
        let reset = model.forward(input, &[SlotState::new_group()]).unwrap();
        let r = |o: &MomadOutput| {
            host(
                &o.motion_planning
                    .as_ref()
                    .unwrap()
                    .refined_plan
                    .as_ref()
                    .unwrap()
                    .cls,
            )
        };
        assert!(
            max_diff(&r(&with_history), &r(&reset)) > 1e-5,
            "history must matter"
        );
        // after a reset the queue restarts (period 1 everywhere) and the plan memory holds only
        // this frame
        let q = reset.states[0].motion_queue.as_ref().unwrap();
        assert!(q.period.iter().all(|v| *v == 1));
        assert_eq!(reset.states[0].plan.frames.len(), 1);
        // a slot reset in the middle of a stream equals the first frame of a fresh stream
        let fresh = stream(&model, &inputs[2..]);
        assert_eq!(r(&fresh[0].0), r(&reset));
        assert_eq!(fresh[0].1[0], reset.states[0]);
    }

    #[test]
    fn history_frames_change_what_the_mpi_sees() {
        let _rng = crate::rng_lock();
        let (m, p) = small();
        let device = Device::flex();
        let p3 = PlannerConfig {
            history_frames: 3,
            ..p.clone()
        };
        let model3 = build(&m, Some(&p3), &device, 9);
        let inputs = frames(&m, 4, 1, &device);
        let runs = stream(&model3, &inputs[..3]);
        let state = runs[2].1.clone();
        assert_eq!(state[0].plan.frames.len(), 2);
        let input = &inputs[3].0;
        let mut refined = Vec::new();
        let mut base = Vec::new();
        for t in 1..=3 {
            let pt = PlannerConfig {
                history_frames: t,
                ..p.clone()
            };
            let model = build(&m, Some(&pt), &device, 9);
            let o = model.forward(input, &state).unwrap();
            let mp = o.motion_planning.unwrap();
            refined.push(host(&mp.refined_plan.unwrap().cls));
            base.push(host(&mp.plan.cls));
            assert_eq!(o.states[0].plan.frames.len(), t - 1);
        }
        for (i, j) in [(0, 1), (1, 2), (0, 2)] {
            assert_eq!(base[i], base[j], "the base head does not read the history");
            assert!(
                max_diff(&refined[i], &refined[j]) > 1e-5,
                "t = {} vs t = {}",
                i + 1,
                j + 1
            );
        }
    }

    #[test]
    fn sparsedrive_reports_the_base_plan_and_add_uses_the_previous_query() {
        let _rng = crate::rng_lock();
        let (m, p) = small();
        let device = Device::flex();
        let sd = PlannerConfig {
            variant: PlannerVariant::Sparsedrive,
            ..p.clone()
        };
        let model = build(&m, Some(&sd), &device, 4);
        let head = model.motion_planning.as_ref().unwrap();
        assert!(head.interactor.is_none() && head.refined_plan_head.is_none());
        let inputs = frames(&m, 3, 1, &device);
        let runs = stream(&model, &inputs[..2]);
        let mp = runs[1].0.motion_planning.as_ref().unwrap();
        assert!(mp.refined_plan.is_none() && mp.ttm_index.is_none());
        let cls = host(&mp.plan.cls);
        let cands = cumulative(&host(&mp.plan.reg), 6);
        let best = (12..18).fold(12, |b, i| if cls[i] > cls[b] { i } else { b });
        assert_eq!(mp.plans[0].selected_mode, best);
        assert_eq!(mp.plans[0].trajectory, cands[best]);
        assert_eq!(mp.plans[0].ttm_index, None);
        // `add`: the MPI has no parameters, the history still changes the refined output
        let add = PlannerConfig {
            mpi: MpiFusion::Add,
            ..p.clone()
        };
        let model = build(&m, Some(&add), &device, 4);
        assert!(
            model
                .motion_planning
                .as_ref()
                .unwrap()
                .interactor
                .as_ref()
                .unwrap()
                .lstm
                .is_none()
        );
        let runs = stream(&model, &inputs[..2]);
        let a = model.forward(&inputs[2].0, &runs[1].1).unwrap();
        let b = model
            .forward(&inputs[2].0, &[SlotState::new_group()])
            .unwrap();
        let r = |o: &MomadOutput| {
            host(
                &o.motion_planning
                    .as_ref()
                    .unwrap()
                    .refined_plan
                    .as_ref()
                    .unwrap()
                    .reg,
            )
        };
        assert!(max_diff(&r(&a), &r(&b)) > 1e-5);
    }

    fn grad_norm<const D: usize>(p: &Param<Tensor<D>>, grads: &burn::tensor::Gradients) -> f32 {
        p.val()
            .grad(grads)
            .map(|g| g.abs().sum().into_scalar())
            .unwrap_or(0.0)
    }

    struct Collect(Vec<f32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0.extend(to_f32(p.val()));
        }
    }

    fn params<M: burn::module::Module>(m: &M) -> Vec<f32> {
        let mut c = Collect(Vec::new());
        m.visit(&mut c);
        c.0
    }

    /// The gradient norm of one weight of every part of the planner that the MPI test expects
    /// to train: the interactor, the refined plan head, motion, the ego encoder, the temporal
    /// attention, and perception through the planner's context.
    fn planner_grad_norms(
        model: &MomadModel,
        grads: &burn::tensor::Gradients,
    ) -> Vec<(&'static str, f32)> {
        let head = model.motion_planning.as_ref().unwrap();
        let mpi = head.interactor.as_ref().unwrap();
        let lstm = mpi.lstm.as_ref().unwrap();
        let attn = mpi.attention.as_ref().unwrap();
        vec![
            (
                "mpi mlp",
                grad_norm(&mpi.query_mlp.as_ref().unwrap().weight, &grads),
            ),
            (
                "lstm input gate (input)",
                grad_norm(&lstm.input_gate.input_transform.weight, &grads),
            ),
            (
                "lstm cell gate (hidden)",
                grad_norm(&lstm.cell_gate.hidden_transform.weight, &grads),
            ),
            (
                "lstm output gate (input)",
                grad_norm(&lstm.output_gate.input_transform.weight, &grads),
            ),
            ("attention query", grad_norm(&attn.query.weight, &grads)),
            ("attention key", grad_norm(&attn.key.weight, &grads)),
            ("attention value", grad_norm(&attn.value.weight, &grads)),
            ("attention output", grad_norm(&attn.output.weight, &grads)),
            (
                "refined plan reg",
                grad_norm(
                    &head.refined_plan_head.as_ref().unwrap().reg.output.weight,
                    &grads,
                ),
            ),
            (
                "refined plan cls",
                grad_norm(
                    &head.refined_plan_head.as_ref().unwrap().cls_fc.weight,
                    &grads,
                ),
            ),
            (
                "refined status",
                grad_norm(
                    &head
                        .refined_plan_head
                        .as_ref()
                        .unwrap()
                        .status
                        .output
                        .weight,
                    &grads,
                ),
            ),
            (
                "motion reg",
                grad_norm(&head.motion_refine.reg.output.weight, &grads),
            ),
            (
                "ego encoder",
                grad_norm(&head.ego_encoder.conv1.weight, &grads),
            ),
            (
                "temporal attention",
                grad_norm(&head.layers[0].temp_attention.fc_before.weight, &grads),
            ),
            (
                "perception det (through the context)",
                grad_norm(&model.perception.det.layers[0].refine.reg_fc.weight, &grads),
            ),
        ]
    }

    /// The released code re-creates its MPI at every forward, so it never trains. Here every MPI
    /// parameter gets a gradient from the refined planning loss and moves with the optimizer.
    #[test]
    fn mpi_parameters_receive_gradients_and_change() {
        let _rng = crate::rng_lock();
        let (m, p) = small();
        let p = PlannerConfig {
            history_frames: 3,
            ..p
        };
        let device = Device::flex().autodiff();
        let model = build(&m, Some(&p), &device, 21);
        let inputs = frames(&m, 3, 1, &device);
        let runs = stream(&model, &inputs[..2]);
        let (input, targets) = inputs[2].clone();
        let out = model.forward(&input, &runs[1].1).unwrap();
        let targets = synthetic_stage_two_targets(targets, &p);
        let loss = stage_two_loss(&out, &targets, &m, &p, None).unwrap();
        let names: Vec<&str> = loss.terms.iter().map(|t| t.name.as_str()).collect();
        let n1 = 4 * m.det.num_layers + 2 * m.map.num_layers;
        assert_eq!(
            &names[n1..],
            &[
                "motion_loss_cls",
                "motion_loss_reg",
                "planning_loss_cls",
                "planning_loss_reg",
                "planning_loss_status",
                "planning_loss_cls_refined",
                "planning_loss_reg_refined",
                "planning_loss_status_refined"
            ]
        );
        let v = loss.values();
        let sum: f32 = v[1..].iter().map(|(_, x)| x).sum();
        assert!((v[0].1 - sum).abs() < 1e-4 * sum.abs().max(1.0));
        assert!(v[n1 + 1..].iter().all(|(_, x)| *x > 0.0), "{v:?}");
        let grads = loss.total.backward();
        let checks = planner_grad_norms(&model, &grads);
        for (name, g) in checks {
            assert!(g > 0.0, "{name} has no gradient");
        }
        let mpi = model
            .motion_planning
            .as_ref()
            .unwrap()
            .interactor
            .as_ref()
            .unwrap();
        let before = params(mpi);
        let grads = GradientsParams::from_grads(grads, &model);
        let mut optim = AdamWConfig::new().init();
        let stepped = optim.step(1e-3, model, grads);
        let after = params(
            stepped
                .motion_planning
                .as_ref()
                .unwrap()
                .interactor
                .as_ref()
                .unwrap(),
        );
        assert_eq!(before.len(), after.len());
        let moved = before.iter().zip(&after).filter(|(a, b)| a != b).count();
        assert!(
            moved * 10 > before.len() * 9,
            "only {moved}/{} MPI values changed",
            before.len()
        );
    }

    /// Data parallelism: with global counts, the loss (and so the gradient) of a batch of two
    /// slots is the sum of the two single-slot losses.
    #[test]
    fn stage_two_loss_is_additive_over_slots_with_global_counts() {
        let _rng = crate::rng_lock();
        let (m, p) = small();
        let device = Device::flex();
        let model = build(&m, Some(&p), &device, 2);
        let (input, t1) = frames(&m, 1, 2, &device).remove(0);
        let targets = synthetic_stage_two_targets(t1, &p);
        let counts = targets.counts(m.det.num_anchors, m.map.num_anchors);
        assert_eq!(counts.samples, 2.0);
        let states = vec![SlotState::new_group(); 2];
        let both = model.forward(&input, &states).unwrap();
        let whole = stage_two_loss(&both, &targets, &m, &p, Some(counts))
            .unwrap()
            .values();
        let mut parts = vec![0.0f32; whole.len()];
        for slot in 0..2 {
            let one = ModelInput {
                images: input.images.clone().slice([slot..slot + 1]),
                projection: input.projection.clone().slice([slot..slot + 1]),
                frames: vec![input.frames[slot]],
                commands: vec![input.commands[slot]],
                noise_seeds: input.noise_seeds.as_ref().map(|s| vec![s[slot]]),
                depth_focal: None,
            };
            let t = crate::stage_two_targets::StageTwoTargets {
                stage_one: crate::targets::StageOneTargets {
                    det: vec![targets.stage_one.det[slot].clone()],
                    map: vec![targets.stage_one.map[slot].clone()],
                    depth: Vec::new(),
                    center: Vec::new(),
                },
                agents: vec![targets.agents[slot].clone()],
                ego: vec![targets.ego[slot].clone()],
            };
            let out = model.forward(&one, &[SlotState::new_group()]).unwrap();
            let v = stage_two_loss(&out, &t, &m, &p, Some(counts))
                .unwrap()
                .values();
            for (acc, (_, x)) in parts.iter_mut().zip(v) {
                *acc += x;
            }
        }
        for ((name, w), part) in whole.iter().zip(&parts) {
            assert!(
                (w - part).abs() <= 1e-4 * w.abs().max(1e-2),
                "{name}: {w} vs {part}"
            );
        }
    }
}
