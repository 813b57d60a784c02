//! Test fixture: writes tiny, devkit-loadable nuScenes v1.0 trees from a programmatic spec
//! (analytic ego and object motion, so tests can hand-compute every expected value), as the
//! reader's typed records through [`TreeBuilder`].

use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

use momad_dataloader::nuscenes::tables::{
    CalibratedSensor, EgoPose, Instance, Log, Map, Modality, Sample, SampleAnnotation, SampleData,
    Scene,
};
use momad_dataloader::nuscenes::{LineLayer, PolygonLayer};
use serde_json::{Value, json};

use crate::{TreeBuilder, chain_links};

/// Camera channels with optical-axis yaw in the ego frame (deg), mount point and keyframe time
/// offset after the sample time (µs), like nuScenes.
pub const CAMERAS: [(&str, f64, [f64; 3], i64); 6] = [
    ("CAM_FRONT", 0.0, [1.70, 0.016, 1.51], 12_500),
    ("CAM_FRONT_RIGHT", -55.0, [1.55, -0.493, 1.50], 20_800),
    ("CAM_FRONT_LEFT", 55.0, [1.52, 0.495, 1.51], 4_100),
    ("CAM_BACK", 180.0, [0.028, 0.003, 1.58], 45_700),
    ("CAM_BACK_LEFT", 110.0, [1.04, 0.485, 1.59], -8_300),
    ("CAM_BACK_RIGHT", -110.0, [1.01, -0.481, 1.56], 37_300),
];
/// LIDAR_TOP mount point in the ego frame.
pub const LIDAR_TRANSLATION: [f64; 3] = [0.943, 0.0, 1.84];
/// The four map locations.
pub const LOCATIONS: [&str; 4] = [
    "singapore-onenorth",
    "singapore-hollandvillage",
    "singapore-queenstown",
    "boston-seaport",
];
/// Whole-tree spec.
#[derive(Debug, Clone)]
pub struct TreeSpec {
    /// Version folder name.
    pub version: String,
    /// Scenes.
    pub scenes: Vec<SceneSpec>,
    /// Camera image size (px).
    pub image_size: (u32, u32),
    /// Focal length of the cameras (px).
    pub focal: f64,
    /// Extra roll, pitch (rad) of the LIDAR_TOP mount (exercises full 3-D transforms).
    pub lidar_tilt: (f64, f64),
    /// Lidar sweeps between two keyframes.
    pub lidar_sweeps: usize,
    /// Write `splits.json` with `synth_all` = every scene.
    pub splits_json: bool,
}

/// One scene: the ego drives an arc `yaw(t) = yaw0 + yaw_rate·t` at constant `speed`.
#[derive(Debug, Clone)]
pub struct SceneSpec {
    /// `scene-NNNN`.
    pub name: String,
    /// Map location.
    pub location: String,
    /// Log file name.
    pub logfile: String,
    /// Time of sample 0 (µs).
    pub t0_us: i64,
    /// Number of samples (2 Hz).
    pub n_samples: usize,
    /// Ego start position (global m).
    pub start: [f64; 2],
    /// Initial heading (rad).
    pub yaw0: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Annotated objects.
    pub objects: Vec<ObjSpec>,
    /// Write `can_bus/<name>_{pose,steeranglefeedback}.json`.
    pub can_bus: bool,
    /// Write a straight road along the initial heading into the location's map expansion.
    pub road: bool,
}

/// One object: starts at `local_xy` in the ego frame at t0 and moves straight at `speed` along
/// `yaw0 + rel_heading`.
#[derive(Debug, Clone)]
pub struct ObjSpec {
    /// Name (token stem).
    pub name: String,
    /// Category name.
    pub category: String,
    /// `[w, l, h]`.
    pub wlh: [f64; 3],
    /// Start position in the ego frame at t0 (x forward, y left).
    pub local_xy: [f64; 2],
    /// Heading relative to the ego's initial heading.
    pub rel_heading: f64,
    /// Speed (m/s).
    pub speed: f64,
    /// Attribute name.
    pub attribute: Option<String>,
    /// `num_lidar_pts` of every annotation.
    pub lidar_pts: u32,
    /// `num_radar_pts` of every annotation.
    pub radar_pts: u32,
    /// First annotated sample.
    pub first: usize,
    /// Number of annotated samples (`usize::MAX` = to the scene end).
    pub count: usize,
}

impl ObjSpec {
    /// A car-like object annotated in every sample with 10 lidar points.
    pub fn new(
        name: &str,
        category: &str,
        local_xy: [f64; 2],
        rel_heading: f64,
        speed: f64,
    ) -> Self {
        Self {
            name: name.into(),
            category: category.into(),
            wlh: [1.9, 4.6, 1.6],
            local_xy,
            rel_heading,
            speed,
            attribute: None,
            lidar_pts: 10,
            radar_pts: 0,
            first: 0,
            count: usize::MAX,
        }
    }
}

impl SceneSpec {
    /// A scene with no objects, no road and no CAN bus.
    pub fn new(name: &str, location: &str, n_samples: usize, speed: f64, yaw_rate: f64) -> Self {
        Self {
            name: name.into(),
            location: location.into(),
            logfile: format!("n015-2018-07-24-11-22-45+0800-{name}"),
            t0_us: 1_532_402_927_647_951,
            n_samples,
            start: [60.0, 60.0],
            yaw0: 0.3,
            speed,
            yaw_rate,
            objects: Vec::new(),
            can_bus: false,
            road: false,
        }
    }

    /// Ego position, rotation `[w, x, y, z]` and yaw at `t_us`.
    pub fn ego(&self, t_us: i64) -> ([f64; 3], [f64; 4], f64) {
        let t = (t_us - self.t0_us) as f64 * 1e-6;
        let yaw = self.yaw0 + self.yaw_rate * t;
        let (x, y) = if self.yaw_rate.abs() < 1e-12 {
            (
                self.start[0] + self.speed * t * self.yaw0.cos(),
                self.start[1] + self.speed * t * self.yaw0.sin(),
            )
        } else {
            let r = self.speed / self.yaw_rate;
            (
                self.start[0] + r * (yaw.sin() - self.yaw0.sin()),
                self.start[1] - r * (yaw.cos() - self.yaw0.cos()),
            )
        };
        ([x, y, 0.0], q_yaw(yaw), yaw)
    }

    /// Ego frame at t0 → global (2-D).
    pub fn ego0_to_global(&self, p: [f64; 2]) -> [f64; 2] {
        let (c, s) = (self.yaw0.cos(), self.yaw0.sin());
        [
            self.start[0] + c * p[0] - s * p[1],
            self.start[1] + s * p[0] + c * p[1],
        ]
    }

    /// Time of sample `k`.
    pub fn sample_time(&self, k: usize) -> i64 {
        self.t0_us + k as i64 * 500_000
    }

    /// Object centre and rotation at `t_us`.
    pub fn object_state(&self, o: &ObjSpec, t_us: i64) -> ([f64; 3], [f64; 4]) {
        let xy0 = self.ego0_to_global(o.local_xy);
        let h = self.yaw0 + o.rel_heading;
        let t = (t_us - self.t0_us) as f64 * 1e-6;
        (
            [
                xy0[0] + o.speed * t * h.cos(),
                xy0[1] + o.speed * t * h.sin(),
                o.wlh[2] / 2.0,
            ],
            q_yaw(h),
        )
    }

    /// Samples in which `o` is annotated.
    pub fn annotated(&self, o: &ObjSpec) -> std::ops::Range<usize> {
        let end = o.first.saturating_add(o.count).min(self.n_samples);
        o.first.min(end)..end
    }
}

impl TreeSpec {
    /// The reference layout: `scene-0061` (singapore-onenorth, straight, CAN bus, road, 5 objects)
    /// and `scene-0103` (boston-seaport, gentle left curve, CAN bus, road, 4 objects), 5 samples each.
    pub fn two_scenes() -> Self {
        let mut s1 = SceneSpec::new("scene-0061", "singapore-onenorth", 5, 5.0, 0.0);
        s1.can_bus = true;
        s1.road = true;
        s1.objects = vec![
            ObjSpec {
                attribute: Some("vehicle.moving".into()),
                ..ObjSpec::new("lead_car", "vehicle.car", [14.0, 0.0], 0.0, 5.5)
            },
            ObjSpec {
                wlh: [1.8, 4.3, 1.5],
                attribute: Some("vehicle.parked".into()),
                ..ObjSpec::new("parked_car", "vehicle.car", [9.0, -5.0], 0.0, 0.0)
            },
            ObjSpec {
                wlh: [0.6, 0.7, 1.75],
                attribute: Some("pedestrian.moving".into()),
                ..ObjSpec::new(
                    "ped",
                    "human.pedestrian.adult",
                    [18.0, -6.0],
                    FRAC_PI_2,
                    1.2,
                )
            },
            ObjSpec {
                wlh: [2.4, 0.5, 1.0],
                lidar_pts: 0,
                radar_pts: 0,
                ..ObjSpec::new("barrier", "movable_object.barrier", [6.0, 6.0], 0.0, 0.0)
            },
            ObjSpec {
                wlh: [0.5, 0.6, 0.4],
                lidar_pts: 3,
                first: 1,
                count: 3,
                ..ObjSpec::new("debris", "movable_object.debris", [-6.0, -4.5], 0.3, 0.0)
            },
        ];
        let mut s2 = SceneSpec::new("scene-0103", "boston-seaport", 5, 4.0, 0.08);
        s2.logfile = "n008-2018-08-01-15-16-36-0400".into();
        s2.t0_us = 1_533_151_603_547_590;
        s2.start = [120.0, 80.0];
        s2.yaw0 = 1.2;
        s2.can_bus = true;
        s2.road = true;
        s2.objects = vec![
            ObjSpec {
                wlh: [2.5, 7.0, 3.0],
                ..ObjSpec::new("truck", "vehicle.truck", [16.0, -3.5], 0.08, 4.0)
            },
            ObjSpec::new("oncoming_car", "vehicle.car", [25.0, 3.5], PI, 6.0),
            ObjSpec {
                wlh: [0.6, 1.8, 1.4],
                lidar_pts: 0,
                radar_pts: 2,
                attribute: Some("cycle.with_rider".into()),
                ..ObjSpec::new("bike", "vehicle.bicycle", [8.0, -5.5], 0.0, 3.0)
            },
            ObjSpec {
                wlh: [0.6, 0.6, 1.7],
                first: 0,
                count: 1,
                ..ObjSpec::new("ped2", "human.pedestrian.adult", [-8.0, 7.0], 0.0, 0.0)
            },
        ];
        Self {
            version: "v1.0-mini".into(),
            scenes: vec![s1, s2],
            image_size: (32, 18),
            focal: 25.3,
            lidar_tilt: (0.01, -0.015),
            lidar_sweeps: 2,
            splits_json: true,
        }
    }

    /// One scene, no objects, no map, no tilt: the minimal tree.
    pub fn one_scene(scene: SceneSpec) -> Self {
        Self {
            version: "v1.0-mini".into(),
            scenes: vec![scene],
            image_size: (16, 9),
            focal: 12.0,
            lidar_tilt: (0.0, 0.0),
            lidar_sweeps: 0,
            splits_json: false,
        }
    }

    /// Rotation `[w, x, y, z]` of LIDAR_TOP → ego.
    pub fn lidar_rotation(&self) -> [f64; 4] {
        let tilt = q_mul(
            q_axis([1.0, 0.0, 0.0], self.lidar_tilt.0),
            q_axis([0.0, 1.0, 0.0], self.lidar_tilt.1),
        );
        q_mul(q_yaw(-FRAC_PI_2), tilt)
    }

    /// Writes the tree under `root` (created if needed).
    pub fn write(&self, root: &Path) -> std::io::Result<()> {
        Writer::new(self, root).write()
    }
}

/// Quaternion `[w, x, y, z]` of a yaw.
pub fn q_yaw(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

/// Quaternion `[w, x, y, z]` of a rotation about a unit axis.
pub fn q_axis(axis: [f64; 3], angle: f64) -> [f64; 4] {
    let s = (angle / 2.0).sin();
    [(angle / 2.0).cos(), axis[0] * s, axis[1] * s, axis[2] * s]
}

/// Hamilton product `a ⊗ b` of `[w, x, y, z]` quaternions.
pub fn q_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [aw, ax, ay, az] = a;
    let [bw, bx, by, bz] = b;
    [
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ]
}

/// Rotation of an optical frame (x right, y down, z forward) into an ego-aligned one.
const Q_CAM0: [f64; 4] = [0.5, -0.5, 0.5, -0.5];

struct Writer<'a> {
    spec: &'a TreeSpec,
    root: &'a Path,
    tree: TreeBuilder,
}

fn write_json(path: &Path, v: &Value) -> std::io::Result<()> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    std::fs::write(
        path,
        serde_json::to_vec_pretty(v).map_err(std::io::Error::other)?,
    )
}

/// One file of a sample_data chain.
struct ChannelEntry {
    /// µs.
    timestamp: i64,
    /// Keyframe (`samples/`) or sweep (`sweeps/`).
    key: bool,
    /// Index of the sample it belongs to.
    sample: usize,
}

impl<'a> Writer<'a> {
    fn new(spec: &'a TreeSpec, root: &'a Path) -> Self {
        Self {
            spec,
            root,
            tree: TreeBuilder::new(),
        }
    }

    fn write(mut self) -> std::io::Result<()> {
        std::fs::create_dir_all(self.root)?;
        for (ch, ..) in CAMERAS {
            self.tree.add_sensor(ch, Modality::Camera);
        }
        self.tree.add_sensor("LIDAR_TOP", Modality::Lidar);
        let mut logs_by_location: std::collections::BTreeMap<String, Vec<String>> =
            Default::default();
        let scenes = self.spec.scenes.clone();
        for s in &scenes {
            let log = format!("log-{}", s.name);
            self.tree.tables.log.push(Log {
                token: log.clone(),
                logfile: s.logfile.clone(),
                vehicle: "n015".into(),
                date_captured: "2018-07-24".into(),
                location: s.location.clone(),
            });
            logs_by_location
                .entry(s.location.clone())
                .or_default()
                .push(log.clone());
            self.scene(s, &log)?;
            if s.can_bus {
                self.can_bus(s)?;
            }
        }
        for (loc, logs) in &logs_by_location {
            let token = format!("map-{loc}");
            let filename = format!("maps/{token}.png");
            let img = image::GrayImage::from_pixel(8, 8, image::Luma([255u8]));
            std::fs::create_dir_all(self.root.join("maps"))?;
            img.save(self.root.join(&filename))
                .map_err(std::io::Error::other)?;
            self.tree.tables.map.push(Map {
                category: "semantic_prior".into(),
                token,
                filename,
                log_tokens: logs.clone(),
            });
        }
        for loc in LOCATIONS {
            let mut m = MapBuilder::default();
            for s in scenes.iter().filter(|s| s.location == loc && s.road) {
                m.road(s);
            }
            write_json(
                &self.root.join("maps/expansion").join(format!("{loc}.json")),
                &m.to_json(),
            )?;
        }
        self.tree.write(self.root, &self.spec.version)?;
        if self.spec.splits_json {
            let names: Vec<&str> = scenes.iter().map(|s| s.name.as_str()).collect();
            write_json(
                &self.root.join(&self.spec.version).join("splits.json"),
                &json!({"synth_all": names}),
            )?;
        }
        Ok(())
    }

    /// The scene record, its samples, the calibrations, the sample_data chains (with their
    /// files) and the annotations.
    fn scene(&mut self, s: &SceneSpec, log: &str) -> std::io::Result<()> {
        let n = s.n_samples;
        let samples: Vec<String> = (0..n).map(|k| format!("{}-sample-{k}", s.name)).collect();
        let scene_tok = format!("{}-scene", s.name);
        let t = &mut self.tree.tables;
        t.scene.push(Scene {
            token: scene_tok.clone(),
            log_token: log.to_string(),
            nbr_samples: n as u32,
            first_sample_token: samples[0].clone(),
            last_sample_token: samples[n - 1].clone(),
            name: s.name.clone(),
            description: "fixture scene".into(),
        });
        for k in 0..n {
            let (prev, next) = chain_links(&samples, k);
            t.sample.push(Sample {
                token: samples[k].clone(),
                timestamp: s.sample_time(k),
                prev,
                next,
                scene_token: scene_tok.clone(),
            });
        }
        self.calibrations(s);
        self.sample_data(s, &samples)?;
        self.annotations(s, &samples);
        Ok(())
    }

    /// One calibrated sensor per channel of the scene's vehicle.
    fn calibrations(&mut self, s: &SceneSpec) {
        let (w, h) = self.spec.image_size;
        let f = self.spec.focal;
        let t = &mut self.tree.tables;
        for (ch, yaw_deg, trans, _) in CAMERAS {
            t.calibrated_sensor.push(CalibratedSensor {
                token: format!("cs-{}-{ch}", s.name),
                sensor_token: TreeBuilder::sensor_token(ch),
                translation: trans,
                rotation: q_mul(q_yaw(yaw_deg.to_radians()), Q_CAM0),
                camera_intrinsic: vec![
                    vec![f, 0.0, f64::from(w) / 2.0],
                    vec![0.0, f, f64::from(h) / 2.0],
                    vec![0.0, 0.0, 1.0],
                ],
            });
        }
        t.calibrated_sensor.push(CalibratedSensor {
            token: format!("cs-{}-LIDAR_TOP", s.name),
            sensor_token: TreeBuilder::sensor_token("LIDAR_TOP"),
            translation: LIDAR_TRANSLATION,
            rotation: self.spec.lidar_rotation(),
            camera_intrinsic: Vec::new(),
        });
    }

    /// The sample_data timelines, one chain per channel (keyframes and sweeps), their ego poses
    /// and files.
    fn sample_data(&mut self, s: &SceneSpec, samples: &[String]) -> std::io::Result<()> {
        let n = s.n_samples;
        let (w, h) = self.spec.image_size;
        let mut channels: Vec<(&str, bool, i64, usize)> =
            CAMERAS.iter().map(|c| (c.0, true, c.3, 1)).collect();
        channels.push(("LIDAR_TOP", false, 0, self.spec.lidar_sweeps));
        let jpeg = jpeg_bytes(w, h)?;
        let lidar_bytes: Vec<u8> = (0..20)
            .flat_map(|i| [i as f32, 1.0, -1.0, 50.0, 3.0])
            .flat_map(f32::to_le_bytes)
            .collect();
        for (ch, is_cam, offset, sweeps) in channels {
            let mut entries: Vec<ChannelEntry> = Vec::new();
            for k in 0..n {
                entries.push(ChannelEntry {
                    timestamp: s.sample_time(k) + offset,
                    key: true,
                    sample: k,
                });
                if k + 1 < n {
                    for j in 1..=sweeps {
                        entries.push(ChannelEntry {
                            timestamp: s.sample_time(k)
                                + offset
                                + (j as i64 * 500_000) / (sweeps as i64 + 1),
                            key: false,
                            sample: k + 1,
                        });
                    }
                }
            }
            entries.sort_by_key(|e| (e.timestamp, e.key, e.sample));
            let toks: Vec<String> = entries
                .iter()
                .map(|e| format!("sd-{}-{ch}-{}", s.name, e.timestamp))
                .collect();
            for (i, e) in entries.iter().enumerate() {
                let ts = e.timestamp;
                let folder = if e.key { "samples" } else { "sweeps" };
                let ext = if is_cam { "jpg" } else { "pcd.bin" };
                let filename = format!("{folder}/{ch}/{}__{ch}__{ts}.{ext}", s.logfile);
                let (p, q, _) = s.ego(ts);
                let (prev, next) = chain_links(&toks, i);
                let t = &mut self.tree.tables;
                t.ego_pose.push(EgoPose {
                    token: toks[i].clone(),
                    timestamp: ts,
                    rotation: q,
                    translation: p,
                });
                t.sample_data.push(SampleData {
                    token: toks[i].clone(),
                    sample_token: samples[e.sample].clone(),
                    ego_pose_token: toks[i].clone(),
                    calibrated_sensor_token: format!("cs-{}-{ch}", s.name),
                    timestamp: ts,
                    fileformat: if is_cam { "jpg" } else { "pcd" }.into(),
                    is_key_frame: e.key,
                    height: if is_cam { h } else { 0 },
                    width: if is_cam { w } else { 0 },
                    filename: filename.clone(),
                    prev,
                    next,
                });
                let path = self.root.join(&filename);
                if let Some(d) = path.parent() {
                    std::fs::create_dir_all(d)?;
                }
                std::fs::write(&path, if is_cam { &jpeg } else { &lidar_bytes })?;
            }
        }
        Ok(())
    }

    /// The instances and their annotation chains over the samples they are annotated in.
    fn annotations(&mut self, s: &SceneSpec, samples: &[String]) {
        let t = &mut self.tree.tables;
        for o in &s.objects {
            let range = s.annotated(o);
            if range.is_empty() {
                continue;
            }
            let inst = format!("inst-{}-{}", s.name, o.name);
            let anns: Vec<String> = range
                .clone()
                .map(|k| format!("ann-{}-{}-{k}", s.name, o.name))
                .collect();
            t.instance.push(Instance {
                token: inst.clone(),
                category_token: TreeBuilder::category_token(&o.category),
                nbr_annotations: anns.len() as u32,
                first_annotation_token: anns[0].clone(),
                last_annotation_token: anns[anns.len() - 1].clone(),
            });
            for (i, k) in range.enumerate() {
                let (translation, rotation) = s.object_state(o, s.sample_time(k));
                let (prev, next) = chain_links(&anns, i);
                t.sample_annotation.push(SampleAnnotation {
                    token: anns[i].clone(),
                    sample_token: samples[k].clone(),
                    instance_token: inst.clone(),
                    visibility_token: "4".into(),
                    attribute_tokens: o
                        .attribute
                        .iter()
                        .map(|a| TreeBuilder::attribute_token(a))
                        .collect(),
                    translation,
                    size: o.wlh,
                    rotation,
                    prev,
                    next,
                    num_lidar_pts: o.lidar_pts,
                    num_radar_pts: o.radar_pts,
                });
            }
        }
    }

    fn can_bus(&self, s: &SceneSpec) -> std::io::Result<()> {
        let t_start = s.t0_us - 500_000;
        let t_end = s.sample_time(s.n_samples);
        let pose: Vec<Value> = (t_start..t_end)
            .step_by(20_000)
            .map(|u| {
                let (p, q, _) = s.ego(u);
                json!({"accel": [0.0, s.speed * s.yaw_rate, 9.81], "orientation": q, "pos": p,
                       "rotation_rate": [0.0, 0.0, s.yaw_rate], "utime": u, "vel": [s.speed, 0.0, 0.0]})
            })
            .collect();
        let steer: Vec<Value> = (t_start..t_end)
            .step_by(10_000)
            .map(|u| json!({"utime": u, "value": s.yaw_rate * 10.0 + (u - s.t0_us) as f64 * 1e-9}))
            .collect();
        let dir = self.root.join("can_bus");
        write_json(
            &dir.join(format!("{}_pose.json", s.name)),
            &Value::Array(pose),
        )?;
        write_json(
            &dir.join(format!("{}_steeranglefeedback.json", s.name)),
            &Value::Array(steer),
        )
    }
}

fn jpeg_bytes(w: u32, h: u32) -> std::io::Result<Vec<u8>> {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([(x * 7) as u8, (y * 11) as u8, 128])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(&img)
        .map_err(std::io::Error::other)?;
    Ok(out)
}

/// Builds a map expansion JSON with every layer key.
#[derive(Default)]
pub struct MapBuilder {
    layers: std::collections::BTreeMap<&'static str, Vec<Value>>,
    arcline: serde_json::Map<String, Value>,
    connectivity: serde_json::Map<String, Value>,
    n: usize,
}

/// Lateral layout of the fixture road (road frame: u along the initial heading, v to the left):
/// the road and three lanes span `v ∈ [-5.25, 5.25]`, `u ∈ [-40, 60]`; a lane divider runs at
/// `v = -1.75`, a road divider at `v = 1.75`; a ped crossing covers `u ∈ [25, 29]` across the road.
pub const ROAD_HALF_WIDTH: f64 = 5.25;
/// `v` of the lane divider.
pub const LANE_DIVIDER_V: f64 = -1.75;
/// `v` of the road divider.
pub const ROAD_DIVIDER_V: f64 = 1.75;
/// `u` range of the road.
pub const ROAD_U: (f64, f64) = (-40.0, 60.0);
/// `u` range of the ped crossing.
pub const CROSSING_U: (f64, f64) = (25.0, 29.0);

impl MapBuilder {
    fn id(&mut self, kind: &str) -> String {
        self.n += 1;
        format!("{kind}-{}", self.n)
    }

    fn node(&mut self, p: [f64; 2]) -> String {
        let t = self.id("node");
        self.layers
            .entry("node")
            .or_default()
            .push(json!({"token": t, "x": p[0], "y": p[1]}));
        t
    }

    /// Adds a line; returns its token.
    pub fn line(&mut self, pts: &[[f64; 2]]) -> String {
        let nodes: Vec<String> = pts.iter().map(|p| self.node(*p)).collect();
        let t = self.id("line");
        self.layers
            .entry("line")
            .or_default()
            .push(json!({"token": t, "node_tokens": nodes}));
        t
    }

    /// Adds a polygon; returns its token.
    pub fn polygon(&mut self, pts: &[[f64; 2]]) -> String {
        let nodes: Vec<String> = pts.iter().map(|p| self.node(*p)).collect();
        let t = self.id("polygon");
        self.layers
            .entry("polygon")
            .or_default()
            .push(json!({"token": t, "exterior_node_tokens": nodes, "holes": []}));
        t
    }

    /// Adds a record with a `polygon_token` to a polygon layer.
    pub fn polygon_record(&mut self, layer: &'static str, pts: &[[f64; 2]]) -> String {
        let p = self.polygon(pts);
        let t = self.id(layer);
        let mut rec = json!({"token": t, "polygon_token": p});
        if layer == "lane" {
            rec["left_lane_divider_segments"] = json!([]);
            rec["right_lane_divider_segments"] = json!([]);
            rec["lane_type"] = json!("CAR");
            self.arcline.insert(t.clone(), json!([]));
            self.connectivity
                .insert(t.clone(), json!({"incoming": [], "outgoing": []}));
        }
        self.layers.entry(layer).or_default().push(rec);
        t
    }

    /// Adds a record with a `line_token` to a line layer.
    pub fn line_record(&mut self, layer: &'static str, pts: &[[f64; 2]]) -> String {
        let l = self.line(pts);
        let t = self.id(layer);
        self.layers
            .entry(layer)
            .or_default()
            .push(json!({"token": t, "line_token": l}));
        t
    }

    /// The straight fixture road of a scene (see [`ROAD_HALF_WIDTH`]).
    pub fn road(&mut self, s: &SceneSpec) {
        let (c, sn) = (s.yaw0.cos(), s.yaw0.sin());
        let g = |u: f64, v: f64| [s.start[0] + c * u - sn * v, s.start[1] + sn * u + c * v];
        let rect =
            |va: f64, vb: f64, ua: f64, ub: f64| [g(ua, va), g(ub, va), g(ub, vb), g(ua, vb)];
        let (u0, u1) = ROAD_U;
        let w = ROAD_HALF_WIDTH;
        let road = rect(-w, w, u0, u1);
        let p = self.polygon(&road);
        let da = self.id("drivable_area");
        self.layers
            .entry("drivable_area")
            .or_default()
            .push(json!({"token": da, "polygon_tokens": [p]}));
        let rs = self.id("road_segment");
        self.layers
            .entry("road_segment")
            .or_default()
            .push(json!({"token": rs, "polygon_token": p, "is_intersection": false, "drivable_area_token": da}));
        for (va, vb) in [
            (-w, LANE_DIVIDER_V),
            (LANE_DIVIDER_V, ROAD_DIVIDER_V),
            (ROAD_DIVIDER_V, w),
        ] {
            self.polygon_record("lane", &rect(va, vb, u0, u1));
        }
        self.line_record(
            "lane_divider",
            &[g(u0, LANE_DIVIDER_V), g(u1, LANE_DIVIDER_V)],
        );
        self.line_record(
            "road_divider",
            &[g(u0, ROAD_DIVIDER_V), g(u1, ROAD_DIVIDER_V)],
        );
        self.polygon_record("ped_crossing", &rect(-w, w, CROSSING_U.0, CROSSING_U.1));
    }

    /// The expansion JSON (version 1.3, every layer key present).
    pub fn to_json(&self) -> Value {
        let mut m = serde_json::Map::new();
        m.insert("version".into(), json!("1.3"));
        m.insert("canvas_edge".into(), json!([3000.0, 3000.0]));
        let layers = PolygonLayer::ALL
            .iter()
            .map(|l| l.name())
            .chain(LineLayer::ALL.iter().map(|l| l.name()));
        for k in ["node", "line", "polygon"].into_iter().chain(layers) {
            m.insert(
                k.into(),
                Value::Array(self.layers.get(k).cloned().unwrap_or_default()),
            );
        }
        m.insert("arcline_path_3".into(), Value::Object(self.arcline.clone()));
        m.insert(
            "connectivity".into(),
            Value::Object(self.connectivity.clone()),
        );
        Value::Object(m)
    }
}
