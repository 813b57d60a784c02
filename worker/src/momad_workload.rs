//! [`MomadWorkload`]: the MomAD [`Workload`] — frames from the training split, images through
//! the background prefetcher, batches for this rank's slots, the model's forward pass and loss
//! (stage 1: perception; stage 2: perception, motion and planning), normalised by counts of the
//! **global** batch (positives, matched agents, samples) so the summed gradients equal one large
//! batch, and one [`SlotState`] per local slot, reset when its slot starts a new group.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use burn::optim::GradientsParams;
use burn::prelude::*;
use momad_dataloader::image_pipeline::{ImageConfig, ImagePipeline};
use momad_dataloader::loader::StepPrefetcher;
use momad_dataloader::source::FrameSource;
use momad_dataloader::stream::{SlotFrame, StreamSampler};
use momad_model::loss::{stage_one_loss, stage_two_loss};
use momad_model::{ModelConfig, MomadModel, PlannerConfig, SlotState};

use crate::batch;
use crate::center_targets::center_targets;
use crate::checkpoint;
use crate::worker_error::WorkerError;
use crate::workload::{LocalLoss, PassTimings, Workload};

/// The MomAD workload of one rank.
pub struct MomadWorkload {
    model_cfg: ModelConfig,
    planner: Option<PlannerConfig>,
    source: Arc<dyn FrameSource>,
    pipeline: ImagePipeline,
    prefetch: Option<StepPrefetcher>,
    prefetch_depth: usize,
    slots: std::ops::Range<usize>,
    states: Vec<SlotState>,
    device: Device,
    seed: u64,
}

impl MomadWorkload {
    /// A workload over `source` (the training split, canonical order) for the global `slots`;
    /// `planner` is `Some` for stage 2.
    pub fn new(
        model_cfg: ModelConfig,
        planner: Option<PlannerConfig>,
        data: &momad_dataloader::config::DataConfig,
        source: Arc<dyn FrameSource>,
        slots: std::ops::Range<usize>,
        device: Device,
        seed: u64,
    ) -> Self {
        let mut img = ImageConfig::new(model_cfg.image_width as u32, model_cfg.image_height as u32);
        img.aug = data.aug.clone();
        let n = slots.len();
        Self {
            model_cfg,
            planner,
            source,
            pipeline: ImagePipeline::new(img),
            prefetch: None,
            prefetch_depth: data.prefetch,
            slots,
            states: vec![SlotState::new_group(); n],
            device,
            seed,
        }
    }

    fn noise_seed(&self, step: u64, slot: usize) -> u64 {
        let mut z = self.seed
            ^ step.rotate_left(17)
            ^ (slot as u64).rotate_left(41)
            ^ 0xd6e8_feb8_6659_fd93;
        z = (z ^ (z >> 31)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z ^ (z >> 29)
    }

    /// Dense depth targets of this rank's slots (none when `model.depth` is off; `None` for a
    /// slot without lidar).
    fn depth_targets(
        &self,
        samples: &[&momad_dataloader::sample::Sample],
        images: &[Vec<momad_dataloader::image_pipeline::ProcessedImage>],
        lidar: &[Option<Vec<[f32; 3]>>],
    ) -> Vec<Option<momad_model::DepthTargets>> {
        if !self.model_cfg.depth.enabled {
            return Vec::new();
        }
        samples
            .iter()
            .zip(images)
            .zip(lidar)
            .map(|((s, imgs), pts)| {
                pts.as_ref()
                    .map(|p| batch::depth_targets(s, imgs, p, &self.model_cfg))
            })
            .collect()
    }

    /// Centre heatmap targets of this rank's slots (none when `model.center` is off).
    fn center_targets(
        &self,
        samples: &[&momad_dataloader::sample::Sample],
        images: &[Vec<momad_dataloader::image_pipeline::ProcessedImage>],
        det: &[momad_model::DetTargets],
    ) -> Vec<momad_model::CenterTargets> {
        if !self.model_cfg.center.enabled {
            return Vec::new();
        }
        samples
            .iter()
            .zip(images)
            .zip(det)
            .map(|((s, imgs), d)| center_targets(s, imgs, d, &self.model_cfg))
            .collect()
    }
}

impl Workload for MomadWorkload {
    type Model = MomadModel;

    fn begin(&mut self, sampler: &StreamSampler) {
        self.prefetch = Some(StepPrefetcher::spawn(
            self.source.clone(),
            self.pipeline.clone(),
            sampler.clone(),
            self.slots.clone(),
            true,
            self.prefetch_depth,
        ));
    }

    fn backbone_prefixes(&self) -> Vec<&'static str> {
        vec!["perception.backbone"]
    }

    fn forward_backward(
        &mut self,
        model: &MomadModel,
        step: u64,
        all: &[SlotFrame],
        mine: &[SlotFrame],
    ) -> Result<(GradientsParams, LocalLoss, PassTimings), WorkerError> {
        let t0 = Instant::now();
        let prefetch = self
            .prefetch
            .as_mut()
            .ok_or(WorkerError::LoaderNotStarted)?;
        let loaded = prefetch
            .next()
            .ok_or(WorkerError::LoaderStopped)?
            .map_err(|source| WorkerError::Load {
                context: format!("loading step {}", step + 1),
                source,
            })?;
        for (l, f) in loaded.iter().zip(mine) {
            if l.frame != *f {
                return Err(WorkerError::LoaderOutOfStep { step: step + 1 });
            }
        }
        let data_wait_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        for (state, f) in self.states.iter_mut().zip(mine) {
            if f.new_group {
                *state = SlotState::new_group();
            }
        }
        let samples_all = self.source.samples();
        let mine_samples: Vec<_> = mine.iter().map(|f| &samples_all[f.frame]).collect();
        let (images, lidar): (Vec<_>, Vec<_>) =
            loaded.into_iter().map(|l| (l.images, l.lidar)).unzip();
        let depth = self.depth_targets(&mine_samples, &images, &lidar);
        let seeds = mine
            .iter()
            .map(|f| self.noise_seed(step, f.global_slot))
            .collect();
        let input = batch::model_input(
            &mine_samples,
            &images,
            Some(seeds),
            &self.model_cfg,
            self.planner.as_ref(),
            &self.device,
        )?;
        let out = model.forward(&input, &self.states)?;
        let all_samples: Vec<_> = all.iter().map(|f| &samples_all[f.frame]).collect();
        let (det_anchors, map_anchors) = (
            self.model_cfg.det.num_anchors,
            self.model_cfg.map.num_anchors,
        );
        let (total, values) = match &self.planner {
            None => {
                let mut targets = batch::stage_one_targets(&mine_samples, &self.model_cfg);
                targets.depth = depth;
                targets.center = self.center_targets(&mine_samples, &images, &targets.det);
                let global = batch::stage_one_targets(&all_samples, &self.model_cfg)
                    .num_positives(det_anchors, map_anchors);
                let loss =
                    stage_one_loss(&out.perception, &targets, &self.model_cfg, Some(global))?;
                let values = loss.values();
                (loss.total, values)
            }
            Some(planner) => {
                let mut targets = batch::stage_two_targets(&mine_samples, &self.model_cfg, planner);
                targets.stage_one.depth = depth;
                targets.stage_one.center =
                    self.center_targets(&mine_samples, &images, &targets.stage_one.det);
                let global = batch::stage_two_targets(&all_samples, &self.model_cfg, planner)
                    .counts(det_anchors, map_anchors);
                let loss = stage_two_loss(&out, &targets, &self.model_cfg, planner, Some(global))?;
                let values = loss.values();
                (loss.total, values)
            }
        };
        let forward_ms = t1.elapsed().as_secs_f64() * 1e3;
        let t2 = Instant::now();
        let grads = GradientsParams::from_grads(total.backward(), model);
        let backward_ms = t2.elapsed().as_secs_f64() * 1e3;
        self.states = out.states;
        let total = values.first().map(|(_, v)| *v as f64).unwrap_or(f64::NAN);
        let terms = values
            .iter()
            .skip(1)
            .map(|(k, v)| (k.clone(), *v as f64))
            .collect();
        Ok((
            grads,
            LocalLoss { total, terms },
            PassTimings {
                data_wait_ms,
                forward_ms,
                backward_ms,
            },
        ))
    }

    fn save_slots(&self, dir: &Path) -> Result<(), WorkerError> {
        for (state, slot) in self.states.iter().zip(self.slots.clone()) {
            checkpoint::write_json(&checkpoint::slot_file(dir, slot), state)?;
        }
        Ok(())
    }

    fn load_slots(&mut self, dir: &Path) -> Result<(), WorkerError> {
        for (state, slot) in self.states.iter_mut().zip(self.slots.clone()) {
            *state = checkpoint::read_json(&checkpoint::slot_file(dir, slot))?;
        }
        Ok(())
    }
}
