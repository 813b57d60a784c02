//! The per-slot plan memory of MomAD: the previous frames' plan queries and scores (what the
//! Momentum Planning Interactor reads) and the previous selected plan (what Topological
//! Trajectory Matching compares against), with the predicted ego status.

use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::frame_meta::FrameMeta;

/// The K plan queries and scores of one past frame (the base plan head's, detached).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanQueries {
    /// Row-major `[K, D]` plan queries.
    pub queries: Vec<f32>,
    /// `[K]` classification logits.
    pub scores: Vec<f32>,
}

/// The plan reported in a slot's previous frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreviousPlan {
    /// The frame the plan was made in (its lidar frame holds the trajectory).
    pub frame: FrameMeta,
    /// The selected trajectory, cumulative positions `[T][x, y]`.
    pub trajectory: Vec<[f32; 2]>,
    /// The predicted ego status (10 values; index 6 is the forward speed).
    pub ego_status: Vec<f32>,
}

/// Plan memory of one slot. `Default` is the state at the start of a sequence group.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PlanMemory {
    /// Up to `history_frames − 1` previous frames of plan queries and scores, oldest first.
    pub frames: Vec<PlanQueries>,
    /// The previous frame's selected plan, `None` at the start of a group.
    pub previous: Option<PreviousPlan>,
}

/// The Momentum Planning Interactor's view of every slot's plan memory, packed row-major on the
/// host: the newest `frames` stored frames, right-aligned (missing older frames are zero with
/// `present = 0`).
///
/// # Shapes
/// - `queries [B, F, K, D]`, `scores [B, F, K]`, `present [B, F]`, `previous_selected [B, D]`
#[derive(Debug, Clone, PartialEq)]
pub struct PackedPlanHistory {
    /// F, the frames packed per slot (at least 1).
    pub frames: usize,
    /// Plan queries.
    pub queries: Vec<f32>,
    /// Plan scores (logits).
    pub scores: Vec<f32>,
    /// 1 where a frame is present.
    pub present: Vec<f32>,
    /// Each slot's newest stored query of its TTM-matched mode (zero without a stored frame).
    pub previous_selected: Vec<f32>,
}

/// Packs the newest `stored` frames of each slot's plan memory (none where `continues` is false:
/// a new sequence group) for the MPI, with the stored query of the mode TTM matched (`matched`).
///
/// # Errors
/// [`InputError::Shape`] when a stored frame does not hold `[K, D]` queries and `K` scores.
pub fn pack_plan_history(
    memories: &[&PlanMemory],
    continues: &[bool],
    matched: &[usize],
    stored: usize,
    (k, d): (usize, usize),
) -> Result<PackedPlanHistory, InputError> {
    let b = memories.len();
    let frames_used = stored.max(1);
    let mut queries = vec![0.0f32; b * frames_used * k * d];
    let mut scores = vec![0.0f32; b * frames_used * k];
    let mut present = vec![0.0f32; b * frames_used];
    let mut previous_selected = vec![0.0f32; b * d];
    for (slot, memory) in memories.iter().enumerate() {
        let avail: &[PlanQueries] = if continues[slot] { &memory.frames } else { &[] };
        let used = &avail[avail.len().saturating_sub(stored)..];
        for (j, fr) in used.iter().enumerate() {
            if fr.queries.len() != k * d || fr.scores.len() != k {
                return Err(InputError::Shape {
                    what: "plan memory",
                    expected: format!("slot {slot}: [{k}, {d}] queries, {k} scores"),
                    got: format!("{} queries, {} scores", fr.queries.len(), fr.scores.len()),
                });
            }
            let at = frames_used - used.len() + j;
            let q0 = (slot * frames_used + at) * k * d;
            queries[q0..q0 + k * d].copy_from_slice(&fr.queries);
            let s0 = (slot * frames_used + at) * k;
            scores[s0..s0 + k].copy_from_slice(&fr.scores);
            present[slot * frames_used + at] = 1.0;
        }
        if let Some(newest) = used.last() {
            previous_selected[slot * d..(slot + 1) * d]
                .copy_from_slice(&newest.queries[matched[slot] * d..(matched[slot] + 1) * d]);
        }
    }
    Ok(PackedPlanHistory {
        frames: frames_used,
        queries,
        scores,
        present,
        previous_selected,
    })
}
