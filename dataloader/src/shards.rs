//! MCAP scene shards: one zstd-compressed, indexed MCAP file per scene with nuscenes2mcap-style
//! topics, so Foxglove opens them, plus `/momad/sample`, a channel of our own carrying every
//! assembled [`Sample`], so training can stream from shards alone.
//!
//! Topics (JSON encoding, Foxglove schema names): `/tf` (`foxglove.FrameTransform`: `map →
//! base_link` per keyframe, `base_link → CAM_* / LIDAR_TOP` once), `/CAM_*/image_rect_compressed`
//! (`foxglove.CompressedImage`, the original JPEG bytes), `/CAM_*/camera_info`
//! (`foxglove.CameraCalibration`), `/markers/annotations` (`foxglove.SceneUpdate`, one cube per
//! box in `map`), `/pose` (`foxglove.PoseInFrame`, the ego pose in `map`), `/LIDAR_TOP`
//! (`foxglove.PointCloud`, the keyframe's `x, y, z` in `LIDAR_TOP`: the dense depth targets, so
//! training from shards equals training from the tree), `/momad/sample` (`momad.Sample`). Keyframe messages are logged at the LIDAR_TOP keyframe time; each message's
//! own `timestamp` is its sensor time (as nuscenes2mcap). A `scene-info` metadata record names the
//! scene. Files are written with single-threaded compression so they are byte-identical across runs.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use base64::Engine as _;

use crate::classes::CAMERAS;
use crate::foxglove::{
    Color, CompressedImage, CubePrimitive, KeyValuePair, PointCloud, Pose, Quaternion, SceneEntity,
    SceneUpdate, Time, Vector3,
};
use crate::foxglove_frame::{self, LIDAR_FRAME};
use crate::foxglove_writer::FoxgloveWriter;
use crate::sample::Sample;
use crate::source::{FrameSource, SourceError, canonical_order};

/// Topic of the assembled samples.
pub const SAMPLE_TOPIC: &str = "/momad/sample";
/// Topic of the lidar point clouds (`foxglove.PointCloud`, `x, y, z` in `LIDAR_TOP`).
pub const LIDAR_TOPIC: &str = "/LIDAR_TOP";
/// Schema name of [`SAMPLE_TOPIC`].
pub const SAMPLE_SCHEMA: &str = "momad.Sample";
/// File holding the shard folder's split definitions (`{split: [scene names]}`).
pub const SPLITS_FILE: &str = "splits.json";

/// What [`pack`] wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PackSummary {
    /// Shard files written.
    pub files: usize,
    /// Samples packed.
    pub samples: usize,
    /// Messages written.
    pub messages: usize,
    /// Bytes written.
    pub bytes: u64,
}

fn shard_err(path: &Path, reason: impl ToString) -> SourceError {
    SourceError::Shard {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Writes one shard per scene of `source` into `out` (created if missing), plus `splits`
/// (written as `splits.json`, so split names resolve without the tree). `progress(done, total)` is
/// called after each scene.
///
/// # Errors
/// Any read error of the source or write error of a shard, naming the file.
pub fn pack(
    source: &dyn FrameSource,
    splits: &BTreeMap<String, Vec<String>>,
    out: &Path,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PackSummary, SourceError> {
    std::fs::create_dir_all(out).map_err(|e| SourceError::Io {
        path: out.to_path_buf(),
        source: e,
    })?;
    let samples = source.samples();
    let mut scenes: Vec<(String, Vec<usize>)> = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        match scenes.last_mut() {
            Some((name, idx)) if *name == s.scene_name => idx.push(i),
            _ => scenes.push((s.scene_name.clone(), vec![i])),
        }
    }
    let mut summary = PackSummary::default();
    for (done, (scene, idx)) in scenes.iter().enumerate() {
        let path = out.join(format!("{scene}.mcap"));
        let n = write_scene(source, idx, &path)?;
        summary.files += 1;
        summary.samples += idx.len();
        summary.messages += n;
        summary.bytes += std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        progress(done + 1, scenes.len());
    }
    let splits_path = out.join(SPLITS_FILE);
    let json = serde_json::to_vec_pretty(splits).map_err(|e| shard_err(&splits_path, e))?;
    std::fs::write(&splits_path, json).map_err(|source| SourceError::Io {
        path: splits_path,
        source,
    })?;
    Ok(summary)
}

fn write_scene(source: &dyn FrameSource, idx: &[usize], path: &Path) -> Result<usize, SourceError> {
    let samples = source.samples();
    let mut shard = SceneShard::create(path)?;
    for (k, &i) in idx.iter().enumerate() {
        shard.frame(source, i, k == 0)?;
    }
    shard.finish(&samples[idx[0]], idx.len())
}

/// One scene's shard being written: its writer and channel ids.
struct SceneShard<'a> {
    path: &'a Path,
    w: FoxgloveWriter,
    tf: u16,
    annotations: u16,
    pose: u16,
    sample: u16,
    lidar: u16,
    /// Image and calibration channels, in [`CAMERAS`] order.
    cameras: Vec<(u16, u16)>,
}

impl<'a> SceneShard<'a> {
    /// Creates the file and registers every topic.
    fn create(path: &'a Path) -> Result<Self, SourceError> {
        let file = File::create(path).map_err(|e| SourceError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let mut w = FoxgloveWriter::new(file).map_err(|e| shard_err(path, e))?;
        let mut channel =
            |schema: &str, topic: &str| w.channel(schema, topic).map_err(|e| shard_err(path, e));
        let tf = channel("foxglove.FrameTransform", "/tf")?;
        let annotations = channel("foxglove.SceneUpdate", "/markers/annotations")?;
        let pose = channel("foxglove.PoseInFrame", "/pose")?;
        let sample = channel(SAMPLE_SCHEMA, SAMPLE_TOPIC)?;
        let lidar = channel("foxglove.PointCloud", LIDAR_TOPIC)?;
        let mut cameras = Vec::new();
        for cam in CAMERAS {
            cameras.push((
                channel(
                    "foxglove.CompressedImage",
                    &format!("/{cam}/image_rect_compressed"),
                )?,
                channel("foxglove.CameraCalibration", &format!("/{cam}/camera_info"))?,
            ));
        }
        Ok(Self {
            path,
            w,
            tf,
            annotations,
            pose,
            sample,
            lidar,
            cameras,
        })
    }

    fn write(
        &mut self,
        channel: u16,
        log_us: i64,
        msg: &dyn erased::Json,
    ) -> Result<(), SourceError> {
        let data = msg.to_json().map_err(|e| shard_err(self.path, e))?;
        self.w
            .write(channel, log_us, &data)
            .map_err(|e| shard_err(self.path, e))
    }

    /// Every message of sample `i`; `first` adds the static sensor transforms.
    fn frame(
        &mut self,
        source: &dyn FrameSource,
        i: usize,
        first: bool,
    ) -> Result<(), SourceError> {
        let s = &source.samples()[i];
        let t = s.timestamp_us;
        for tf in foxglove_frame::transforms(s, first) {
            self.write(self.tf, t, &tf)?;
        }
        self.write(self.pose, t, &foxglove_frame::ego_pose(s))?;
        if let Some(points) = source.lidar_points(i)? {
            let cloud = PointCloud::xyz(Time::from_us(t), LIDAR_FRAME, &points);
            self.write(self.lidar, t, &cloud)?;
        }
        for (ci, cam) in s.cameras.iter().enumerate() {
            let ch = CAMERAS.iter().position(|c| *c == cam.channel).unwrap_or(ci);
            let (image, info) = self.cameras[ch];
            let bytes = source.jpeg(i, ci)?;
            self.write(image, t, &foxglove_frame::camera_image(cam, &bytes))?;
            self.write(info, t, &foxglove_frame::camera_calibration(cam))?;
        }
        self.annotations(s)?;
        self.write(self.sample, t, s)
    }

    /// The GT boxes as cubes in the `map` frame, half a second each.
    fn annotations(&mut self, s: &Sample) -> Result<(), SourceError> {
        let t = s.timestamp_us;
        let mut entities = Vec::new();
        for b in &s.boxes {
            let g = &b.global;
            let q = crate::geometry::quat_from_wxyz(g.rotation_wxyz);
            let mut e = SceneEntity::new(
                Time::from_us(t),
                "map",
                b.instance_token.chars().take(8).collect(),
            );
            e.lifetime = Time {
                sec: 0,
                nsec: 500_000_000,
            };
            e.metadata.push(KeyValuePair {
                key: "category".into(),
                value: b.category.clone(),
            });
            e.cubes.push(CubePrimitive {
                pose: Pose {
                    position: Vector3 {
                        x: g.translation[0],
                        y: g.translation[1],
                        z: g.translation[2],
                    },
                    orientation: Quaternion::from_glam(q),
                },
                size: Vector3 {
                    x: g.size_wlh[1],
                    y: g.size_wlh[0],
                    z: g.size_wlh[2],
                },
                color: category_color(&b.category),
            });
            entities.push(e);
        }
        self.write(
            self.annotations,
            t,
            &SceneUpdate {
                deletions: Vec::new(),
                entities,
            },
        )
    }

    /// The scene's metadata and the MCAP summary; returns the message count.
    fn finish(mut self, first: &Sample, samples: usize) -> Result<usize, SourceError> {
        let path = self.path;
        self.w
            .metadata(
                "scene-info",
                BTreeMap::from([
                    ("name".to_string(), first.scene_name.clone()),
                    ("scene_token".to_string(), first.scene_token.clone()),
                    ("location".to_string(), first.location.clone()),
                    ("samples".to_string(), samples.to_string()),
                ]),
            )
            .map_err(|e| shard_err(path, e))?;
        let messages = self.w.messages();
        self.w.finish().map_err(|e| shard_err(path, e))?;
        Ok(messages)
    }
}

mod erased {
    /// Object-safe JSON serialisation for the message writer.
    pub trait Json {
        fn to_json(&self) -> Result<Vec<u8>, serde_json::Error>;
    }
    impl<T: serde::Serialize> Json for T {
        fn to_json(&self) -> Result<Vec<u8>, serde_json::Error> {
            serde_json::to_vec(self)
        }
    }
}

fn category_color(category: &str) -> Color {
    let (r, g, b) = if category.starts_with("vehicle.") {
        (1.0, 0.62, 0.0)
    } else if category.starts_with("human.") {
        (0.0, 0.0, 0.9)
    } else {
        (0.44, 0.5, 0.56)
    };
    Color { r, g, b, a: 0.5 }
}

/// Reads a shard folder: samples up front, JPEGs lazily per scene with a small LRU cache.
pub struct ShardSource {
    dir: PathBuf,
    samples: Vec<Sample>,
    scene_file: HashMap<String, PathBuf>,
    splits: BTreeMap<String, Vec<String>>,
    cache: Mutex<VecDeque<(String, Arc<SceneImages>)>>,
    cache_scenes: usize,
}

/// JPEG bytes of one scene keyed by (camera channel, sensor timestamp µs), and its lidar points
/// keyed by (`LIDAR_TOP`, keyframe µs) as packed little-endian `x, y, z` floats.
type SceneImages = HashMap<(String, i64), Vec<u8>>;

impl ShardSource {
    /// Opens every `*.mcap` in `dir` (sorted by name), keeping the samples of the scenes in
    /// `scenes` (all scenes when `None`).
    ///
    /// # Errors
    /// A missing folder, an unreadable or malformed shard (naming the file), or a sample message
    /// that does not parse.
    pub fn open(dir: &Path, scenes: Option<&[String]>) -> Result<Self, SourceError> {
        let rd = std::fs::read_dir(dir).map_err(|source| SourceError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(shard_err(
                dir,
                "no .mcap shards in this folder (write them with `momad data pack`)",
            ));
        }
        let mut samples = Vec::new();
        let mut scene_file = HashMap::new();
        for f in &files {
            let bytes = std::fs::read(f).map_err(|source| SourceError::Io {
                path: f.clone(),
                source,
            })?;
            let stream = mcap::MessageStream::new(&bytes).map_err(|e| shard_err(f, e))?;
            let mut n = 0usize;
            for m in stream {
                let m = m.map_err(|e| shard_err(f, e))?;
                if m.channel.topic != SAMPLE_TOPIC {
                    continue;
                }
                let s: Sample = serde_json::from_slice(&m.data)
                    .map_err(|e| shard_err(f, format!("bad sample: {e}")))?;
                if scenes.is_none_or(|keep| keep.contains(&s.scene_name)) {
                    scene_file.insert(s.scene_name.clone(), f.clone());
                    samples.push(s);
                }
                n += 1;
            }
            if n == 0 {
                return Err(shard_err(f, format!("no {SAMPLE_TOPIC} messages")));
            }
        }
        canonical_order(&mut samples);
        let splits_path = dir.join(SPLITS_FILE);
        let splits = match std::fs::read(&splits_path) {
            Ok(b) => serde_json::from_slice(&b).map_err(|e| shard_err(&splits_path, e))?,
            Err(_) => BTreeMap::new(),
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            samples,
            scene_file,
            splits,
            cache: Mutex::new(VecDeque::new()),
            cache_scenes: 4,
        })
    }

    /// Split definitions stored next to the shards.
    pub fn splits(&self) -> &BTreeMap<String, Vec<String>> {
        &self.splits
    }

    fn scene_images(&self, scene: &str) -> Result<Arc<SceneImages>, SourceError> {
        if let Ok(cache) = self.cache.lock()
            && let Some((_, imgs)) = cache.iter().find(|(s, _)| s == scene)
        {
            return Ok(imgs.clone());
        }
        let path = self
            .scene_file
            .get(scene)
            .ok_or_else(|| shard_err(&self.dir, format!("no shard for {scene}")))?;
        let bytes = std::fs::read(path).map_err(|source| SourceError::Io {
            path: path.clone(),
            source,
        })?;
        let mut imgs = SceneImages::new();
        for m in mcap::MessageStream::new(&bytes).map_err(|e| shard_err(path, e))? {
            let m = m.map_err(|e| shard_err(path, e))?;
            if m.channel.topic == LIDAR_TOPIC {
                let cloud: PointCloud =
                    serde_json::from_slice(&m.data).map_err(|e| shard_err(path, e))?;
                let points = cloud
                    .to_xyz()
                    .map_err(|e| shard_err(path, format!("{LIDAR_TOPIC}: {e}")))?;
                let us =
                    cloud.timestamp.sec as i64 * 1_000_000 + cloud.timestamp.nsec as i64 / 1000;
                let bytes = points
                    .iter()
                    .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
                    .collect();
                imgs.insert((LIDAR_FRAME.to_string(), us), bytes);
                continue;
            }
            if !m.channel.topic.ends_with("/image_rect_compressed") {
                continue;
            }
            let img: CompressedImage =
                serde_json::from_slice(&m.data).map_err(|e| shard_err(path, e))?;
            let data = base64::engine::general_purpose::STANDARD
                .decode(img.data)
                .map_err(|e| shard_err(path, e))?;
            let us = img.timestamp.sec as i64 * 1_000_000 + img.timestamp.nsec as i64 / 1000;
            imgs.insert((img.frame_id, us), data);
        }
        let imgs = Arc::new(imgs);
        if let Ok(mut cache) = self.cache.lock() {
            cache.push_back((scene.to_string(), imgs.clone()));
            while cache.len() > self.cache_scenes {
                cache.pop_front();
            }
        }
        Ok(imgs)
    }
}

impl FrameSource for ShardSource {
    fn samples(&self) -> &[Sample] {
        &self.samples
    }

    fn jpeg(&self, sample: usize, camera: usize) -> Result<Vec<u8>, SourceError> {
        let s = self.samples.get(sample);
        let cam = s
            .and_then(|s| s.cameras.get(camera))
            .ok_or(SourceError::OutOfRange {
                sample,
                camera,
                samples: self.samples.len(),
            })?;
        let scene = &self.samples[sample].scene_name;
        let imgs = self.scene_images(scene)?;
        imgs.get(&(cam.channel.clone(), cam.timestamp_us))
            .cloned()
            .ok_or_else(|| {
                shard_err(
                    &self.dir,
                    format!(
                        "{scene}: no {} image at {} µs",
                        cam.channel, cam.timestamp_us
                    ),
                )
            })
    }

    fn describe(&self) -> String {
        format!("shards {}", self.dir.display())
    }

    /// The points of the shard's `/LIDAR_TOP` message at the keyframe; `None` for shards packed
    /// without point clouds.
    fn lidar_points(&self, sample: usize) -> Result<Option<Vec<[f32; 3]>>, SourceError> {
        let s = crate::source::sample_at(&self.samples, sample)?;
        let data = self.scene_images(&s.scene_name)?;
        Ok(data
            .get(&(LIDAR_FRAME.to_string(), s.timestamp_us))
            .map(|bytes| {
                bytes
                    .chunks_exact(12)
                    .map(|p| {
                        let f = |o: usize| f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]);
                        [f(0), f(4), f(8)]
                    })
                    .collect()
            }))
    }
}

#[cfg(test)]
mod tests {
    use glam::{DAffine3, DQuat, DVec3};

    use super::*;
    use crate::classes::{Command, DetClass, MapClass};
    use crate::sample::{CameraInfo, GlobalBox, GtBox, MapElement, Trajectory};

    /// An in-memory source: synthetic samples, JPEG bytes derived from (sample, camera).
    struct MemSource(Vec<Sample>);

    fn fake_jpeg(sample: usize, camera: usize) -> Vec<u8> {
        let mut v = vec![0xff, 0xd8];
        v.extend((0..64).map(|i| (i * 7 + sample * 13 + camera * 31) as u8));
        v
    }

    impl FrameSource for MemSource {
        fn samples(&self) -> &[Sample] {
            &self.0
        }
        fn jpeg(&self, sample: usize, camera: usize) -> Result<Vec<u8>, SourceError> {
            Ok(fake_jpeg(sample, camera))
        }
        fn describe(&self) -> String {
            "memory".into()
        }
        fn lidar_points(&self, sample: usize) -> Result<Option<Vec<[f32; 3]>>, SourceError> {
            Ok(Some(fake_lidar(sample)))
        }
    }

    fn fake_lidar(sample: usize) -> Vec<[f32; 3]> {
        (0..5)
            .map(|i| [sample as f32, i as f32 * 0.5, -1.25 - i as f32])
            .collect()
    }

    fn sample(scene: usize, k: usize) -> Sample {
        let t = 1_600_000_000_000_000 + scene as i64 * 100_000_000 + k as i64 * 500_000;
        let ego = DAffine3::from_rotation_translation(
            DQuat::from_rotation_z(0.3 + k as f64 * 0.01),
            DVec3::new(100.0 + k as f64, 50.123456789, 0.0),
        );
        let lidar2ego = DAffine3::from_rotation_translation(
            DQuat::from_rotation_z(-std::f64::consts::FRAC_PI_2),
            DVec3::new(0.943, 0.0, 1.84),
        );
        let cameras = CAMERAS
            .iter()
            .enumerate()
            .map(|(c, ch)| CameraInfo {
                channel: ch.to_string(),
                sample_data_token: format!("sd{scene}{k}{c}"),
                filename: format!("samples/{ch}/x__{ch}__{t}.jpg"),
                timestamp_us: t + 1000 * c as i64,
                width: 320,
                height: 180,
                intrinsic: [[253.3, 0.0, 160.0], [0.0, 253.3, 90.0], [0.0, 0.0, 1.0]],
                cam2ego: DAffine3::from_translation(DVec3::new(1.7, 0.01 * c as f64, 1.5)),
                ego2global: ego,
                lidar2cam: DAffine3::IDENTITY,
                lidar2img: [[1.0 / 3.0, 0.1, 0.2, 0.3]; 4],
            })
            .collect();
        let b = GtBox {
            instance_token: format!("inst{scene}"),
            annotation_token: format!("ann{scene}{k}"),
            category: "vehicle.car".into(),
            label: Some(DetClass::Car),
            center: [1.0 / 7.0, 12.5, 0.8],
            size_lwh: [4.5, 1.9, 1.6],
            yaw: 0.1,
            velocity: if k == 0 { None } else { Some([0.5, 3.25]) },
            num_lidar_pts: 42,
            num_radar_pts: 0,
            future: Trajectory {
                offsets: vec![[0.1, 1.0]; 12],
                mask: vec![true; 12],
            },
            global: GlobalBox {
                translation: [110.0, 60.0, 0.8],
                size_wlh: [1.9, 4.5, 1.6],
                rotation_wxyz: [0.99, 0.0, 0.0, 0.141],
                velocity_xy: None,
                attribute: Some("vehicle.moving".into()),
            },
        };
        Sample {
            token: format!("s{scene}{k}"),
            scene_token: format!("scene{scene}"),
            scene_name: format!("scene-{:04}", scene + 1),
            location: "boston-seaport".into(),
            timestamp_us: t,
            frame_index: k,
            scene_len: 3,
            lidar_token: format!("lidar{scene}{k}"),
            lidar_filename: format!("samples/LIDAR_TOP/x__LIDAR_TOP__{t}.pcd.bin"),
            lidar2ego,
            ego2global: ego,
            cameras,
            boxes: vec![b],
            ego_future: Trajectory {
                offsets: vec![[0.0, 2.5]; 12],
                mask: (0..12).map(|i| i < 10).collect(),
            },
            command: Command::Straight,
            command_6s: Command::Left,
            ego_status: [0.1, 0.2, 9.81, 0.0, 0.0, 0.01, 5.0, 0.0, 0.0, 0.02],
            map: vec![MapElement {
                class: MapClass::Divider,
                points: vec![[-1.75, -30.0], [-1.75, 30.0]],
                closed: false,
            }],
        }
    }

    #[test]
    fn pack_then_read_yields_identical_samples_and_jpegs() {
        let samples: Vec<Sample> = (0..2)
            .flat_map(|s| (0..3).map(move |k| sample(s, k)))
            .collect();
        let src = MemSource(samples.clone());
        let dir = std::env::temp_dir().join(format!("momad-shards-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let splits = BTreeMap::from([("synth_val".to_string(), vec!["scene-0002".to_string()])]);
        let mut calls = 0;
        let summary = pack(&src, &splits, &dir, &mut |_, _| calls += 1).unwrap();
        assert_eq!((summary.files, summary.samples, calls), (2, 6, 2));
        let shards = ShardSource::open(&dir, None).unwrap();
        assert_eq!(shards.samples(), &samples[..]);
        assert_eq!(shards.splits(), &splits);
        for i in 0..samples.len() {
            for c in 0..6 {
                assert_eq!(
                    shards.jpeg(i, c).unwrap(),
                    fake_jpeg(i, c),
                    "sample {i} camera {c}"
                );
            }
            assert_eq!(shards.lidar_points(i).unwrap(), Some(fake_lidar(i)));
        }
        let only = ShardSource::open(&dir, Some(&["scene-0002".to_string()])).unwrap();
        assert_eq!(only.samples(), &samples[3..]);
        // Byte-identical on a second write.
        let dir2 = dir.with_extension("again");
        let _ = std::fs::remove_dir_all(&dir2);
        pack(&src, &splits, &dir2, &mut |_, _| {}).unwrap();
        for f in ["scene-0001.mcap", "scene-0002.mcap"] {
            assert_eq!(
                std::fs::read(dir.join(f)).unwrap(),
                std::fs::read(dir2.join(f)).unwrap(),
                "{f}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&dir2);
    }

    #[test]
    fn empty_or_corrupt_folders_are_errors_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("momad-shards-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let e = ShardSource::open(&dir, None).err().unwrap();
        assert!(e.to_string().contains("no .mcap shards"), "{e}");
        std::fs::write(dir.join("scene-0001.mcap"), b"not an mcap").unwrap();
        let e = ShardSource::open(&dir, None).err().unwrap();
        assert!(e.to_string().contains("scene-0001.mcap"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
