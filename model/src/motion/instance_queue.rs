//! The instance memory queue of the motion–planning head (spec §1.6 step 3, §3.5), as host
//! operations on [`MotionQueueState`] values:
//!
//! - at a new frame, every current detection instance takes over the queue of the previous
//!   instance with the same track id (previous confidence above the tracking threshold), its
//!   anchors moved into the current lidar frame (ego motion only, no velocity compensation);
//!   the ego keeps its queue where the detection bank merged (the det temporal mask);
//! - `period` counts consecutive tracked frames, current included, clipped to the queue length
//!   L; key `j` of the L queue entries (oldest first, the current frame last) is padding when
//!   `L − j > period`;
//! - after the frame, the newest `H = L − 1` entries (the current one included) are kept.
//!
//! Dimension legend: A agents, N = A + 1 rows (agents, then the ego), H stored frames,
//! L = H + 1, D embedding, 11 box state.

use std::collections::BTreeMap;

use crate::config::BOX_STATE_DIMS;
use crate::error::InputError;
use crate::frame_meta::{FrameMeta, prev_to_current};
use crate::temporal::{AnchorKind, MotionQueueState, instance_bank::project_anchor};

/// The queue history of a batch, aligned with the current frame's rows.
#[derive(Debug, Clone, PartialEq)]
pub struct QueueHistory {
    /// Row-major `[B, N, H, D]` features (zeros where untracked).
    pub features: Vec<f32>,
    /// Row-major `[B, N, H, 11]` anchors in the current lidar frame (zeros where untracked).
    pub anchors: Vec<f32>,
    /// `[B·N]` periods after counting the current frame (1..=L).
    pub period: Vec<u32>,
}

/// Sizes of the queue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueShape {
    /// Agents A.
    pub agents: usize,
    /// Feature width D.
    pub dims: usize,
    /// Stored frames H.
    pub history: usize,
}

impl QueueShape {
    /// Rows N = A + 1.
    pub fn rows(&self) -> usize {
        self.agents + 1
    }

    /// Queue length L = H + 1.
    pub fn length(&self) -> usize {
        self.history + 1
    }
}

fn check_state(slot: usize, s: &MotionQueueState, shape: QueueShape) -> Result<(), InputError> {
    let n = s.num_agents + 1;
    let ok = s.num_agents == shape.agents
        && s.feature_dims == shape.dims
        && s.history == shape.history
        && s.instance_ids.len() == s.num_agents
        && s.confidence.len() == s.num_agents
        && s.period.len() == n
        && s.features.len() == n * s.history * s.feature_dims
        && s.anchors.len() == n * s.history * BOX_STATE_DIMS;
    if ok {
        Ok(())
    } else {
        Err(InputError::Shape {
            what: "motion queue state",
            expected: format!(
                "slot {slot}: {} agents, {}-d features, {} stored frames",
                shape.agents, shape.dims, shape.history
            ),
            got: format!(
                "{} agents, {}-d features, {} stored frames ({} ids, {} features, {} anchors)",
                s.num_agents,
                s.feature_dims,
                s.history,
                s.instance_ids.len(),
                s.features.len(),
                s.anchors.len()
            ),
        })
    }
}

/// Re-indexes every slot's queue to the current frame's instances.
///
/// `ids[b]` are the current track ids (A per slot), `ego_continues[b]` whether the ego's queue
/// carries over (the det temporal mask).
///
/// # Errors
/// [`InputError::Shape`] when a stored queue does not fit `shape`.
pub fn gather_history(
    states: &[Option<&MotionQueueState>],
    ids: &[Vec<i64>],
    ego_continues: &[bool],
    frames: &[FrameMeta],
    shape: QueueShape,
    tracking_threshold: f32,
) -> Result<QueueHistory, InputError> {
    let (n, h, d) = (shape.rows(), shape.history, shape.dims);
    let b = frames.len();
    let s = BOX_STATE_DIMS;
    let mut out = QueueHistory {
        features: vec![0.0; b * n * h * d],
        anchors: vec![0.0; b * n * h * s],
        period: vec![1; b * n],
    };
    for slot in 0..b {
        let Some(state) = states[slot] else { continue };
        check_state(slot, state, shape)?;
        let t = prev_to_current(&state.frame, &frames[slot]);
        let tracked: BTreeMap<i64, usize> = state
            .instance_ids
            .iter()
            .enumerate()
            .filter(|(j, _)| state.confidence[*j] > tracking_threshold)
            .map(|(j, id)| (*id, j))
            .collect();
        let mut copy_row = |dst: usize, src: usize| {
            let fd = ((slot * n) + dst) * h * d;
            out.features[fd..fd + h * d]
                .copy_from_slice(&state.features[src * h * d..(src + 1) * h * d]);
            for k in 0..h {
                let sa = (src * h + k) * s;
                let da = (((slot * n) + dst) * h + k) * s;
                project_anchor(
                    AnchorKind::Box,
                    &state.anchors[sa..sa + s],
                    &mut out.anchors[da..da + s],
                    &t,
                    0.0,
                );
            }
            out.period[slot * n + dst] = (state.period[src] + 1).min(shape.length() as u32);
        };
        for (i, id) in ids[slot].iter().enumerate().take(shape.agents) {
            if let Some(&j) = tracked.get(id) {
                copy_row(i, j);
            }
        }
        if ego_continues[slot] {
            copy_row(shape.agents, shape.agents);
        }
    }
    Ok(out)
}

/// Key padding of the L queue entries of every row (`true` = ignored): entry `j` is padding when
/// `L − j > period`. Row-major `[B·N, L]`.
pub fn padding_mask(period: &[u32], length: usize) -> Vec<bool> {
    period
        .iter()
        .flat_map(|&p| (0..length).map(move |j| (length - j) as u32 > p))
        .collect()
}

/// The queue after the current frame: the newest H of the L entries of every row of one slot.
///
/// `history` is this slot's part of [`QueueHistory`] (`[N, H, D]`, `[N, H, 11]`, periods),
/// `current_*` the current entries `[N, D]` and `[N, 11]` (for the ego, its refined feature).
#[allow(clippy::too_many_arguments)]
pub fn advance(
    shape: QueueShape,
    frame: FrameMeta,
    ids: &[i64],
    confidence: &[f32],
    history_features: &[f32],
    history_anchors: &[f32],
    period: &[u32],
    current_features: &[f32],
    current_anchors: &[f32],
) -> MotionQueueState {
    let (n, h, d) = (shape.rows(), shape.history, shape.dims);
    let s = BOX_STATE_DIMS;
    let mut features = Vec::with_capacity(n * h * d);
    let mut anchors = Vec::with_capacity(n * h * s);
    for r in 0..n {
        if h > 0 {
            // drop the oldest stored entry, append the current one
            features.extend_from_slice(&history_features[(r * h + 1) * d..(r + 1) * h * d]);
            features.extend_from_slice(&current_features[r * d..(r + 1) * d]);
            anchors.extend_from_slice(&history_anchors[(r * h + 1) * s..(r + 1) * h * s]);
            anchors.extend_from_slice(&current_anchors[r * s..(r + 1) * s]);
        }
    }
    MotionQueueState {
        frame,
        num_agents: shape.agents,
        feature_dims: d,
        history: h,
        instance_ids: ids[..shape.agents].to_vec(),
        confidence: confidence[..shape.agents].to_vec(),
        period: period.to_vec(),
        features,
        anchors,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> QueueShape {
        QueueShape {
            agents: 3,
            dims: 2,
            history: 2,
        }
    }

    fn frame(y: f64) -> FrameMeta {
        let mut f = FrameMeta::identity(0);
        f.lidar2global[1][3] = y;
        f
    }

    fn box_at(x: f32, y: f32) -> [f32; 11] {
        [x, y, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0, 5.0, 0.0, 0.0]
    }

    #[test]
    fn tracked_instances_carry_their_queue_and_periods() {
        let sh = shape();
        // frame 0: no state; every row starts with period 1, only the current entry unmasked
        let h0 =
            gather_history(&[None], &[vec![7, 8, 9]], &[false], &[frame(0.0)], sh, 0.2).unwrap();
        assert_eq!(h0.period, vec![1; 4]);
        assert_eq!(padding_mask(&h0.period[..1], 3), vec![true, true, false]);
        let cur_f: Vec<f32> = (0..8).map(|i| i as f32).collect();
        let cur_a: Vec<f32> = [
            box_at(1.0, 10.0),
            box_at(2.0, 20.0),
            box_at(3.0, 30.0),
            box_at(0.0, 0.5),
        ]
        .concat();
        let s0 = advance(
            sh,
            frame(0.0),
            &[7, 8, 9],
            &[0.9, 0.1, 0.5],
            &h0.features,
            &h0.anchors,
            &h0.period,
            &cur_f,
            &cur_a,
        );
        assert_eq!(s0.features.len(), 4 * 2 * 2);
        // newest entry of row 1 is its current feature, the older one zero
        assert_eq!(&s0.features[4..8], &[0.0, 0.0, 2.0, 3.0]);

        // frame 1, 2 m further along +y: ids 9 and 8 swap rows, id 8 is below the threshold,
        // a new id 11 appears; the ego continues.
        let h1 = gather_history(
            &[Some(&s0)],
            &[vec![9, 8, 11]],
            &[true],
            &[frame(2.0)],
            sh,
            0.2,
        )
        .unwrap();
        assert_eq!(h1.period, vec![2, 1, 1, 2]);
        // row 0 took id 9's queue (old row 2): newest feature [4, 5]; its anchor moved by −2 m in y
        // and kept its velocity (no velocity compensation)
        assert_eq!(&h1.features[0..4], &[0.0, 0.0, 4.0, 5.0]);
        let a = &h1.anchors[11..22];
        assert!(
            (a[0] - 3.0).abs() < 1e-6 && (a[1] - 28.0).abs() < 1e-6 && a[8] == 5.0,
            "{a:?}"
        );
        // row 1 (id 8, confidence 0.1) and row 2 (new) start empty
        assert!(h1.features[4..12].iter().all(|v| *v == 0.0));
        assert_eq!(
            &h1.features[12..16],
            &[0.0, 0.0, 6.0, 7.0],
            "ego queue carried"
        );
        assert_eq!(
            padding_mask(&h1.period, 3),
            vec![
                true, false, false, true, true, false, true, true, false, true, false, false
            ]
        );
        // the ego resets where the det bank did not merge
        let h1r = gather_history(
            &[Some(&s0)],
            &[vec![9, 8, 11]],
            &[false],
            &[frame(2.0)],
            sh,
            0.2,
        )
        .unwrap();
        assert_eq!(h1r.period[3], 1);
        assert!(h1r.features[12..16].iter().all(|v| *v == 0.0));
        // periods are clipped to L
        let mut s = s0.clone();
        s.period = vec![3, 3, 3, 3];
        let h = gather_history(
            &[Some(&s)],
            &[vec![7, 8, 9]],
            &[true],
            &[frame(0.0)],
            sh,
            0.0,
        )
        .unwrap();
        assert_eq!(h.period, vec![3, 3, 3, 3]);
        // a queue from another config is an error naming the slot
        let other = QueueShape { history: 1, ..sh };
        let e = gather_history(
            &[Some(&s0)],
            &[vec![1, 2, 3]],
            &[true],
            &[frame(0.0)],
            other,
            0.2,
        )
        .unwrap_err();
        assert!(e.to_string().contains("slot 0"), "{e}");
    }
}
