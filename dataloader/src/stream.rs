//! Streaming sampler (momad_spec §3.6): training walks through **sequence groups** (contiguous runs
//! of keyframes, by default scene halves), one frame per step per global batch slot. Every global
//! slot `(rank, local slot)` follows its own group frame by frame, so the temporal state of that slot
//! (instance banks, instance queue, plan history) can be carried from one step to the next and reset
//! when the slot starts a new group.
//!
//! Assignment is a pure function of the seed, the groups and the number of global slots: an epoch
//! is a seeded permutation of all groups; whenever a slot finishes its group it takes the next group
//! of the current permutation (slots in index order), and a new permutation (epoch) starts when the
//! current one is used up. Hence `world_size = N, batch = b` and `world_size = 1, batch = N·b` visit
//! exactly the same frames at every step, and every frame of an epoch's permutation is visited
//! exactly once. Augmentation parameters are drawn per group visit from `(seed, epoch, group)`, so
//! they are constant within a group.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A contiguous run of keyframes of one scene.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SequenceGroup {
    /// Group id (index in the group list).
    pub id: usize,
    /// Scene name the frames belong to.
    pub scene: String,
    /// Indices of the frames (into the caller's sample list), in temporal order.
    pub frames: Vec<usize>,
}

/// Errors of the stream sampler.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// Fewer groups than global slots: two slots would walk the same group at the same time.
    #[error(
        "the training split has {groups} sequence groups but the job has {slots} global batch slots \
         (world_size × batch); use more scenes, raise data.sequences_per_scene, or lower the batch"
    )]
    TooFewGroups {
        /// Number of groups.
        groups: usize,
        /// Number of global slots.
        slots: usize,
    },
    /// `sequences_per_scene` must be at least 1.
    #[error("data.sequences_per_scene must be >= 1, got {0}")]
    BadSplit(usize),
    /// A restored state does not fit this sampler.
    #[error("stream state does not match the sampler: {0}")]
    BadState(String),
}

/// Splits scenes into sequence groups: each scene's frames (already in temporal order) are cut
/// into `sequences_per_scene` contiguous parts of near-equal length (a part never gets fewer than 1
/// frame; short scenes give fewer parts).
///
/// `scenes` lists `(scene name, frame indices in temporal order)` in a deterministic order.
pub fn sequence_groups(
    scenes: &[(String, Vec<usize>)],
    sequences_per_scene: usize,
) -> Result<Vec<SequenceGroup>, StreamError> {
    if sequences_per_scene == 0 {
        return Err(StreamError::BadSplit(0));
    }
    let mut groups = Vec::new();
    for (scene, frames) in scenes {
        let parts = sequences_per_scene.min(frames.len());
        if parts == 0 {
            continue;
        }
        for p in 0..parts {
            let lo = p * frames.len() / parts;
            let hi = (p + 1) * frames.len() / parts;
            groups.push(SequenceGroup {
                id: groups.len(),
                scene: scene.clone(),
                frames: frames[lo..hi].to_vec(),
            });
        }
    }
    Ok(groups)
}

/// Where one global slot is.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SlotCursor {
    /// Group the slot is walking, `None` before its first step.
    pub group: Option<usize>,
    /// Epoch the group was drawn from.
    pub epoch: u64,
    /// Next frame position within the group.
    pub pos: usize,
}

/// Serialisable sampler position (stored in checkpoints).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamState {
    /// Steps taken so far.
    pub step: u64,
    /// Current epoch (permutation index).
    pub epoch: u64,
    /// Next unassigned position in the current epoch's permutation.
    pub cursor: usize,
    /// One cursor per global slot.
    pub slots: Vec<SlotCursor>,
}

/// The frame one global slot processes at one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SlotFrame {
    /// Global slot index (`rank · batch + local slot`).
    pub global_slot: usize,
    /// Index into the caller's sample list.
    pub frame: usize,
    /// Group being walked.
    pub group: usize,
    /// Epoch the group belongs to.
    pub epoch: u64,
    /// Position of the frame within its group.
    pub pos: usize,
    /// True on the first frame of a group: the slot's temporal state must be reset.
    pub new_group: bool,
    /// Seed for this group visit's augmentation (constant within the group).
    pub aug_seed: u64,
}

/// The streaming sampler shared (identically) by every rank.
#[derive(Debug, Clone)]
pub struct StreamSampler {
    groups: Vec<SequenceGroup>,
    seed: u64,
    permutation: Vec<usize>,
    state: StreamState,
}

impl StreamSampler {
    /// A sampler over `groups` for `global_slots` slots.
    ///
    /// # Errors
    /// [`StreamError::TooFewGroups`] when there are fewer groups than slots.
    pub fn new(
        groups: Vec<SequenceGroup>,
        global_slots: usize,
        seed: u64,
    ) -> Result<Self, StreamError> {
        if groups.len() < global_slots || global_slots == 0 {
            return Err(StreamError::TooFewGroups {
                groups: groups.len(),
                slots: global_slots,
            });
        }
        let state = StreamState {
            step: 0,
            epoch: 0,
            cursor: 0,
            slots: vec![
                SlotCursor {
                    group: None,
                    epoch: 0,
                    pos: 0
                };
                global_slots
            ],
        };
        let permutation = permutation(groups.len(), seed, 0);
        Ok(Self {
            groups,
            seed,
            permutation,
            state,
        })
    }

    /// The groups.
    pub fn groups(&self) -> &[SequenceGroup] {
        &self.groups
    }

    /// Number of global slots.
    pub fn global_slots(&self) -> usize {
        self.state.slots.len()
    }

    /// Total frames in one epoch.
    pub fn frames_per_epoch(&self) -> usize {
        self.groups.iter().map(|g| g.frames.len()).sum()
    }

    /// Current position (for checkpoints).
    pub fn state(&self) -> &StreamState {
        &self.state
    }

    /// Restores a position saved by [`StreamSampler::state`].
    ///
    /// # Errors
    /// [`StreamError::BadState`] when the state names groups or slots this sampler does not have.
    pub fn restore(&mut self, state: StreamState) -> Result<(), StreamError> {
        if state.slots.len() != self.state.slots.len() {
            return Err(StreamError::BadState(format!(
                "{} slots saved, {} expected",
                state.slots.len(),
                self.state.slots.len()
            )));
        }
        if state.cursor > self.groups.len() {
            return Err(StreamError::BadState(format!(
                "cursor {} > {} groups",
                state.cursor,
                self.groups.len()
            )));
        }
        for (i, s) in state.slots.iter().enumerate() {
            if let Some(g) = s.group {
                let Some(group) = self.groups.get(g) else {
                    return Err(StreamError::BadState(format!(
                        "slot {i} walks group {g}, which does not exist"
                    )));
                };
                if s.pos > group.frames.len() {
                    return Err(StreamError::BadState(format!(
                        "slot {i} is past the end of group {g}"
                    )));
                }
            }
        }
        self.permutation = permutation(self.groups.len(), self.seed, state.epoch);
        self.state = state;
        Ok(())
    }

    /// Advances one step and returns the frame of every global slot, in slot order.
    pub fn next_step(&mut self) -> Vec<SlotFrame> {
        let mut out = Vec::with_capacity(self.state.slots.len());
        for slot in 0..self.state.slots.len() {
            let cur = &self.state.slots[slot];
            let exhausted = match cur.group {
                None => true,
                Some(g) => cur.pos >= self.groups[g].frames.len(),
            };
            if exhausted {
                if self.state.cursor >= self.permutation.len() {
                    self.state.epoch += 1;
                    self.state.cursor = 0;
                    self.permutation = permutation(self.groups.len(), self.seed, self.state.epoch);
                }
                let g = self.permutation[self.state.cursor];
                self.state.cursor += 1;
                self.state.slots[slot] = SlotCursor {
                    group: Some(g),
                    epoch: self.state.epoch,
                    pos: 0,
                };
            }
            let cur = &mut self.state.slots[slot];
            let g = cur.group.unwrap_or_default();
            let frame = SlotFrame {
                global_slot: slot,
                frame: self.groups[g].frames[cur.pos],
                group: g,
                epoch: cur.epoch,
                pos: cur.pos,
                new_group: cur.pos == 0,
                aug_seed: mix(self.seed, cur.epoch, g as u64),
            };
            cur.pos += 1;
            out.push(frame);
        }
        self.state.step += 1;
        out
    }
}

/// The global slots a rank owns: `rank · batch .. (rank + 1) · batch`.
pub fn rank_slots(rank: usize, batch: usize) -> std::ops::Range<usize> {
    rank * batch..(rank + 1) * batch
}

fn permutation(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, epoch, 0x5eed_0f_9e0c));
    p.shuffle(&mut rng);
    p
}

/// SplitMix64-style mixing of three words into one seed.
fn mix(a: u64, b: u64, c: u64) -> u64 {
    let mut z = a ^ b.rotate_left(21) ^ c.rotate_left(42) ^ 0x9e37_79b9_7f4a_7c15;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn toy_scenes(lens: &[usize]) -> Vec<(String, Vec<usize>)> {
        let mut next = 0;
        lens.iter()
            .enumerate()
            .map(|(i, &n)| {
                let frames = (next..next + n).collect();
                next += n;
                (format!("scene-{i:04}"), frames)
            })
            .collect()
    }

    #[test]
    fn groups_are_contiguous_halves() {
        let g = sequence_groups(&toy_scenes(&[5, 4, 1]), 2).unwrap();
        let frames: Vec<Vec<usize>> = g.iter().map(|g| g.frames.clone()).collect();
        assert_eq!(
            frames,
            vec![vec![0, 1], vec![2, 3, 4], vec![5, 6], vec![7, 8], vec![9]]
        );
        assert!(g.iter().enumerate().all(|(i, g)| g.id == i));
        assert!(matches!(
            sequence_groups(&toy_scenes(&[3]), 0),
            Err(StreamError::BadSplit(0))
        ));
    }

    #[test]
    fn slots_walk_consecutive_frames_and_reset_on_new_group() {
        let groups = sequence_groups(&toy_scenes(&[10, 7, 12, 9]), 2).unwrap();
        let mut s = StreamSampler::new(groups.clone(), 3, 7).unwrap();
        let mut last: Vec<Option<SlotFrame>> = vec![None; 3];
        for _ in 0..40 {
            for f in s.next_step() {
                let g = &groups[f.group];
                assert_eq!(g.frames[f.pos], f.frame);
                match last[f.global_slot] {
                    Some(prev) if !f.new_group => {
                        assert_eq!(prev.group, f.group);
                        assert_eq!(prev.pos + 1, f.pos);
                        assert_eq!(prev.frame + 1, f.frame, "consecutive frames of one scene");
                        assert_eq!(
                            prev.aug_seed, f.aug_seed,
                            "augmentation constant within a group"
                        );
                    }
                    _ => assert_eq!(f.pos, 0),
                }
                last[f.global_slot] = Some(f);
            }
        }
    }

    #[test]
    fn every_frame_visited_once_per_epoch() {
        let scenes = toy_scenes(&[11, 6, 9, 14, 3, 8]);
        let groups = sequence_groups(&scenes, 2).unwrap();
        let total: usize = scenes.iter().map(|s| s.1.len()).sum();
        let mut s = StreamSampler::new(groups, 4, 3).unwrap();
        let mut per_epoch: BTreeMap<u64, BTreeMap<usize, usize>> = BTreeMap::new();
        for _ in 0..200 {
            for f in s.next_step() {
                *per_epoch
                    .entry(f.epoch)
                    .or_default()
                    .entry(f.frame)
                    .or_default() += 1;
            }
        }
        // Epochs 0 and 1 are complete after 200 steps of 4 slots (800 frames, 59 per epoch).
        for e in [0u64, 1] {
            let visits = &per_epoch[&e];
            assert_eq!(visits.len(), total, "epoch {e} visits every frame");
            assert!(
                visits.values().all(|&v| v == 1),
                "epoch {e} visits each frame once"
            );
        }
    }

    #[test]
    fn world_size_two_batch_one_equals_world_size_one_batch_two() {
        let groups = sequence_groups(&toy_scenes(&[9, 13, 5, 10, 7]), 2).unwrap();
        // One sampler per rank, as each worker process builds its own.
        let mut rank0 = StreamSampler::new(groups.clone(), 2, 11).unwrap();
        let mut rank1 = StreamSampler::new(groups.clone(), 2, 11).unwrap();
        let mut single = StreamSampler::new(groups, 2, 11).unwrap();
        for _ in 0..60 {
            let a = rank0.next_step();
            let b = rank1.next_step();
            let c = single.next_step();
            let ws2: Vec<SlotFrame> = rank_slots(0, 1)
                .map(|i| a[i])
                .chain(rank_slots(1, 1).map(|i| b[i]))
                .collect();
            let ws1: Vec<SlotFrame> = rank_slots(0, 2).map(|i| c[i]).collect();
            assert_eq!(ws2, ws1);
        }
    }

    #[test]
    fn state_round_trip_resumes_identically() {
        let groups = sequence_groups(&toy_scenes(&[9, 13, 5, 10, 7]), 2).unwrap();
        let mut a = StreamSampler::new(groups.clone(), 3, 5).unwrap();
        for _ in 0..17 {
            a.next_step();
        }
        let saved = serde_json::to_string(a.state()).unwrap();
        let mut b = StreamSampler::new(groups, 3, 5).unwrap();
        b.restore(serde_json::from_str(&saved).unwrap()).unwrap();
        for _ in 0..40 {
            assert_eq!(a.next_step(), b.next_step());
        }
    }

    #[test]
    fn too_few_groups_is_an_error() {
        let groups = sequence_groups(&toy_scenes(&[4]), 2).unwrap();
        let err = StreamSampler::new(groups, 3, 0).unwrap_err();
        assert!(err.to_string().contains("2 sequence groups"), "{err}");
    }
}
