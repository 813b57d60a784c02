//! The shard plan the coordinator hands every worker: the training split's sequence groups (from
//! the stream sampler), the slot layout and the seed. Each worker rebuilds the identical
//! [`StreamSampler`] from it and walks its own slots.

use std::path::Path;

use momad_dataloader::sample::Sample;
use momad_dataloader::stream::{
    SequenceGroup, StreamError, StreamSampler, rank_slots, sequence_groups,
};
use serde::{Deserialize, Serialize};

use crate::worker_error::WorkerError;

/// Everything a worker needs to know about the data assignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardPlan {
    /// Workers.
    pub world_size: usize,
    /// Slots per worker.
    pub batch: usize,
    /// Sampler seed.
    pub seed: u64,
    /// Sample tokens of the training split in canonical order (a worker checks its own list
    /// against it, so every rank indexes the same frames).
    pub sample_tokens: Vec<String>,
    /// Sequence groups over those samples.
    pub groups: Vec<SequenceGroup>,
}

impl ShardPlan {
    /// Plans `samples` (canonical order) for `world_size × batch` slots.
    ///
    /// # Errors
    /// [`StreamError`] when there are fewer groups than global slots.
    pub fn new(
        samples: &[Sample],
        world_size: usize,
        batch: usize,
        seed: u64,
        sequences_per_scene: usize,
    ) -> Result<Self, StreamError> {
        let mut scenes: Vec<(String, Vec<usize>)> = Vec::new();
        for (i, s) in samples.iter().enumerate() {
            match scenes.last_mut() {
                Some((name, v)) if *name == s.scene_name => v.push(i),
                _ => scenes.push((s.scene_name.clone(), vec![i])),
            }
        }
        let groups = sequence_groups(&scenes, sequences_per_scene)?;
        let plan = Self {
            world_size,
            batch,
            seed,
            sample_tokens: samples.iter().map(|s| s.token.clone()).collect(),
            groups,
        };
        plan.sampler()?;
        Ok(plan)
    }

    /// A fresh sampler over the plan's groups.
    ///
    /// # Errors
    /// [`StreamError::TooFewGroups`].
    pub fn sampler(&self) -> Result<StreamSampler, StreamError> {
        StreamSampler::new(self.groups.clone(), self.world_size * self.batch, self.seed)
    }

    /// The global slots of `rank`.
    pub fn slots_of(&self, rank: usize) -> std::ops::Range<usize> {
        rank_slots(rank, self.batch)
    }

    /// Checks that `samples` are the planned ones, in the planned order.
    ///
    /// # Errors
    /// [`WorkerError::PlanSamples`] naming the first differing index.
    pub fn check_samples(&self, samples: &[Sample]) -> Result<(), WorkerError> {
        if samples.len() != self.sample_tokens.len() {
            return Err(WorkerError::PlanSamples(format!(
                "the training split has {} samples but the plan has {}",
                samples.len(),
                self.sample_tokens.len()
            )));
        }
        for (i, (s, t)) in samples.iter().zip(&self.sample_tokens).enumerate() {
            if &s.token != t {
                return Err(WorkerError::PlanSamples(format!(
                    "sample {i} is {} but the plan expects {t}",
                    s.token
                )));
            }
        }
        Ok(())
    }

    /// Writes the plan as JSON.
    ///
    /// # Errors
    /// Write errors, naming the file.
    pub fn save(&self, dir: &Path) -> Result<(), crate::checkpoint::CheckpointError> {
        crate::checkpoint::write_json(&crate::run_dir::RunDir::new(dir).plan(), self)
    }

    /// Reads a plan written by [`ShardPlan::save`].
    ///
    /// # Errors
    /// Missing or malformed file, naming it.
    pub fn load(dir: &Path) -> Result<Self, crate::checkpoint::CheckpointError> {
        crate::checkpoint::read_json(&crate::run_dir::RunDir::new(dir).plan())
    }
}
