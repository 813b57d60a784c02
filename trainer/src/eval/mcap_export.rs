//! Prediction export to MCAP for visual inspection in Foxglove: one zstd-compressed, indexed file
//! with the cameras, the transform tree, ground truth and everything the model predicted, frame by
//! frame, as Foxglove JSON-schema messages.
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransform` | `map → base_link` per frame; `base_link → LIDAR_TOP` and `base_link → CAM_*` at each scene's first frame |
//! | `/pose` | `foxglove.PoseInFrame` | the ego pose in `map` |
//! | `/CAM_*/image_rect_compressed` | `foxglove.CompressedImage` | the camera JPEGs |
//! | `/CAM_*/camera_info` | `foxglove.CameraCalibration` | intrinsics, so 3-D markers project into the images |
//! | `/markers/gt` | `foxglove.SceneUpdate` | GT boxes (cubes, metadata: category, instance) |
//! | `/markers/detections` | `foxglove.SceneUpdate` | predicted boxes (cubes, metadata: class, score, instance id, velocity) |
//! | `/markers/motion` | `foxglove.SceneUpdate` | motion forecasts of the predicted agents (one line strip per mode, opacity by mode score) |
//! | `/markers/map_gt`, `/markers/map_pred` | `foxglove.SceneUpdate` | map elements as line strips (metadata: class, score) |
//! | `/planning/candidates` | `foxglove.SceneUpdate` | every candidate plan as a line strip coloured by score (blue low → red high; metadata: command, mode, score, selected) |
//! | `/planning/selected` | `foxglove.PosesInFrame` | the reported plan |
//! | `/planning/gt` | `foxglove.PosesInFrame` | the GT ego future (valid steps) |
//!
//! Per-sample markers are in the frame `LIDAR_TOP` (the sample's lidar frame, docs/frames.md);
//! map elements and plans are drawn on the ground (z = −lidar height). Every frame's messages are
//! logged at its keyframe time; each `SceneUpdate` first deletes the topic's previous entities.
//! Compression is single-threaded, so identical input gives a byte-identical file. Values that are
//! not finite (a diverged model) are left out and counted in [`ExportSummary::skipped_non_finite`].

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use glam::DQuat;
use momad_dataloader::classes::{CAMERAS, DetClass, MapClass};
use momad_dataloader::foxglove::{
    Color, CubePrimitive, KeyValuePair, LinePrimitive, Point3, Pose, PosesInFrame, Quaternion,
    SceneEntity, SceneEntityDeletion, SceneUpdate, Time, Vector3,
};
use momad_dataloader::foxglove_frame;
use momad_dataloader::foxglove_writer::FoxgloveWriter;
use momad_dataloader::sample::Sample;
use momad_dataloader::source::{FrameSource, SourceError};
use momad_model::prediction::{FramePrediction, PlanPrediction};

pub use momad_dataloader::foxglove_frame::LIDAR_FRAME;

/// Topic names.
pub mod topics {
    /// Transforms.
    pub const TF: &str = "/tf";
    /// Ego pose.
    pub const POSE: &str = "/pose";
    /// GT boxes.
    pub const GT_BOXES: &str = "/markers/gt";
    /// Predicted boxes.
    pub const DETECTIONS: &str = "/markers/detections";
    /// Motion forecasts.
    pub const MOTION: &str = "/markers/motion";
    /// GT map elements.
    pub const MAP_GT: &str = "/markers/map_gt";
    /// Predicted map elements.
    pub const MAP_PRED: &str = "/markers/map_pred";
    /// Candidate plans.
    pub const CANDIDATES: &str = "/planning/candidates";
    /// The reported plan.
    pub const SELECTED: &str = "/planning/selected";
    /// The GT ego future.
    pub const GT_PLAN: &str = "/planning/gt";

    /// `/<camera>/image_rect_compressed`.
    pub fn image(camera: &str) -> String {
        format!("/{camera}/image_rect_compressed")
    }

    /// `/<camera>/camera_info`.
    pub fn camera_info(camera: &str) -> String {
        format!("/{camera}/camera_info")
    }
}

/// What to leave out of an export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// Predicted boxes (and their forecasts) below this score are left out. Default 0 (all).
    pub box_score_threshold: f32,
    /// Predicted map elements below this score are left out. Default 0 (all).
    pub map_score_threshold: f32,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            box_score_threshold: 0.0,
            map_score_threshold: 0.0,
        }
    }
}

/// What [`export_mcap`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportSummary {
    /// The file.
    pub path: PathBuf,
    /// Frames exported.
    pub frames: usize,
    /// Scenes (runs of consecutive frames of one scene).
    pub scenes: usize,
    /// Messages written.
    pub messages: usize,
    /// Messages per topic.
    pub topics: BTreeMap<String, usize>,
    /// Predicted elements left out because a value was not finite.
    pub skipped_non_finite: usize,
    /// File size.
    pub bytes: u64,
}

/// Why an export failed. Nothing is left at the output path (the previous file, if any, stays).
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Samples and predictions are not parallel.
    #[error(
        "{samples} samples but {predictions} predictions; export needs one prediction per sample"
    )]
    Length {
        /// Samples given.
        samples: usize,
        /// Predictions given.
        predictions: usize,
    },
    /// Nothing to export.
    #[error("no samples to export")]
    Empty,
    /// A sample is not in the frame source (its images cannot be read).
    #[error("sample {token} is not in the frame source {source_name}")]
    UnknownSample {
        /// Sample token.
        token: String,
        /// The source's description.
        source_name: String,
    },
    /// A camera image could not be read.
    #[error("sample {token}, camera {camera}: {source}")]
    Image {
        /// Sample token.
        token: String,
        /// Camera channel.
        camera: String,
        /// The source's error.
        source: SourceError,
    },
    /// The file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The writer's error.
        source: mcap::McapError,
    },
    /// A message could not be serialised.
    #[error("{path}: cannot serialise a {topic} message: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// serde_json's error.
        source: serde_json::Error,
    },
}

/// Exports `samples` with their `predictions` (parallel slices, in scene/time order), reading the
/// camera images from `source`, into the MCAP file `out`, with [`ExportOptions::default`].
///
/// # Errors
/// See [`ExportError`].
pub fn export_mcap(
    out: &Path,
    samples: &[Sample],
    predictions: &[FramePrediction],
    source: &dyn FrameSource,
) -> Result<ExportSummary, ExportError> {
    export_mcap_with(out, samples, predictions, source, &ExportOptions::default())
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn det_color(label: usize) -> Color {
    match DetClass::from_index(label) {
        Some(
            DetClass::Car
            | DetClass::Truck
            | DetClass::Bus
            | DetClass::Trailer
            | DetClass::ConstructionVehicle,
        ) => color(1.0, 0.62, 0.0, 1.0),
        Some(DetClass::Pedestrian) => color(0.0, 0.35, 1.0, 1.0),
        Some(DetClass::Motorcycle | DetClass::Bicycle) => color(0.86, 0.08, 0.24, 1.0),
        Some(DetClass::Barrier | DetClass::TrafficCone) => color(0.44, 0.5, 0.56, 1.0),
        None => color(0.6, 0.6, 0.6, 1.0),
    }
}

fn map_color(label: usize) -> Color {
    match MapClass::ALL.get(label) {
        Some(MapClass::PedCrossing) => color(0.2, 0.6, 1.0, 1.0),
        Some(MapClass::Divider) => color(1.0, 0.75, 0.1, 1.0),
        Some(MapClass::Boundary) => color(1.0, 0.2, 0.2, 1.0),
        None => color(0.6, 0.6, 0.6, 1.0),
    }
}

fn map_name(label: usize) -> &'static str {
    MapClass::ALL.get(label).map_or("unknown", |c| c.name())
}

fn det_name(label: usize) -> &'static str {
    DetClass::from_index(label).map_or("unknown", DetClass::name)
}

/// Blue (low) → red (high) for `t` in `[0, 1]`.
fn score_color(t: f64) -> Color {
    let t = t.clamp(0.0, 1.0);
    color(
        0.15 + 0.85 * t,
        0.35 * (1.0 - t) + 0.15,
        1.0 - 0.85 * t,
        0.35 + 0.6 * t,
    )
}

fn kv(key: &str, value: impl ToString) -> KeyValuePair {
    KeyValuePair {
        key: key.into(),
        value: value.to_string(),
    }
}

fn identity() -> Pose {
    Pose {
        position: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    }
}

fn yaw_pose(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    Pose {
        position: Vector3 { x, y, z },
        orientation: Quaternion::from_glam(DQuat::from_rotation_z(yaw)),
    }
}

fn finite(values: impl IntoIterator<Item = f32>) -> bool {
    values.into_iter().all(f32::is_finite)
}

fn line_strip(points: Vec<Point3>, c: Color, thickness: f64) -> LinePrimitive {
    LinePrimitive {
        line_type: 0,
        pose: identity(),
        thickness,
        scale_invariant: false,
        points,
        color: c,
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn path_points(start: Option<[f64; 2]>, pts: &[[f32; 2]], z: f64) -> Vec<Point3> {
    start
        .into_iter()
        .chain(pts.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]))
        .map(|[x, y]| Point3 { x, y, z })
        .collect()
}

/// Poses along a path from the origin, each facing its segment.
fn path_poses(pts: &[[f32; 2]], z: f64) -> Vec<Pose> {
    let mut prev = [0.0f64, 0.0];
    let mut heading = std::f64::consts::FRAC_PI_2; // lidar +y is forward
    let mut poses = vec![yaw_pose(0.0, 0.0, z, heading)];
    for p in pts {
        let (x, y) = (f64::from(p[0]), f64::from(p[1]));
        if (x - prev[0]).hypot(y - prev[1]) > 1e-6 {
            heading = (y - prev[1]).atan2(x - prev[0]);
        }
        poses.push(yaw_pose(x, y, z, heading));
        prev = [x, y];
    }
    poses
}

/// Writes the MCAP; see the module docs for the topics.
struct Export<'a> {
    w: FoxgloveWriter,
    path: &'a Path,
    channels: BTreeMap<String, u16>,
    counts: BTreeMap<String, usize>,
}

impl<'a> Export<'a> {
    fn new(path: &'a Path) -> Result<Self, ExportError> {
        let file = File::create(path).map_err(|source| ExportError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let w = FoxgloveWriter::new(file).map_err(|source| ExportError::Mcap {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            w,
            path,
            channels: BTreeMap::new(),
            counts: BTreeMap::new(),
        })
    }

    fn mcap_err(&self, source: mcap::McapError) -> ExportError {
        ExportError::Mcap {
            path: self.path.to_path_buf(),
            source,
        }
    }

    fn channel(&mut self, schema: &str, topic: &str) -> Result<(), ExportError> {
        let cid = self
            .w
            .channel(schema, topic)
            .map_err(|e| self.mcap_err(e))?;
        self.channels.insert(topic.to_string(), cid);
        self.counts.insert(topic.to_string(), 0);
        Ok(())
    }

    fn write(
        &mut self,
        topic: &str,
        log_us: i64,
        msg: &impl serde::Serialize,
    ) -> Result<(), ExportError> {
        let data = serde_json::to_vec(msg).map_err(|source| ExportError::Json {
            path: self.path.to_path_buf(),
            topic: topic.to_string(),
            source,
        })?;
        let channel_id = self.channels.get(topic).copied().unwrap_or_default();
        self.w
            .write(channel_id, log_us, &data)
            .map_err(|e| self.mcap_err(e))?;
        *self.counts.entry(topic.to_string()).or_default() += 1;
        Ok(())
    }

    fn scene_update(
        &mut self,
        topic: &str,
        s: &Sample,
        entities: Vec<SceneEntity>,
    ) -> Result<(), ExportError> {
        let t = Time::from_us(s.timestamp_us);
        let msg = SceneUpdate {
            deletions: vec![SceneEntityDeletion::all(t).to_value()],
            entities,
        };
        self.write(topic, s.timestamp_us, &msg)
    }
}

/// Like [`export_mcap`] with `opts`.
///
/// # Errors
/// See [`ExportError`].
pub fn export_mcap_with(
    out: &Path,
    samples: &[Sample],
    predictions: &[FramePrediction],
    source: &dyn FrameSource,
    opts: &ExportOptions,
) -> Result<ExportSummary, ExportError> {
    if samples.len() != predictions.len() {
        return Err(ExportError::Length {
            samples: samples.len(),
            predictions: predictions.len(),
        });
    }
    if samples.is_empty() {
        return Err(ExportError::Empty);
    }
    let index: BTreeMap<&str, usize> = source
        .samples()
        .iter()
        .enumerate()
        .map(|(i, s)| (s.token.as_str(), i))
        .collect();
    let mut source_index = Vec::with_capacity(samples.len());
    for s in samples {
        match index.get(s.token.as_str()) {
            Some(&i) => source_index.push(i),
            None => {
                return Err(ExportError::UnknownSample {
                    token: s.token.clone(),
                    source_name: source.describe(),
                });
            }
        }
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| ExportError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    let mut tmp_name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    tmp_name.push(".tmp");
    let tmp = out.with_file_name(tmp_name);
    let result = write_file(&tmp, samples, predictions, &source_index, source, opts);
    let mut summary = match result {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
    };
    std::fs::rename(&tmp, out).map_err(|source| ExportError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    summary.path = out.to_path_buf();
    summary.bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    Ok(summary)
}

fn write_file(
    path: &Path,
    samples: &[Sample],
    predictions: &[FramePrediction],
    source_index: &[usize],
    source: &dyn FrameSource,
    opts: &ExportOptions,
) -> Result<ExportSummary, ExportError> {
    let mut x = Export::new(path)?;
    x.open_channels()?;
    let mut skipped = 0usize;
    let mut scenes: Vec<String> = Vec::new();
    for (k, (s, pred)) in samples.iter().zip(predictions).enumerate() {
        let new_scene = k == 0 || samples[k - 1].scene_token != s.scene_token;
        if new_scene {
            scenes.push(s.scene_name.clone());
        }
        x.poses(s, new_scene)?;
        x.cameras(s, |ci| source.jpeg(source_index[k], ci))?;
        let ground = -s.lidar2ego.translation.z;
        let t = Time::from_us(s.timestamp_us);
        x.scene_update(topics::GT_BOXES, s, gt_box_entities(s, t))?;
        x.scene_update(topics::MAP_GT, s, map_gt_entities(s, t, ground))?;
        let (detections, motion) = detection_entities(pred, t, opts, &mut skipped);
        x.scene_update(topics::DETECTIONS, s, detections)?;
        x.scene_update(topics::MOTION, s, motion)?;
        let map_pred = map_pred_entities(pred, t, ground, opts, &mut skipped);
        x.scene_update(topics::MAP_PRED, s, map_pred)?;
        x.planning(s, pred, ground, &mut skipped)?;
    }
    let meta = BTreeMap::from([
        ("frames".to_string(), samples.len().to_string()),
        ("scenes".to_string(), scenes.join(",")),
        ("skipped_non_finite".to_string(), skipped.to_string()),
    ]);
    x.w.metadata("momad-export", meta)
        .map_err(|e| x.mcap_err(e))?;
    let messages = x.w.messages();
    let Export {
        w,
        path: _,
        channels: _,
        counts,
    } = x;
    w.finish().map_err(|source| ExportError::Mcap {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(ExportSummary {
        path: path.to_path_buf(),
        frames: samples.len(),
        scenes: scenes.len(),
        messages,
        topics: counts,
        skipped_non_finite: skipped,
        bytes: 0,
    })
}

impl Export<'_> {
    /// Every topic's channel, in the order the module docs list them.
    fn open_channels(&mut self) -> Result<(), ExportError> {
        self.channel("foxglove.FrameTransform", topics::TF)?;
        self.channel("foxglove.PoseInFrame", topics::POSE)?;
        for cam in CAMERAS {
            self.channel("foxglove.CompressedImage", &topics::image(cam))?;
            self.channel("foxglove.CameraCalibration", &topics::camera_info(cam))?;
        }
        for topic in [
            topics::GT_BOXES,
            topics::DETECTIONS,
            topics::MOTION,
            topics::MAP_GT,
            topics::MAP_PRED,
            topics::CANDIDATES,
        ] {
            self.channel("foxglove.SceneUpdate", topic)?;
        }
        self.channel("foxglove.PosesInFrame", topics::SELECTED)?;
        self.channel("foxglove.PosesInFrame", topics::GT_PLAN)?;
        Ok(())
    }

    /// The frame's transforms (the sensors' static ones at a scene's first frame) and ego pose.
    fn poses(&mut self, s: &Sample, new_scene: bool) -> Result<(), ExportError> {
        for tf in foxglove_frame::transforms(s, new_scene) {
            self.write(topics::TF, s.timestamp_us, &tf)?;
        }
        self.write(topics::POSE, s.timestamp_us, &foxglove_frame::ego_pose(s))
    }

    /// The frame's images and calibrations; `jpeg(ci)` reads camera `ci`'s JPEG.
    fn cameras(
        &mut self,
        s: &Sample,
        jpeg: impl Fn(usize) -> Result<Vec<u8>, SourceError>,
    ) -> Result<(), ExportError> {
        for (ci, cam) in s.cameras.iter().enumerate() {
            let channel = if CAMERAS.contains(&cam.channel.as_str()) {
                cam.channel.as_str()
            } else {
                continue;
            };
            let bytes = jpeg(ci).map_err(|source| ExportError::Image {
                token: s.token.clone(),
                camera: cam.channel.clone(),
                source,
            })?;
            let image = foxglove_frame::camera_image(cam, &bytes);
            self.write(&topics::image(channel), s.timestamp_us, &image)?;
            let info = foxglove_frame::camera_calibration(cam);
            self.write(&topics::camera_info(channel), s.timestamp_us, &info)?;
        }
        Ok(())
    }

    /// The candidate plans, the selected plan and the GT plan.
    fn planning(
        &mut self,
        s: &Sample,
        pred: &FramePrediction,
        ground: f64,
        skipped: &mut usize,
    ) -> Result<(), ExportError> {
        let t_us = s.timestamp_us;
        let t = Time::from_us(t_us);
        let (candidates, selected) = match &pred.plan {
            Some(plan) => plan_markers(plan, t, ground, skipped),
            None => (Vec::new(), None),
        };
        self.scene_update(topics::CANDIDATES, s, candidates)?;
        if let Some(poses) = selected {
            self.write(
                topics::SELECTED,
                t_us,
                &PosesInFrame {
                    timestamp: t,
                    frame_id: LIDAR_FRAME.into(),
                    poses,
                },
            )?;
        }
        let gt_future = s.ego_future.positions();
        let valid = s.ego_future.valid_prefix();
        self.write(
            topics::GT_PLAN,
            t_us,
            &PosesInFrame {
                timestamp: t,
                frame_id: LIDAR_FRAME.into(),
                poses: path_poses(&gt_future[..valid], ground),
            },
        )?;
        Ok(())
    }
}

fn entity(t: Time, id: String) -> SceneEntity {
    SceneEntity::new(t, LIDAR_FRAME, id)
}

/// The GT boxes of a frame.
fn gt_box_entities(s: &Sample, t: Time) -> Vec<SceneEntity> {
    s.boxes
        .iter()
        .map(|b| {
            let mut e = entity(
                t,
                format!(
                    "gt-{}",
                    b.instance_token.chars().take(8).collect::<String>()
                ),
            );
            e.metadata = vec![
                kv("category", &b.category),
                kv("instance", &b.instance_token),
            ];
            let c = b
                .label
                .map_or(color(0.6, 0.6, 0.6, 1.0), |l| det_color(l.index()));
            e.cubes.push(CubePrimitive {
                pose: yaw_pose(b.center[0], b.center[1], b.center[2], f64::from(b.yaw)),
                size: Vector3 {
                    x: f64::from(b.size_lwh[0]),
                    y: f64::from(b.size_lwh[1]),
                    z: f64::from(b.size_lwh[2]),
                },
                color: Color { a: 0.35, ..c },
            });
            e
        })
        .collect()
}

/// The GT map elements of a frame.
fn map_gt_entities(s: &Sample, t: Time, ground: f64) -> Vec<SceneEntity> {
    s.map
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut e = entity(t, format!("map-gt-{i}"));
            e.metadata = vec![kv("class", m.class.name())];
            e.lines.push(line_strip(
                path_points(None, &m.points, ground),
                map_color(m.class.index()),
                0.15,
            ));
            e
        })
        .collect()
}

/// The detected boxes above the score threshold and their motion forecasts; non-finite ones
/// are counted in `skipped`.
fn detection_entities(
    pred: &FramePrediction,
    t: Time,
    opts: &ExportOptions,
    skipped: &mut usize,
) -> (Vec<SceneEntity>, Vec<SceneEntity>) {
    let mut detections = Vec::new();
    let mut motion = Vec::new();
    for (i, b) in pred.boxes.iter().enumerate() {
        if b.score < opts.box_score_threshold {
            continue;
        }
        let box_ok = finite(
            b.center
                .into_iter()
                .chain(b.size_lwh)
                .chain([b.yaw, b.score])
                .chain(b.velocity),
        );
        if !box_ok {
            *skipped += 1;
            continue;
        }
        let mut e = entity(t, format!("det-{i}"));
        e.metadata = vec![
            kv("class", det_name(b.label)),
            kv("score", format!("{:.3}", b.score)),
            kv("instance_id", b.instance_id),
            kv(
                "velocity",
                format!("{:.2},{:.2}", b.velocity[0], b.velocity[1]),
            ),
        ];
        e.cubes.push(CubePrimitive {
            pose: yaw_pose(
                f64::from(b.center[0]),
                f64::from(b.center[1]),
                f64::from(b.center[2]),
                f64::from(b.yaw),
            ),
            size: Vector3 {
                x: f64::from(b.size_lwh[0]),
                y: f64::from(b.size_lwh[1]),
                z: f64::from(b.size_lwh[2]),
            },
            color: Color {
                a: 0.25 + 0.6 * f64::from(b.score.clamp(0.0, 1.0)),
                ..det_color(b.label)
            },
        });
        detections.push(e);
        let Some(f) = &b.motion else { continue };
        let best = f.scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut m = entity(t, format!("motion-{i}"));
        m.metadata = vec![
            kv("class", det_name(b.label)),
            kv("score", format!("{:.3}", b.score)),
        ];
        let start = Some([f64::from(b.center[0]), f64::from(b.center[1])]);
        for (mode, pts) in f.modes.iter().enumerate() {
            let score = f.scores.get(mode).copied().unwrap_or(0.0);
            if !finite(pts.iter().flatten().copied().chain([score])) {
                *skipped += 1;
                continue;
            }
            let top = score >= best;
            let c = Color {
                a: if top {
                    0.95
                } else {
                    0.2 + 0.5 * f64::from(score.clamp(0.0, 1.0))
                },
                ..det_color(b.label)
            };
            m.lines.push(line_strip(
                path_points(start, pts, f64::from(b.center[2])),
                c,
                if top { 0.12 } else { 0.06 },
            ));
        }
        if !m.lines.is_empty() {
            motion.push(m);
        }
    }
    (detections, motion)
}

/// The predicted map elements above the score threshold; non-finite ones are counted in
/// `skipped`.
fn map_pred_entities(
    pred: &FramePrediction,
    t: Time,
    ground: f64,
    opts: &ExportOptions,
    skipped: &mut usize,
) -> Vec<SceneEntity> {
    let mut map_pred = Vec::new();
    for (i, m) in pred.map.iter().enumerate() {
        if m.score < opts.map_score_threshold {
            continue;
        }
        if !finite(m.points.iter().flatten().copied().chain([m.score])) {
            *skipped += 1;
            continue;
        }
        let mut e = entity(t, format!("map-pred-{i}"));
        e.metadata = vec![
            kv("class", map_name(m.label)),
            kv("score", format!("{:.3}", m.score)),
        ];
        let c = Color {
            a: 0.25 + 0.7 * f64::from(m.score.clamp(0.0, 1.0)),
            ..map_color(m.label)
        };
        e.lines
            .push(line_strip(path_points(None, &m.points, ground), c, 0.1));
        map_pred.push(e);
    }
    map_pred
}

/// The candidate line strips (coloured by score, min–max over the frame) and the selected plan's
/// poses (`None` when it is not finite).
fn plan_markers(
    plan: &PlanPrediction,
    t: Time,
    ground: f64,
    skipped: &mut usize,
) -> (Vec<SceneEntity>, Option<Vec<Pose>>) {
    let ok: Vec<bool> = plan
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| {
            finite(
                c.iter()
                    .flatten()
                    .copied()
                    .chain(plan.scores.get(i).copied()),
            )
        })
        .collect();
    let scores: Vec<f64> = plan
        .scores
        .iter()
        .zip(&ok)
        .filter(|(_, ok)| **ok)
        .map(|(&s, _)| f64::from(s))
        .collect();
    let (lo, hi) = scores
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
    // Candidates are command-major; an unexpected count is shown as modes of command 0.
    let commands = momad_dataloader::classes::Command::COUNT;
    let modes = if plan.candidates.len().is_multiple_of(commands) {
        plan.candidates.len() / commands
    } else {
        0
    };
    let mut entities = Vec::new();
    for (i, c) in plan.candidates.iter().enumerate() {
        if !ok[i] {
            *skipped += 1;
            continue;
        }
        let score = f64::from(plan.scores.get(i).copied().unwrap_or(0.0));
        let norm = if hi > lo {
            (score - lo) / (hi - lo)
        } else {
            0.5
        };
        let mut e = SceneEntity::new(t, LIDAR_FRAME, format!("candidate-{i}"));
        let (command, mode) = if modes > 0 {
            (i / modes, i % modes)
        } else {
            (0, i)
        };
        e.metadata = vec![
            kv("command", command),
            kv("mode", mode),
            kv("score", format!("{score:.4}")),
            kv("selected", i == plan.selected_mode),
        ];
        let thickness = if i == plan.selected_mode { 0.18 } else { 0.08 };
        e.lines.push(line_strip(
            path_points(Some([0.0, 0.0]), c, ground),
            score_color(norm),
            thickness,
        ));
        entities.push(e);
    }
    let selected = if finite(plan.trajectory.iter().flatten().copied()) {
        Some(path_poses(&plan.trajectory, ground))
    } else {
        *skipped += 1;
        None
    };
    (entities, selected)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    const ZERO: Time = Time { sec: 0, nsec: 0 };

    #[test]
    fn poses_face_their_segment() {
        let poses = path_poses(&[[0.0, 2.0], [2.0, 2.0]], -1.8);
        assert_eq!(poses.len(), 3);
        let yaw = |p: &Pose| {
            let q = DQuat::from_xyzw(
                p.orientation.x,
                p.orientation.y,
                p.orientation.z,
                p.orientation.w,
            );
            q.mul_vec3(DVec3::X).y.atan2(q.mul_vec3(DVec3::X).x)
        };
        assert!(
            (yaw(&poses[0]) - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "origin faces forward (lidar +y)"
        );
        assert!((yaw(&poses[1]) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(
            yaw(&poses[2]).abs() < 1e-12,
            "second segment goes right (+x)"
        );
        assert_eq!(poses[2].position.z, -1.8);
    }

    #[test]
    fn candidates_are_coloured_by_score_and_non_finite_ones_dropped() {
        let plan = PlanPrediction {
            command: 2,
            candidates: (0..6)
                .map(|i| {
                    vec![
                        [i as f32, 1.0],
                        [i as f32, if i == 4 { f32::NAN } else { 2.0 }],
                    ]
                })
                .collect(),
            scores: vec![0.1, 0.5, 0.9, 0.3, 0.7, 0.2],
            selected_mode: 2,
            trajectory: vec![[2.0, 1.0], [2.0, 2.0]],
            ttm_index: None,
            ego_status: vec![],
        };
        let mut skipped = 0;
        let (entities, selected) = plan_markers(&plan, ZERO, 0.0, &mut skipped);
        assert_eq!(skipped, 1);
        assert_eq!(entities.len(), 5);
        let best = entities
            .iter()
            .find(|e| e.id == "candidate-2")
            .map(|e| e.lines[0].color);
        let worst = entities
            .iter()
            .find(|e| e.id == "candidate-0")
            .map(|e| e.lines[0].color);
        assert_eq!(
            best,
            Some(score_color(1.0)),
            "the highest finite score is red"
        );
        assert_eq!(worst, Some(score_color(0.0)), "the lowest is blue");
        assert!(entities.iter().any(|e| {
            e.metadata
                .iter()
                .any(|m| m.key == "selected" && m.value == "true")
        }));
        assert_eq!(
            entities[0].lines[0].points.len(),
            3,
            "lines start at the ego"
        );
        assert_eq!(selected.map(|p| p.len()), Some(3));
    }
}
