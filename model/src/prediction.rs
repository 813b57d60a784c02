//! What [`crate::MomadModel`] predicts for one frame, as plain data in the lidar frame of that
//! frame (docs/frames.md): detected boxes with their motion forecasts, map polylines, and the plan,
//! and the decoding of the model's outputs into them ([`decode_frames`]).
//!
//! Decoding follows the reference decoders: a detection's score is class probability ×
//! centerness probability, taken over all (instance, class) pairs, top [`PredictOptions::max_boxes`];
//! map elements are the top [`MAP_OUTPUTS`] (element, class) probabilities; motion
//! forecasts are the cumulative offsets of every mode plus the box centre, scored by the mode
//! probabilities; the plan is the reported head's candidates with the selection made in the
//! forward pass.

use serde::{Deserialize, Serialize};

use crate::config::{BOX_STATE_DIMS, NUM_DET_CLASSES, NUM_MAP_CLASSES};
use crate::host::to_f32;
use crate::momad_output::MomadOutput;
use crate::temporal::instance_bank::top_k;

/// Map elements kept per frame (the reference map decoder's `num_output`).
pub const MAP_OUTPUTS: usize = 100;

/// Options of [`crate::MomadModel::predict`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictOptions {
    /// Detections kept per frame (the reference's 300).
    pub max_boxes: usize,
    /// SparseDrive's collision-aware rescoring of the plan selection.
    pub collision_rescore: bool,
}

impl Default for PredictOptions {
    fn default() -> Self {
        Self {
            max_boxes: 300,
            collision_rescore: false,
        }
    }
}

/// A detected box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectedBox {
    /// Centre `[x, y, z]` (m).
    pub center: [f32; 3],
    /// `[l, w, h]` (m).
    pub size_lwh: [f32; 3],
    /// Heading (rad).
    pub yaw: f32,
    /// `[vx, vy]` (m/s).
    pub velocity: [f32; 2],
    /// Detection class (label id of `DetClass`).
    pub label: usize,
    /// Score (class probability × centerness).
    pub score: f32,
    /// Track id from the instance bank.
    pub instance_id: u64,
    /// Motion forecast (stage 2).
    pub motion: Option<MotionForecast>,
}

/// Multi-modal motion forecast of one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionForecast {
    /// Modes × steps cumulative positions, absolute (box centre included), lidar frame.
    pub modes: Vec<Vec<[f32; 2]>>,
    /// Mode scores.
    pub scores: Vec<f32>,
}

/// A predicted map element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapPolyline {
    /// Map class (label id of `MapClass`).
    pub label: usize,
    /// Score.
    pub score: f32,
    /// Points `[x, y]` (m).
    pub points: Vec<[f32; 2]>,
}

/// The plan of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanPrediction {
    /// Driving command the plan was selected for (`Command::index`).
    pub command: usize,
    /// All candidates (commands × modes, command-major), cumulative positions.
    pub candidates: Vec<Vec<[f32; 2]>>,
    /// Candidate scores.
    pub scores: Vec<f32>,
    /// Index of the reported candidate.
    pub selected_mode: usize,
    /// The reported plan (cumulative positions).
    pub trajectory: Vec<[f32; 2]>,
    /// Candidate chosen by Topological Trajectory Matching, when it ran.
    pub ttm_index: Option<usize>,
    /// Predicted ego status.
    pub ego_status: Vec<f32>,
}

/// Everything predicted for one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FramePrediction {
    /// Detected boxes, by descending score.
    pub boxes: Vec<DetectedBox>,
    /// Map polylines, by descending score.
    pub map: Vec<MapPolyline>,
    /// Plan (stage 2 models).
    pub plan: Option<PlanPrediction>,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Box size from the regressed log-size, clamped to e^±[`MAX_LOG_SIZE`] (7 mm … 148 m) so an
/// untrained box decodes to a finite size instead of overflowing `exp`.
fn size(log_size: f32) -> f32 {
    log_size.clamp(-MAX_LOG_SIZE, MAX_LOG_SIZE).exp()
}

/// Largest decoded log-size (see [`size`]).
pub const MAX_LOG_SIZE: f32 = 5.0;

impl FramePrediction {
    /// The first non-finite value, named by where it sits (`boxes[3].center`, `plan.trajectory`…);
    /// `None` when every value is finite.
    pub fn first_non_finite(&self) -> Option<String> {
        let bad = |v: &[f32]| v.iter().any(|x| !x.is_finite());
        let bad2 = |v: &[[f32; 2]]| v.iter().any(|p| !(p[0].is_finite() && p[1].is_finite()));
        for (i, b) in self.boxes.iter().enumerate() {
            let fields: [(&str, bool); 5] = [
                ("center", bad(&b.center)),
                ("size_lwh", bad(&b.size_lwh)),
                ("yaw", !b.yaw.is_finite()),
                ("velocity", bad(&b.velocity)),
                ("score", !b.score.is_finite()),
            ];
            if let Some((name, _)) = fields.iter().find(|f| f.1) {
                return Some(format!("boxes[{i}].{name}"));
            }
            if let Some(m) = &b.motion
                && (m.modes.iter().any(|t| bad2(t)) || bad(&m.scores))
            {
                return Some(format!("boxes[{i}].motion"));
            }
        }
        for (i, m) in self.map.iter().enumerate() {
            if bad2(&m.points) || !m.score.is_finite() {
                return Some(format!("map[{i}]"));
            }
        }
        if let Some(p) = &self.plan {
            if bad2(&p.trajectory) {
                return Some("plan.trajectory".into());
            }
            if p.candidates.iter().any(|t| bad2(t)) || bad(&p.scores) || bad(&p.ego_status) {
                return Some("plan.candidates".into());
            }
        }
        None
    }
}

/// Motion outputs of the last layer read back to the host.
struct HostMotion {
    /// Mode logits `[B·A·M]`.
    cls: Vec<f32>,
    /// Per-step offsets `[B·A·M·T·2]`.
    reg: Vec<f32>,
    modes: usize,
    steps: usize,
}

impl HostMotion {
    /// The forecast of instance `row` (`slot · A + i`) whose box is `bx`: cumulative positions
    /// from the box centre.
    fn forecast(&self, row: usize, bx: &[f32]) -> MotionForecast {
        let (m, tm) = (self.modes, self.steps);
        MotionForecast {
            modes: (0..m)
                .map(|mode| {
                    let base = (row * m + mode) * tm * 2;
                    let mut p = [bx[0], bx[1]];
                    (0..tm)
                        .map(|t| {
                            p[0] += self.reg[base + 2 * t];
                            p[1] += self.reg[base + 2 * t + 1];
                            p
                        })
                        .collect()
                })
                .collect(),
            scores: self.cls[row * m..(row + 1) * m]
                .iter()
                .map(|x| sigmoid(*x))
                .collect(),
        }
    }
}

/// Map outputs of the last layer read back to the host.
struct HostMap {
    /// Logits `[B·A_m·3]`.
    cls: Vec<f32>,
    /// Points `[B·A_m·2P]`.
    points: Vec<f32>,
    anchors: usize,
    points_per_line: usize,
}

impl HostMap {
    /// The best [`MAP_OUTPUTS`] polylines of `slot`.
    fn polylines(&self, slot: usize) -> Vec<MapPolyline> {
        let (am, np, c) = (self.anchors, self.points_per_line, NUM_MAP_CLASSES);
        let probs: Vec<f32> = self.cls[slot * am * c..(slot + 1) * am * c]
            .iter()
            .map(|x| sigmoid(*x))
            .collect();
        top_k(&probs, MAP_OUTPUTS.min(am * c))
            .into_iter()
            .map(|j| {
                let i = j / c;
                let row = &self.points[(slot * am + i) * 2 * np..(slot * am + i + 1) * 2 * np];
                MapPolyline {
                    label: j % c,
                    score: probs[j],
                    points: row.chunks_exact(2).map(|q| [q[0], q[1]]).collect(),
                }
            })
            .collect()
    }
}

/// Decodes a forward pass (any device; values are read back to the host).
pub fn decode_frames(output: &MomadOutput, opts: &PredictOptions) -> Vec<FramePrediction> {
    let det = &output.perception.det;
    let map = &output.perception.map;
    let Some(last) = det.layers.last() else {
        return vec![FramePrediction::default(); output.states.len()];
    };
    let [b, a, _] = last.cls.dims();
    let cls = to_f32(last.cls.clone().detach());
    let quality = to_f32(last.quality.clone().detach());
    let boxes = to_f32(last.boxes.clone().detach());
    let motion = output.motion_planning.as_ref().map(|mp| {
        let [_, _, modes, steps, _] = mp.motion.reg.dims();
        HostMotion {
            cls: to_f32(mp.motion.cls.clone().detach()),
            reg: to_f32(mp.motion.reg.clone().detach()),
            modes,
            steps,
        }
    });
    let map_out = map.layers.last().map(|l| {
        let [_, anchors, two_p] = l.points.dims();
        HostMap {
            cls: to_f32(l.cls.clone().detach()),
            points: to_f32(l.points.clone().detach()),
            anchors,
            points_per_line: two_p / 2,
        }
    });
    (0..b)
        .map(|slot| {
            let c = NUM_DET_CLASSES;
            let scores: Vec<f32> = (0..a * c)
                .map(|j| {
                    let i = j / c;
                    sigmoid(cls[(slot * a) * c + j]) * sigmoid(quality[(slot * a + i) * 2])
                })
                .collect();
            let boxes_out = top_k(&scores, opts.max_boxes.min(a * c))
                .into_iter()
                .map(|j| {
                    let (i, label) = (j / c, j % c);
                    let row = slot * a + i;
                    let bx = &boxes[row * BOX_STATE_DIMS..(row + 1) * BOX_STATE_DIMS];
                    DetectedBox {
                        center: [bx[0], bx[1], bx[2]],
                        size_lwh: [size(bx[3]), size(bx[4]), size(bx[5])],
                        yaw: bx[6].atan2(bx[7]),
                        velocity: [bx[8], bx[9]],
                        label,
                        score: scores[j],
                        instance_id: det
                            .instance_ids
                            .get(slot)
                            .and_then(|ids| ids.get(i))
                            .map_or(0, |id| (*id).max(0) as u64),
                        motion: motion.as_ref().map(|m| m.forecast(row, bx)),
                    }
                })
                .collect();
            FramePrediction {
                boxes: boxes_out,
                map: map_out
                    .as_ref()
                    .map(|m| m.polylines(slot))
                    .unwrap_or_default(),
                plan: output
                    .motion_planning
                    .as_ref()
                    .and_then(|mp| mp.plans.get(slot).cloned()),
            }
        })
        .collect()
}
