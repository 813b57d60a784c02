//! The evaluation worker (`momad worker --eval PLAN`): runs the model over its share of the
//! evaluation scenes in temporal order — one slot, its [`SlotState`] carried from frame to frame
//! and reset at each scene start, exactly as in training — and writes one JSON line per frame
//! (`{"token": …, "prediction": FramePrediction}`) to its output file.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::prelude::*;
use momad_dataloader::image_pipeline::{ImageConfig, ImagePipeline};
use momad_dataloader::loader::load_frame;
use momad_dataloader::source::FrameSource;
use momad_dataloader::stream::SlotFrame;
use momad_model::prediction::FramePrediction;
use momad_model::{MomadModel, SlotState};
use serde::{Deserialize, Serialize};

use std::process::ExitCode;

use crate::batch;
use crate::checkpoint::{self, MissingParams};
use crate::config::WorkerConfig;
use crate::control::WorkerEvent;
use crate::process::WorkerArgs;
use crate::worker_error::WorkerError;

/// What the coordinator asks the evaluation workers to do (`<run>/eval/plan.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalPlan {
    /// Split whose frames are predicted (the Turning split is a subset of it).
    pub split: String,
    /// Checkpoint folder whose weights are evaluated.
    pub checkpoint: PathBuf,
    /// Scenes of each rank, in order.
    pub scenes: Vec<Vec<String>>,
    /// Output file of each rank.
    pub outputs: Vec<PathBuf>,
    /// Decode options.
    pub max_boxes: usize,
    /// Collision-aware plan rescoring at decode.
    pub collision_rescore: bool,
}

/// One line of a prediction file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictionLine {
    /// Sample token.
    pub token: String,
    /// The prediction.
    pub prediction: FramePrediction,
}

/// Runs rank `rank`'s share of `plan`; `progress(done, total)` after every frame.
///
/// # Errors
/// A message naming the checkpoint, frame or file that failed.
pub fn run_eval(
    cfg: &WorkerConfig,
    plan: &EvalPlan,
    rank: usize,
    anchors: Option<&momad_model::AnchorSet>,
    mut progress: impl FnMut(usize, usize),
) -> Result<usize, WorkerError> {
    let device = cfg.train.device.device(rank, &cfg.train.gpus)?;
    // The dense depth branch only trains: inference builds the model without it, so checkpoints
    // written with or without the branch load alike (its weights are unused here).
    let mut inference = cfg.clone();
    inference.model.depth.enabled = false;
    let cfg = &inference;
    let model = crate::process::build_model(cfg, anchors, &device)?;
    let weights = checkpoint::weights_file(&plan.checkpoint);
    let (model, _) = checkpoint::load_weights(model, &weights, MissingParams::Error)?;
    let source: Arc<dyn FrameSource> = Arc::from(
        momad_dataloader::split_source::open_split(&cfg.data, &plan.split).map_err(|source| {
            WorkerError::OpenSplit {
                split: plan.split.clone(),
                source,
            }
        })?,
    );
    let mine = plan.scenes.get(rank).cloned().unwrap_or_default();
    let frames: Vec<usize> = (0..source.samples().len())
        .filter(|&i| mine.contains(&source.samples()[i].scene_name))
        .collect();
    let out_path = plan
        .outputs
        .get(rank)
        .ok_or(WorkerError::NoOutputFile { rank })?;
    predict_frames(
        cfg,
        &model,
        source.as_ref(),
        &frames,
        plan,
        out_path,
        &device,
        &mut progress,
    )
}

#[allow(clippy::too_many_arguments)]
fn predict_frames(
    cfg: &WorkerConfig,
    model: &MomadModel,
    source: &dyn FrameSource,
    frames: &[usize],
    plan: &EvalPlan,
    out_path: &Path,
    device: &Device,
    progress: &mut impl FnMut(usize, usize),
) -> Result<usize, WorkerError> {
    let pipeline = ImagePipeline::new(ImageConfig::new(
        cfg.model.image_width as u32,
        cfg.model.image_height as u32,
    ));
    let tmp = out_path.with_extension("jsonl.partial");
    let mut out =
        std::io::BufWriter::new(std::fs::File::create(&tmp).map_err(WorkerError::io(&tmp))?);
    let opts = momad_model::prediction::PredictOptions {
        max_boxes: plan.max_boxes,
        collision_rescore: plan.collision_rescore,
    };
    let mut state = SlotState::new_group();
    let mut scene: Option<&str> = None;
    for (k, &i) in frames.iter().enumerate() {
        let sample = &source.samples()[i];
        if scene != Some(sample.scene_name.as_str()) {
            state = SlotState::new_group();
            scene = Some(sample.scene_name.as_str());
        }
        let f = SlotFrame {
            global_slot: 0,
            frame: i,
            group: 0,
            epoch: 0,
            pos: k,
            new_group: false,
            aug_seed: 0,
        };
        let (loaded, _) =
            load_frame(source, &pipeline, &f, false).map_err(|source| WorkerError::Load {
                context: format!("sample {}", sample.token),
                source,
            })?;
        let planner = cfg.stage()?.planner();
        let input = batch::model_input(
            &[sample],
            &[loaded.images],
            None,
            &cfg.model,
            planner,
            device,
        )?;
        let (mut preds, mut states) = model
            .predict(&input, std::slice::from_ref(&state), &opts)
            .map_err(|source| WorkerError::Sample {
                token: sample.token.clone(),
                source,
            })?;
        state = states.pop().ok_or(WorkerError::MissingOutput("state"))?;
        let prediction = preds
            .pop()
            .ok_or(WorkerError::MissingOutput("prediction"))?;
        if let Some(what) = prediction.first_non_finite() {
            return Err(WorkerError::NonFinitePrediction {
                token: sample.token.clone(),
                scene: sample.scene_name.clone(),
                what,
                checkpoint: plan.checkpoint.clone(),
            });
        }
        let line = PredictionLine {
            token: sample.token.clone(),
            prediction,
        };
        serde_json::to_writer(&mut out, &line).map_err(|source| WorkerError::Json {
            path: tmp.clone(),
            line: k + 1,
            source,
        })?;
        out.write_all(b"\n").map_err(WorkerError::io(&tmp))?;
        progress(k + 1, frames.len());
    }
    out.flush().map_err(WorkerError::io(&tmp))?;
    drop(out);
    std::fs::rename(&tmp, out_path).map_err(WorkerError::io(out_path))?;
    Ok(frames.len())
}

/// Reads the prediction files of every rank into `token → prediction`.
///
/// # Errors
/// A missing or malformed file, naming it and the line.
pub fn read_predictions(
    plan: &EvalPlan,
) -> Result<std::collections::HashMap<String, FramePrediction>, WorkerError> {
    let mut out = std::collections::HashMap::new();
    for p in &plan.outputs {
        let text = std::fs::read_to_string(p).map_err(WorkerError::io(p))?;
        for (n, l) in text.lines().enumerate() {
            let line: PredictionLine =
                serde_json::from_str(l).map_err(|source| WorkerError::Json {
                    path: p.clone(),
                    line: n + 1,
                    source,
                })?;
            out.insert(line.token, line.prediction);
        }
    }
    Ok(out)
}

/// Runs an evaluation worker (`momad worker --eval PLAN`); returns its exit code.
pub fn main_eval(args: &WorkerArgs, plan_file: &Path) -> ExitCode {
    let rank = args.rank;
    let (cfg, anchors) = match crate::process::read_inputs(&args.run_dir) {
        Ok(x) => x,
        Err(e) => {
            tracing::error!(rank, "{e}");
            return ExitCode::from(1);
        }
    };
    let plan: EvalPlan = match checkpoint::read_json(plan_file) {
        Ok(p) => p,
        Err(e) => {
            tracing::error!(rank, "{e}");
            return ExitCode::from(1);
        }
    };
    let Some((port, heartbeat)) = crate::process::open_control(args, cfg.comm.heartbeat_interval_s)
    else {
        return ExitCode::from(1);
    };
    let _ = port.send(&WorkerEvent::Ready {
        rank,
        params: 0,
        start_step: 0,
    });
    let result = run_eval(&cfg, &plan, rank, anchors.as_ref(), |done, total| {
        heartbeat.set_step(done as u64);
        let _ = port.send(&WorkerEvent::Progress { rank, done, total });
    });
    match result {
        Ok(n) => {
            let _ = port.send(&WorkerEvent::Done {
                rank,
                step: n as u64,
                params_hash: 0,
            });
            ExitCode::SUCCESS
        }
        Err(e) => {
            let message = e.to_string();
            tracing::error!(rank, "{message}");
            port.send_final(
                &WorkerEvent::Failed {
                    rank,
                    step: 0,
                    message,
                },
                crate::process::FAILURE_LINGER,
            );
            ExitCode::from(1)
        }
    }
}
