//! The motion–planning head (spec §1.6) with MomAD's momentum-aware planning (paper §3):
//!
//! 1. context: the top-k detections and map elements by confidence (features not detached);
//! 2. the ego instance: [`EgoFeatureEncoder`] on CAM_FRONT's stride-32 level; the fixed ego
//!    anchor with the previous predicted forward speed as `vy` (or, with
//!    [`EgoVelocity::EgoMotion`], the pose displacement over the last frame), embedded by the
//!    detection head's anchor encoder;
//! 3. the instance memory queue ([`super::instance_queue`]), its anchors moved into the
//!    current frame; the `temp_gnn` values are the queue features, or with
//!    [`crate::planner::QueueValues::FeatureAndAnchor`] features plus anchor embeddings (so
//!    the ego's aligned past positions, i.e. its speed, reach the plan queries);
//! 4. mode queries: the k-means motion anchors of each agent's class rotated by its heading and
//!    the plan anchors (command-major, K = commands × modes), their endpoints through the sine
//!    embedding and a [`ModeQueryEncoder`];
//! 5. `num_layers` × [`MotionPlanningLayer`] over the agents and the ego;
//! 6. refinement: motion trajectories and scores, the base plan trajectories (by default each
//!    candidate is its anchor plus regressed residuals, [`PlanAnchoring::Residual`]), scores and
//!    ego status;
//! 7. MomAD: Topological Trajectory Matching picks `k*` among the base head's K candidates
//!    against the previous selected plan moved into this frame; the interactor enriches the
//!    selected query `Q*_t = plan_query[k*]` with the stored plan queries (paper Eq. 4–5); the
//!    MPI plan head regenerates the K trajectories, scores and ego status from
//!    `plan_query + Q̃*` (and the ego status from `ego + Q̃*`);
//! 8. selection: the reported head's best candidate of the current command (optionally
//!    collision-rescored); it becomes the next frame's TTM reference.
//!
//! Dimension legend: B batch, A agents (det anchors), N = A + 1 instances, M motion modes,
//! Tm motion steps, K plan candidates, T ego steps, D embedding, L queue length, Kd/Km context.

use burn::prelude::*;

use super::ego_encoder::{EgoFeatureEncoder, EgoFeatureEncoderConfig};
use super::instance_queue::{QueueHistory, QueueShape, advance, gather_history, padding_mask};
use super::mode_query_encoder::{ModeQueryEncoder, ModeQueryEncoderConfig};
use super::motion_planning_layer::{
    MotionPlanningContext, MotionPlanningLayer, MotionPlanningLayerConfig, queue_values,
};
use super::motion_refinement::{MotionPrediction, MotionRefinement, MotionRefinementConfig};
use super::sine_embedding::sine_embedding;
use crate::config::{BOX_STATE_DIMS, ModelConfig, NUM_DET_CLASSES, NUM_MAP_CLASSES};
use crate::dfa::FeatureMaps;
use crate::error::InputError;
use crate::frame_meta::FrameMeta;
use crate::head::{
    BoxAnchorEncoder, BoxPrediction, DetHeadOutput, MapHeadOutput, PolylinePrediction,
};
use crate::host::{from_f32, from_i64, to_f32};
use crate::planner::collision_rescore::{agent_tracks, candidate_collisions, select_candidate};
use crate::planner::planner_config::{EgoVelocity, PlanAnchoring, PlannerConfig, PlannerVariant};
use crate::planner::ttm::{match_trajectory, to_current_frame};
use crate::planner::{
    MomentumPlanningInteractor, MomentumPlanningInteractorConfig, PlanHead, PlanHeadConfig,
    PlanHeadOutput, PlanHistory,
};
use crate::planner::{PlanMemory, PlanQueries, PreviousPlan, pack_plan_history};
use crate::prediction::PlanPrediction;
use crate::temporal::instance_bank::top_k;
use crate::temporal::{MotionQueueState, SlotState};

/// The fixed ego anchor `[x, y, z, ln l, ln w, ln h, sin, cos, vx, vy, vz]`: at the lidar,
/// heading +y, the reference's 4.08 × 1.73 × 1.56 m box (`vy` is set per frame).
pub const EGO_ANCHOR: [f32; BOX_STATE_DIMS] = [
    0.0,
    0.5,
    -1.06,
    1.406_097,
    0.548_121_6,
    0.444_685_8,
    1.0,
    0.0,
    0.0,
    0.0,
    0.0,
];
/// Index of the forward speed in the ego status.
pub const EGO_STATUS_FORWARD_SPEED: usize = 6;
/// Index of `vx` in a box state.
pub const BOX_VX: usize = 8;
/// Index of `vy` in a box state.
pub const BOX_VY: usize = 9;

/// The ego's velocity `(vx, vy)` (m/s, current lidar frame) over the last frame from the poses
/// alone: the previous lidar origin moved into the current frame is `t`, so `v = −t / Δt`.
/// `None` when the frames are not in time order.
pub fn ego_motion_velocity(prev: &FrameMeta, cur: &FrameMeta) -> Option<[f32; 2]> {
    let dt = (cur.timestamp_us - prev.timestamp_us) as f64 * 1e-6;
    if dt <= 0.0 {
        return None;
    }
    let m = crate::frame_meta::prev_to_current(prev, cur);
    Some([(-m[0][3] / dt) as f32, (-m[1][3] / dt) as f32])
}

/// Configuration of a [`MotionPlanningHead`].
#[derive(Debug, Clone)]
pub struct MotionPlanningHeadConfig {
    /// The model section (widths, heads, dropout, norm).
    pub model: ModelConfig,
    /// The planner section.
    pub planner: PlannerConfig,
    /// Motion anchors `[10, M, Tm, 2]` row-major (agent frame, cumulative).
    pub motion_anchors: Vec<f32>,
    /// Plan anchors `[commands, modes, Ta, 2]` row-major (lidar frame, cumulative); only the
    /// endpoints enter the mode queries, so `Ta` may differ from the ego steps T.
    pub plan_anchors: Vec<f32>,
}

#[derive(Debug, Clone)]
struct HeadSettings {
    planner: PlannerConfig,
    /// Motion anchor endpoints `[10 · M]` in the agent frame.
    motion_ends: Vec<[f32; 2]>,
    /// Sine embedding of the plan anchor endpoints, `[K, D]`.
    plan_embedding: Vec<f32>,
    /// Plan anchors over the T ego steps (`Some` for residual anchoring): per-step offsets and
    /// cumulative positions, both `[K, T, 2]`.
    plan_residual: Option<(Vec<f32>, Vec<f32>)>,
}

/// Plan anchors `[K, Ta, 2]` (cumulative) over `t` steps, as per-step offsets and cumulative
/// positions `[K, t, 2]`: cut to `t`, or extended past `Ta` at the last step's offset (constant
/// velocity).
pub fn plan_anchor_steps(anchors: &[f32], k: usize, t: usize) -> (Vec<f32>, Vec<f32>) {
    let ta = anchors.len() / (2 * k).max(1);
    let (mut offsets, mut positions) =
        (Vec::with_capacity(k * t * 2), Vec::with_capacity(k * t * 2));
    for mode in anchors.chunks_exact(ta * 2) {
        let mut prev = [0.0f32; 2];
        let mut last = [0.0f32; 2];
        for step in 0..t {
            let o = if step < ta {
                let p = [mode[step * 2], mode[step * 2 + 1]];
                let o = [p[0] - prev[0], p[1] - prev[1]];
                last = o;
                o
            } else {
                last
            };
            prev = [prev[0] + o[0], prev[1] + o[1]];
            offsets.extend_from_slice(&o);
            positions.extend_from_slice(&prev);
        }
    }
    (offsets, positions)
}

/// The head.
#[derive(Module, Debug)]
pub struct MotionPlanningHead {
    /// Ego feature from the front camera.
    pub ego_encoder: EgoFeatureEncoder,
    /// Motion mode queries.
    pub motion_query: ModeQueryEncoder,
    /// Plan mode queries.
    pub plan_query: ModeQueryEncoder,
    /// Decoder layers.
    pub layers: Vec<MotionPlanningLayer>,
    /// Motion refinement.
    pub motion_refine: MotionRefinement,
    /// The base (SparseDrive) plan head.
    pub plan_head: PlanHead,
    /// MomAD's Momentum Planning Interactor (momad variant).
    pub interactor: Option<MomentumPlanningInteractor>,
    /// MomAD's plan head on the enriched query (momad variant); its output is reported.
    pub refined_plan_head: Option<PlanHead>,
    #[module(skip)]
    settings: HeadSettings,
}

/// Inputs of [`MotionPlanningHead::forward`].
#[derive(Debug, Clone)]
pub struct MotionPlanningInput<'a> {
    /// Detection outputs.
    pub det: &'a DetHeadOutput,
    /// Map outputs.
    pub map: &'a MapHeadOutput,
    /// Packed image features (the front camera's last level is read).
    pub features: &'a FeatureMaps,
    /// The detection head's anchor encoder (shared weights).
    pub anchor_encoder: &'a BoxAnchorEncoder,
    /// Time and pose per slot.
    pub frames: &'a [FrameMeta],
    /// Driving command per slot.
    pub commands: &'a [usize],
    /// Temporal state per slot (its queue and plan memory are read).
    pub states: &'a [SlotState],
    /// Collision-aware rescoring of the selection.
    pub collision_rescore: bool,
}

/// Outputs of [`MotionPlanningHead::forward`].
#[derive(Debug, Clone)]
pub struct MotionPlanningOutput {
    /// Motion predictions.
    pub motion: MotionPrediction,
    /// The base plan head.
    pub plan: PlanHeadOutput,
    /// The MPI plan head (momad variant).
    pub refined_plan: Option<PlanHeadOutput>,
    /// TTM's `k*` per slot (momad variant).
    pub ttm_index: Option<Vec<usize>>,
    /// The reported plan of every slot.
    pub plans: Vec<PlanPrediction>,
    /// New queue state per slot.
    pub queues: Vec<MotionQueueState>,
    /// New plan memory per slot.
    pub plan_memory: Vec<PlanMemory>,
}

impl MotionPlanningOutput {
    /// The head whose output is reported: the MPI head (momad) or the base head.
    pub fn reported(&self) -> &PlanHeadOutput {
        self.refined_plan.as_ref().unwrap_or(&self.plan)
    }
}

fn endpoints(anchors: &[f32], groups: usize, steps: usize) -> Vec<[f32; 2]> {
    (0..groups)
        .map(|g| {
            let i = (g * steps + steps - 1) * 2;
            [anchors[i], anchors[i + 1]]
        })
        .collect()
}

impl MotionPlanningHeadConfig {
    /// Builds the head.
    ///
    /// # Panics
    /// If the anchors do not have `10 · M · Tm · 2` / `K · Ta · 2` values (the caller builds
    /// them from a validated [`crate::AnchorSet`]).
    pub fn init(&self, device: &Device) -> MotionPlanningHead {
        let m = &self.model;
        let p = &self.planner;
        let d = m.embed_dims;
        let k = p.num_plan_candidates();
        let motion_groups = NUM_DET_CLASSES * p.motion_modes;
        assert_eq!(
            self.motion_anchors.len(),
            motion_groups * p.agent_future_steps * 2,
            "motion anchors"
        );
        assert!(
            !self.plan_anchors.is_empty() && self.plan_anchors.len().is_multiple_of(2 * k),
            "plan anchors"
        );
        let plan_steps = self.plan_anchors.len() / (2 * k);
        let plan_ends = endpoints(&self.plan_anchors, k, plan_steps);
        let momad = p.variant == PlannerVariant::Momad;
        let plan_head = |groups| {
            PlanHeadConfig::new(d, p.ego_future_steps)
                .with_cls_groups(groups)
                .init(device)
        };
        MotionPlanningHead {
            ego_encoder: EgoFeatureEncoderConfig::new(d, m.norm)
                .with_norm_groups(m.norm_groups)
                .init(device),
            motion_query: ModeQueryEncoderConfig::new(d).init(device),
            plan_query: ModeQueryEncoderConfig::new(d).init(device),
            layers: (0..p.num_layers)
                .map(|_| {
                    MotionPlanningLayerConfig::new(d, m.num_heads, p.ffn_dims)
                        .with_dropout(m.attention_dropout)
                        .init(device)
                })
                .collect(),
            motion_refine: MotionRefinementConfig::new(d, p.agent_future_steps).init(device),
            plan_head: plan_head(2),
            interactor: momad.then(|| {
                MomentumPlanningInteractorConfig::new(d, m.num_heads, p.mpi)
                    .with_dropout(m.attention_dropout)
                    .init(device)
            }),
            refined_plan_head: momad.then(|| plan_head(1)),
            settings: HeadSettings {
                planner: p.clone(),
                motion_ends: endpoints(&self.motion_anchors, motion_groups, p.agent_future_steps),
                plan_embedding: sine_embedding(&plan_ends, d),
                plan_residual: (p.plan_anchoring == PlanAnchoring::Residual)
                    .then(|| plan_anchor_steps(&self.plan_anchors, k, p.ego_future_steps)),
            },
        }
    }
}

/// Max-class sigmoid and argmax class of every row of `[rows, classes]` logits.
fn confidence_and_class(logits: &[f32], classes: usize) -> (Vec<f32>, Vec<usize>) {
    logits
        .chunks_exact(classes)
        .map(|row| {
            let (c, v) = row
                .iter()
                .enumerate()
                .fold(
                    (0, f32::NEG_INFINITY),
                    |b, (i, v)| if *v > b.1 { (i, *v) } else { b },
                );
            (1.0 / (1.0 + (-v).exp()), c)
        })
        .unzip()
}

/// Cumulative positions of `[rows, steps, 2]` offsets, one trajectory per row.
pub fn cumulative(offsets: &[f32], steps: usize) -> Vec<Vec<[f32; 2]>> {
    offsets
        .chunks_exact(steps * 2)
        .map(|row| {
            let mut p = [0.0f32; 2];
            row.chunks_exact(2)
                .map(|o| {
                    p[0] += o[0];
                    p[1] += o[1];
                    p
                })
                .collect()
        })
        .collect()
}

/// Gathers `k` rows per slot of `[B, R, D]` at host indices `[B·k]`.
fn gather_rows(x: Tensor<3>, index: Vec<i64>, k: usize) -> Tensor<3> {
    let [b, _, d] = x.dims();
    let device = x.device();
    x.gather(1, from_i64(index, [b, k, 1], &device).expand([b, k, d]))
}

/// The top-k detections and map elements the instances attend to (`gnn` and `cross_gnn`), with
/// the last detection layer's boxes, confidences and classes on the host.
struct PlanningContext {
    /// The last detection layer on the host.
    det: DetContextHost,
    /// Top-k detection features and positional embeddings `[B, kd, D]`.
    ctx_feature: Tensor<3>,
    ctx_pos: Tensor<3>,
    /// Top-k map features and positional embeddings `[B, km, D]`.
    map_feature: Tensor<3>,
    map_pos: Tensor<3>,
}

/// Selects the planning context (spec §1.6 step 1) from the last detection and map decoder
/// layers (`last`, `map_last`).
fn select_context(
    (det, last): (&DetHeadOutput, &BoxPrediction),
    (map, map_last): (&MapHeadOutput, &PolylinePrediction),
    p: &PlannerConfig,
) -> PlanningContext {
    let [b, a, _] = det.instance_feature.dims();
    let det_cls = to_f32(last.cls.clone().detach());
    let det_boxes = to_f32(last.boxes.clone().detach());
    let (det_conf, det_label) = confidence_and_class(&det_cls, NUM_DET_CLASSES);
    let kd = p.num_det_context.min(a);
    let det_index: Vec<i64> = (0..b)
        .flat_map(|slot| top_k(&det_conf[slot * a..(slot + 1) * a], kd))
        .map(|i| i as i64)
        .collect();
    let ctx_feature = gather_rows(det.instance_feature.clone(), det_index.clone(), kd);
    let ctx_pos = gather_rows(det.anchor_embed.clone(), det_index, kd);
    let am = map.instance_feature.dims()[1];
    let (map_conf, _) =
        confidence_and_class(&to_f32(map_last.cls.clone().detach()), NUM_MAP_CLASSES);
    let km = p.num_map_context.min(am);
    let map_index: Vec<i64> = (0..b)
        .flat_map(|slot| top_k(&map_conf[slot * am..(slot + 1) * am], km))
        .map(|i| i as i64)
        .collect();
    let map_feature = gather_rows(map.instance_feature.clone(), map_index.clone(), km);
    let map_pos = gather_rows(map.anchor_embed.clone(), map_index, km);
    PlanningContext {
        det: DetContextHost {
            boxes: det_boxes,
            conf: det_conf,
            label: det_label,
        },
        ctx_feature,
        ctx_pos,
        map_feature,
        map_pos,
    }
}

/// The ego anchor of every slot, row-major `[B, 11]`: [`EGO_ANCHOR`] with the velocity the
/// configured source gives (the previous frame's predicted forward speed, or the pose
/// displacement), where the slot continues its sequence.
fn ego_anchors(
    ego_velocity: EgoVelocity,
    states: &[SlotState],
    continues: &[bool],
    frames: &[FrameMeta],
) -> Vec<f32> {
    let mut ego_anchor_host = Vec::with_capacity(states.len() * BOX_STATE_DIMS);
    for (slot, state) in states.iter().enumerate() {
        let mut anchor = EGO_ANCHOR;
        if continues[slot]
            && let Some(prev) = &state.plan.previous
        {
            match ego_velocity {
                EgoVelocity::Predicted => {
                    if let Some(v) = prev.ego_status.get(EGO_STATUS_FORWARD_SPEED) {
                        anchor[BOX_VY] = *v;
                    }
                }
                EgoVelocity::EgoMotion => {
                    if let Some([vx, vy]) = ego_motion_velocity(&prev.frame, &frames[slot]) {
                        anchor[BOX_VX] = vx;
                        anchor[BOX_VY] = vy;
                    }
                }
            }
        }
        ego_anchor_host.extend_from_slice(&anchor);
    }
    ego_anchor_host
}

/// The last detection layer of every slot on the host.
struct DetContextHost {
    /// Boxes `[B·A, 11]`.
    boxes: Vec<f32>,
    /// Max-class confidence `[B·A]`.
    conf: Vec<f32>,
    /// Arg-max class `[B·A]`.
    label: Vec<usize>,
}

/// Checks the batch against the model and returns the last detection and map decoder layers.
fn check_input<'a>(
    input: &MotionPlanningInput<'a>,
    num_commands: usize,
) -> Result<(&'a BoxPrediction, &'a PolylinePrediction), InputError> {
    let b = input.frames.len();
    if input.commands.len() != b || input.states.len() != b {
        return Err(InputError::Shape {
            what: "commands and states",
            expected: b.to_string(),
            got: format!(
                "{} commands, {} states",
                input.commands.len(),
                input.states.len()
            ),
        });
    }
    if let Some(c) = input.commands.iter().find(|c| **c >= num_commands) {
        return Err(InputError::Shape {
            what: "command",
            expected: format!("< {num_commands}"),
            got: c.to_string(),
        });
    }
    let (Some(last), Some(map_last)) = (input.det.layers.last(), input.map.layers.last()) else {
        return Err(InputError::Shape {
            what: "decoder layers",
            expected: "≥ 1 det and map layer".into(),
            got: "none".into(),
        });
    };
    Ok((last, map_last))
}

/// The ego instance of step 2.
struct EgoInstance {
    /// Ego feature `[B, 1, D]`.
    feature: Tensor<3>,
    /// Ego anchors on the host `[B·11]`.
    anchor_host: Vec<f32>,
    /// Ego anchors `[B, 1, 11]`.
    anchor: Tensor<3>,
    /// Their embedding `[B, 1, D]`.
    pos: Tensor<3>,
}

/// The instance memory queue of step 3: the stored history and the attention inputs.
struct QueueInputs {
    /// The stored entries moved into the current frame.
    history: QueueHistory,
    /// Features `[B·N, L, D]` (history, then the current detached features).
    feature: Tensor<3>,
    /// Anchor embeddings `[B·N, L, D]`.
    pos: Tensor<3>,
    /// True where an entry is padding `[B·N, L]`.
    padding: Tensor<2, Bool>,
}

/// Step 3: the queue of every instance (the detections' tracked history and the ego's) with
/// the current frame appended.
fn memory_queue(
    input: &MotionPlanningInput<'_>,
    last: &BoxPrediction,
    ego: &EgoInstance,
    continues: &[bool],
    shape: QueueShape,
    tracking_threshold: f32,
) -> Result<QueueInputs, InputError> {
    let det = input.det;
    let b = input.frames.len();
    let (n, d) = (shape.rows(), shape.dims);
    let device = det.instance_feature.device();
    let (hq, l) = (shape.history, shape.length());
    let queue_states: Vec<Option<&MotionQueueState>> = input
        .states
        .iter()
        .map(|st| st.motion_queue.as_ref())
        .collect();
    let history = gather_history(
        &queue_states,
        &det.instance_ids,
        continues,
        input.frames,
        shape,
        tracking_threshold,
    )?;
    let current_feature = Tensor::cat(
        vec![
            det.instance_feature.clone().detach(),
            ego.feature.clone().detach(),
        ],
        1,
    );
    let current_anchor = Tensor::cat(vec![last.boxes.clone().detach(), ego.anchor.clone()], 1);
    let feature = Tensor::cat(
        vec![
            from_f32(history.features.clone(), [b, n, hq, d], &device),
            current_feature.reshape([b, n, 1, d]),
        ],
        2,
    )
    .reshape([b * n, l, d]);
    let queue_anchor = Tensor::cat(
        vec![
            from_f32(history.anchors.clone(), [b, n, hq, BOX_STATE_DIMS], &device),
            current_anchor.reshape([b, n, 1, BOX_STATE_DIMS]),
        ],
        2,
    )
    .reshape([b, n * l, BOX_STATE_DIMS]);
    let pos = input
        .anchor_encoder
        .forward(queue_anchor)
        .reshape([b * n, l, d]);
    let padding: Vec<f32> = padding_mask(&history.period, l)
        .into_iter()
        .map(|m| f32::from(u8::from(m)))
        .collect();
    let padding = from_f32(padding, [b * n, l], &device).equal_elem(1.0);
    Ok(QueueInputs {
        history,
        feature,
        pos,
        padding,
    })
}

/// The refined queries of step 5.
struct RefinedQueries {
    /// Motion trajectories and scores.
    motion: MotionPrediction,
    /// Plan queries `[B, K, D]`.
    plan_query: Tensor<3>,
    /// The plan heads' ego-status input `[B, D]`.
    ego_status_input: Tensor<2>,
}

/// The base plan head on the host: logits `[B·K]`, candidates `B·K × [T][x, y]`, queries
/// `[B·K·D]` (what the plan memory stores).
struct BasePlan {
    cls: Vec<f32>,
    candidates: Vec<Vec<[f32; 2]>>,
    query: Vec<f32>,
}

/// What step 7 reads besides the input.
struct SlotInputs<'a> {
    det: &'a DetContextHost,
    continues: &'a [bool],
    ego_anchor: &'a [f32],
    history: &'a QueueHistory,
    shape: QueueShape,
    /// Decoded instance features `[B·N·D]`.
    refined_feature: Vec<f32>,
    motion: &'a MotionPrediction,
    /// The reported head (MPI head for momad, else the base head).
    reported: &'a PlanHeadOutput,
    /// Whether `reported` is the MPI head.
    refined: bool,
    ttm_index: Option<&'a [usize]>,
}

/// A slot's plan memory after this frame: the newest `stored` frames of plan queries (MomAD
/// only, i.e. `refined`; a sequence start, `!continues`, drops the older ones) and the plan
/// just selected, the next frame's TTM reference.
fn next_plan_memory(
    memory: &PlanMemory,
    (refined, continues): (bool, bool),
    stored: usize,
    current: PlanQueries,
    previous: PreviousPlan,
) -> PlanMemory {
    let mut frames = Vec::new();
    if refined && stored > 0 {
        if continues {
            frames.clone_from(&memory.frames);
        }
        frames.push(current);
    }
    let excess = frames.len().saturating_sub(stored);
    frames.drain(..excess);
    PlanMemory {
        frames,
        previous: Some(previous),
    }
}

/// What step 7 gives per slot.
struct SlotOutputs {
    plans: Vec<PlanPrediction>,
    queues: Vec<MotionQueueState>,
    memory: Vec<PlanMemory>,
}

impl HeadSettings {
    /// Plan head outputs as anchor + residual when the plan anchoring is residual.
    fn anchored(&self, out: PlanHeadOutput) -> PlanHeadOutput {
        match &self.plan_residual {
            Some((offsets, positions)) => out.anchored(offsets, positions),
            None => out,
        }
    }
}

impl MotionPlanningHead {
    /// The planner section the head was built with.
    pub fn planner(&self) -> &PlannerConfig {
        &self.settings.planner
    }

    /// MomAD (paper §3): TTM matches each slot's candidates to its previous plan, the Momentum
    /// Planning Interactor enriches the matched plan query with the plan memory, and the refined
    /// plan head predicts again. `(None, None)` without the interactor (SparseDrive).
    ///
    /// # Shapes
    /// - plan_query `[B, K, D]`, ego_status_input `[B, D]`, base_candidates `B·K × [T][x, y]`
    ///
    /// # Errors
    /// [`InputError`] when a slot's plan memory does not fit the model.
    fn momad_branch(
        &self,
        input: &MotionPlanningInput<'_>,
        continues: &[bool],
        plan_query: &Tensor<3>,
        ego_status_input: Tensor<2>,
        base_candidates: &[Vec<[f32; 2]>],
        anchor: &dyn Fn(PlanHeadOutput) -> PlanHeadOutput,
    ) -> Result<(Option<PlanHeadOutput>, Option<Vec<usize>>), InputError> {
        let (Some(mpi), Some(head)) = (&self.interactor, &self.refined_plan_head) else {
            return Ok((None, None));
        };
        let p = &self.settings.planner;
        let [b, k, d] = plan_query.dims();
        let t = p.ego_future_steps;
        let device = plan_query.device();
        let mut ks = Vec::with_capacity(b);
        for (slot, state) in input.states.iter().enumerate() {
            let reference = match (&state.plan.previous, continues[slot]) {
                (Some(prev), true) => {
                    to_current_frame(&prev.trajectory, &prev.frame, &input.frames[slot])
                }
                _ => vec![[0.0; 2]; t],
            };
            ks.push(match_trajectory(
                &base_candidates[slot * k..(slot + 1) * k],
                &reference,
                p.ttm_distance,
            ));
        }
        let selected = gather_rows(
            plan_query.clone(),
            ks.iter().map(|v| *v as i64).collect(),
            1,
        )
        .reshape([b, d]);
        let memories: Vec<&PlanMemory> = input.states.iter().map(|st| &st.plan).collect();
        let packed = pack_plan_history(&memories, continues, &ks, p.stored_plan_frames(), (k, d))?;
        let f = packed.frames;
        let history = PlanHistory {
            queries: from_f32(packed.queries, [b, f, k, d], &device),
            scores: from_f32(packed.scores, [b, f, k], &device),
            present: from_f32(packed.present, [b, f], &device),
        };
        let enriched = mpi.forward(
            selected,
            &history,
            from_f32(packed.previous_selected, [b, d], &device),
        );
        let refined_query =
            plan_query.clone() + enriched.clone().reshape([b, 1, d]).expand([b, k, d]);
        let out = anchor(head.forward(refined_query, ego_status_input + enriched));
        Ok((Some(out), Some(ks)))
    }

    /// Runs the head: context, ego instance, memory queue, decoder layers, mode queries and
    /// refinement, MomAD's branch, then the per-slot selection and next temporal state (the
    /// numbered steps of the module docs).
    ///
    /// # Shapes
    /// - input: det `instance_feature`/`anchor_embed` `[B, A, D]`, map `[B, Am, D]`
    /// - output: motion `cls [B, A, M]`, `reg [B, A, M, Tm, 2]`; plan heads `cls [B, K]`,
    ///   `reg [B, K, T, 2]`, `status [B, 10]`
    ///
    /// # Errors
    /// [`InputError`] when commands or stored states do not fit the batch or the model.
    pub fn forward(
        &self,
        input: MotionPlanningInput<'_>,
    ) -> Result<MotionPlanningOutput, InputError> {
        let p = &self.settings.planner;
        let det = input.det;
        let [b, a, d] = det.instance_feature.dims();
        let (last, map_last) = check_input(&input, p.num_commands)?;

        // 1. context
        let PlanningContext {
            det: det_host,
            ctx_feature,
            ctx_pos,
            map_feature,
            map_pos,
        } = select_context((det, last), (input.map, map_last), p);

        // 2. the ego instance
        let continues: &[bool] = &det.temporal_mask;
        let ego = self.ego_instance(&input, continues)?;

        // 3. the instance memory queue
        let shape = QueueShape {
            agents: a,
            dims: d,
            history: p.queue_length - 1,
        };
        let queue = memory_queue(
            &input,
            last,
            &ego,
            continues,
            shape,
            p.tracking_threshold as f32,
        )?;

        // 4. the instances and their context
        let mut feature = Tensor::cat(vec![det.instance_feature.clone(), ego.feature.clone()], 1);
        let pos = Tensor::cat(vec![det.anchor_embed.clone(), ego.pos.clone()], 1);
        let queue_value = queue_values(p.queue_values, &queue.feature, &queue.pos);
        let context = MotionPlanningContext {
            queue_feature: queue.feature,
            queue_pos: queue.pos,
            queue_value,
            queue_padding: queue.padding,
            agent_feature: Tensor::cat(vec![ctx_feature, ego.feature.clone()], 1),
            agent_pos: Tensor::cat(vec![ctx_pos, ego.pos.clone()], 1),
            map_feature,
            map_pos,
        };
        for layer in &self.layers {
            feature = layer.forward(feature, pos.clone(), &context);
        }

        // 5. mode queries and refinement
        let heads = self.mode_queries_and_refinement(feature.clone() + pos, &det_host, b);
        let anchor = |out: PlanHeadOutput| self.settings.anchored(out);
        let plan = anchor(
            self.plan_head
                .forward(heads.plan_query.clone(), heads.ego_status_input.clone()),
        );

        // 6. MomAD: TTM, then the MPI and its plan head
        let base = BasePlan {
            cls: to_f32(plan.cls.clone().detach()),
            candidates: cumulative(&to_f32(plan.reg.clone().detach()), p.ego_future_steps),
            query: to_f32(heads.plan_query.clone().detach()),
        };
        let (refined_plan, ttm_index) = self.momad_branch(
            &input,
            continues,
            &heads.plan_query,
            heads.ego_status_input,
            &base.candidates,
            &anchor,
        )?;

        // 7. selection of the reported plan and the next temporal state
        let slots = self.slot_outputs(
            &input,
            SlotInputs {
                det: &det_host,
                continues,
                ego_anchor: &ego.anchor_host,
                history: &queue.history,
                shape,
                refined_feature: to_f32(feature.detach()),
                motion: &heads.motion,
                reported: refined_plan.as_ref().unwrap_or(&plan),
                refined: refined_plan.is_some(),
                ttm_index: ttm_index.as_deref(),
            },
            base,
        );
        Ok(MotionPlanningOutput {
            motion: heads.motion,
            plan,
            refined_plan,
            ttm_index,
            plans: slots.plans,
            queues: slots.queues,
            plan_memory: slots.memory,
        })
    }

    /// Step 2: the ego instance from CAM_FRONT's last level and the ego anchor.
    ///
    /// # Shapes
    /// - feature, pos `[B, 1, D]`; anchor_host `[B·11]`
    fn ego_instance(
        &self,
        input: &MotionPlanningInput<'_>,
        continues: &[bool],
    ) -> Result<EgoInstance, InputError> {
        let b = input.frames.len();
        let d = input.det.instance_feature.dims()[2];
        let device = input.det.instance_feature.device();
        let Some(level) = input.features.levels.last() else {
            return Err(InputError::Shape {
                what: "feature levels",
                expected: "≥ 1".into(),
                got: "0".into(),
            });
        };
        let [bn, c, h, w] = level.dims();
        let cams = bn / b.max(1);
        let front = level
            .clone()
            .reshape([b, cams, c, h, w])
            .slice([0..b, 0..1, 0..c, 0..h, 0..w])
            .reshape([b, c, h, w]);
        let feature = self.ego_encoder.forward(front).reshape([b, 1, d]);
        let anchor_host = ego_anchors(
            self.settings.planner.ego_velocity,
            input.states,
            continues,
            input.frames,
        );
        let anchor = from_f32(anchor_host.clone(), [b, 1, BOX_STATE_DIMS], &device);
        let pos = input.anchor_encoder.forward(anchor.clone());
        Ok(EgoInstance {
            feature,
            anchor_host,
            anchor,
            pos,
        })
    }

    /// Step 5: motion mode queries refined into trajectories, and the plan queries with the
    /// ego-status input of the plan heads, from the decoded `fp = feature + pos` `[B, N, D]`.
    fn mode_queries_and_refinement(
        &self,
        fp: Tensor<3>,
        det: &DetContextHost,
        b: usize,
    ) -> RefinedQueries {
        let s = &self.settings;
        let p = &s.planner;
        let [_, n, d] = fp.dims();
        let a = n - 1;
        let device = fp.device();
        let (k, m) = (p.num_plan_candidates(), p.motion_modes);
        let agents_fp = fp.clone().slice([0..b, 0..a, 0..d]);
        let ego_fp = fp.slice([0..b, a..n, 0..d]);
        let mut motion_ends = Vec::with_capacity(b * a * m);
        for i in 0..b * a {
            let bx = &det.boxes[i * BOX_STATE_DIMS..(i + 1) * BOX_STATE_DIMS];
            let yaw = bx[6].atan2(bx[7]);
            let (cy, sy) = (yaw.cos(), yaw.sin());
            for mode in 0..m {
                let e = s.motion_ends[det.label[i] * m + mode];
                motion_ends.push([cy * e[0] - sy * e[1], sy * e[0] + cy * e[1]]);
            }
        }
        let motion_mode = self.motion_query.forward(from_f32(
            sine_embedding(&motion_ends, d),
            [b, a, m, d],
            &device,
        ));
        let motion = self
            .motion_refine
            .forward(motion_mode + agents_fp.unsqueeze_dim::<4>(2).expand([b, a, m, d]));
        let plan_mode =
            self.plan_query
                .forward(from_f32(s.plan_embedding.clone(), [1, k, d], &device));
        let plan_query = plan_mode.expand([b, k, d]) + ego_fp.clone().expand([b, k, d]);
        RefinedQueries {
            motion,
            plan_query,
            ego_status_input: ego_fp.reshape([b, d]),
        }
    }

    /// Step 7: every slot's reported plan (its command's best candidate, optionally
    /// collision-rescored), its motion queue after this frame and its plan memory.
    fn slot_outputs(
        &self,
        input: &MotionPlanningInput<'_>,
        si: SlotInputs<'_>,
        base: BasePlan,
    ) -> SlotOutputs {
        let p = &self.settings.planner;
        let b = input.frames.len();
        let [_, a, d] = input.det.instance_feature.dims();
        let (n, hq) = (a + 1, si.shape.history);
        let (k, m, tm, t) = (
            p.num_plan_candidates(),
            p.motion_modes,
            p.agent_future_steps,
            p.ego_future_steps,
        );
        let (det_boxes, det_conf) = (&si.det.boxes, &si.det.conf);
        let stored = p.stored_plan_frames();
        let (rep_cls, rep_candidates) = if si.refined {
            (
                to_f32(si.reported.cls.clone().detach()),
                cumulative(&to_f32(si.reported.reg.clone().detach()), t),
            )
        } else {
            (base.cls.clone(), base.candidates)
        };
        let rep_status = to_f32(si.reported.status.clone().detach());
        let rescore = input.collision_rescore.then(|| {
            (
                to_f32(si.motion.cls.clone().detach()),
                to_f32(si.motion.reg.clone().detach()),
            )
        });
        let det_feature = to_f32(input.det.instance_feature.clone().detach());
        let mut out = SlotOutputs {
            plans: Vec::with_capacity(b),
            queues: Vec::with_capacity(b),
            memory: Vec::with_capacity(b),
        };
        let status_dims = rep_status.len() / b.max(1);
        for slot in 0..b {
            let logits = &rep_cls[slot * k..(slot + 1) * k];
            let candidates = rep_candidates[slot * k..(slot + 1) * k].to_vec();
            let collisions = rescore.as_ref().map(|(mc, mr)| {
                let tracks = agent_tracks(
                    &det_boxes[slot * a * BOX_STATE_DIMS..(slot + 1) * a * BOX_STATE_DIMS],
                    &det_conf[slot * a..(slot + 1) * a],
                    &mc[slot * a * m..(slot + 1) * a * m],
                    &mr[slot * a * m * tm * 2..(slot + 1) * a * m * tm * 2],
                    m,
                    tm,
                    t,
                );
                candidate_collisions(&candidates, &tracks)
            });
            let command = input.commands[slot];
            let mode = select_candidate(logits, command, p.plan_modes, collisions.as_deref());
            let ego_status = rep_status[slot * status_dims..(slot + 1) * status_dims].to_vec();
            let trajectory = candidates[mode].clone();
            out.plans.push(PlanPrediction {
                command,
                candidates,
                scores: logits.iter().map(|x| 1.0 / (1.0 + (-x).exp())).collect(),
                selected_mode: mode,
                trajectory: trajectory.clone(),
                ttm_index: si.ttm_index.map(|ks| ks[slot]),
                ego_status: ego_status.clone(),
            });

            // the queue after this frame; the ego's newest entry is its refined feature
            let mut cur_f = det_feature[slot * a * d..(slot + 1) * a * d].to_vec();
            cur_f.extend_from_slice(&si.refined_feature[(slot * n + a) * d..(slot * n + n) * d]);
            let mut cur_a =
                det_boxes[slot * a * BOX_STATE_DIMS..(slot + 1) * a * BOX_STATE_DIMS].to_vec();
            cur_a.extend_from_slice(
                &si.ego_anchor[slot * BOX_STATE_DIMS..(slot + 1) * BOX_STATE_DIMS],
            );
            let h = si.history;
            out.queues.push(advance(
                si.shape,
                input.frames[slot],
                &input.det.instance_ids[slot],
                &det_conf[slot * a..(slot + 1) * a],
                &h.features[slot * n * hq * d..(slot + 1) * n * hq * d],
                &h.anchors[slot * n * hq * BOX_STATE_DIMS..(slot + 1) * n * hq * BOX_STATE_DIMS],
                &h.period[slot * n..(slot + 1) * n],
                &cur_f,
                &cur_a,
            ));

            out.memory.push(next_plan_memory(
                &input.states[slot].plan,
                (si.refined, si.continues[slot]),
                stored,
                PlanQueries {
                    queries: base.query[slot * k * d..(slot + 1) * k * d].to_vec(),
                    scores: base.cls[slot * k..(slot + 1) * k].to_vec(),
                },
                PreviousPlan {
                    frame: input.frames[slot],
                    trajectory,
                    ego_status,
                },
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::{ego_motion_velocity, plan_anchor_steps};
    use crate::frame_meta::FrameMeta;

    #[test]
    fn ego_motion_velocity_is_the_pose_displacement_over_time() {
        // the lidar drives 4 m along its +y axis in 0.5 s, heading +y in the global frame
        let prev = FrameMeta::identity(1_000_000);
        let mut cur = FrameMeta::identity(1_500_000);
        cur.lidar2global[1][3] = 4.0;
        let v = ego_motion_velocity(&prev, &cur).unwrap();
        assert!(v[0].abs() < 1e-6 && (v[1] - 8.0).abs() < 1e-5, "{v:?}");
        assert!(ego_motion_velocity(&cur, &prev).is_none());
    }

    #[test]
    fn plan_anchors_are_cut_or_extended_at_constant_velocity() {
        // two modes of 2 cumulative steps
        let anchors = [0.0, 1.0, 0.0, 3.0, 1.0, 1.0, 3.0, 2.0];
        let (off, pos) = plan_anchor_steps(&anchors, 2, 2);
        assert_eq!(off, [0.0, 1.0, 0.0, 2.0, 1.0, 1.0, 2.0, 1.0]);
        assert_eq!(pos, anchors);
        let (off, pos) = plan_anchor_steps(&anchors, 2, 3);
        assert_eq!(&off[..6], &[0.0, 1.0, 0.0, 2.0, 0.0, 2.0]);
        assert_eq!(&pos[..6], &[0.0, 1.0, 0.0, 3.0, 0.0, 5.0]);
        assert_eq!(&pos[6..], &[1.0, 1.0, 3.0, 2.0, 5.0, 3.0]);
        let (off, _) = plan_anchor_steps(&anchors, 2, 1);
        assert_eq!(off, [0.0, 1.0, 1.0, 1.0]);
    }
}
