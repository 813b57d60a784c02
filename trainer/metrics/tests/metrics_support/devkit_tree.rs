//! A small, deterministic nuScenes v1.0 tree that the devkit's detection evaluation loads: the 13
//! tables, LIDAR_TOP keyframe sample_data with ego poses, a semantic-prior map record (the PNG
//! only has to exist), and `splits.json` with a custom split. No sensor files: the evaluation
//! never reads them.
//!
//! The world holds every detection class, non-detection categories, a bicycle rack with bicycles
//! inside, boxes beyond and exactly at the class ranges, annotations without points or
//! attributes, single annotations and annotation chains with a 2 s gap (NaN velocities).

use std::f64::consts::PI;
use std::path::Path;

use momad_dataloader::classes::DetClass;
use momad_dataloader::nuscenes::tables::{
    CalibratedSensor, EgoPose, Instance, Log, Map, Modality, Sample, SampleAnnotation, SampleData,
    Scene,
};
use momad_metrics::{BicycleRack, DetectionGtBox, DetectionSample};
use momad_testkit::TreeBuilder;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;

/// Table folder name.
pub const VERSION: &str = "v1.0-momad";
/// Custom split in `splits.json`.
pub const SPLIT: &str = "momad_eval";
/// Keyframes per scene.
pub const FRAMES: usize = 6;
/// Scenes.
pub const SCENES: usize = 2;

/// A keyframe.
#[derive(Debug, Clone)]
pub struct TreeSample {
    /// Sample token.
    pub token: String,
    /// Scene index.
    pub scene: usize,
    /// Keyframe index in the scene.
    pub frame: usize,
    /// µs.
    pub timestamp: i64,
    /// Ego translation at the keyframe (global).
    pub ego_translation: [f64; 3],
    /// Ego yaw (global).
    pub ego_yaw: f64,
}

/// An annotation, in table order.
#[derive(Debug, Clone)]
pub struct TreeAnnotation {
    /// Token.
    pub token: String,
    /// Index of its sample.
    pub sample: usize,
    /// Index of its instance.
    pub instance: usize,
    /// Category name.
    pub category: &'static str,
    /// Centre (global).
    pub translation: [f64; 3],
    /// `[w, l, h]`.
    pub size_wlh: [f64; 3],
    /// `[w, x, y, z]`.
    pub rotation_wxyz: [f64; 4],
    /// Attribute name.
    pub attribute: Option<&'static str>,
    /// Lidar points.
    pub num_lidar_pts: u32,
    /// Radar points.
    pub num_radar_pts: u32,
    /// Previous annotation of the instance.
    pub prev: Option<usize>,
    /// Next annotation of the instance.
    pub next: Option<usize>,
}

/// The whole world.
#[derive(Debug, Clone)]
pub struct DevkitTree {
    /// Keyframes in `sample.json` order.
    pub samples: Vec<TreeSample>,
    /// Annotations in `sample_annotation.json` order.
    pub annotations: Vec<TreeAnnotation>,
    /// Category of each instance.
    pub instances: Vec<&'static str>,
}

struct InstanceSpec {
    category: &'static str,
    scene: usize,
    frames: Vec<usize>,
    start: [f64; 3],
    velocity: [f64; 2],
    yaw: f64,
    size_wlh: [f64; 3],
    fixed_points: Option<(u32, u32)>,
}

fn yaw_quat(yaw: f64) -> [f64; 4] {
    [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]
}

fn size_of(category: &str) -> [f64; 3] {
    match category {
        "vehicle.car" => [1.9, 4.5, 1.6],
        "vehicle.truck" => [2.5, 8.0, 3.0],
        "vehicle.bus.rigid" => [2.9, 11.0, 3.4],
        "vehicle.trailer" => [2.6, 10.0, 3.5],
        "vehicle.construction" => [2.8, 6.5, 3.1],
        "human.pedestrian.adult" => [0.7, 0.7, 1.75],
        "human.pedestrian.child" => [0.5, 0.5, 1.2],
        "vehicle.motorcycle" => [0.8, 2.1, 1.4],
        "vehicle.bicycle" => [0.6, 1.7, 1.3],
        "movable_object.trafficcone" => [0.4, 0.4, 1.0],
        "movable_object.barrier" => [2.5, 0.5, 1.0],
        "animal" => [0.5, 1.0, 0.6],
        "vehicle.emergency.police" => [2.0, 5.0, 1.8],
        "static_object.bicycle_rack" => [2.0, 4.0, 1.2],
        _ => [0.5, 0.5, 0.3],
    }
}

fn max_speed(category: &str) -> f64 {
    match DetClass::from_category(category) {
        Some(DetClass::Pedestrian) => 1.8,
        Some(DetClass::Bicycle | DetClass::Motorcycle) => 6.0,
        Some(DetClass::TrafficCone | DetClass::Barrier) => 0.0,
        None if category != "vehicle.emergency.police" => 0.0,
        _ => 10.0,
    }
}

fn attribute_for(category: &str, speed: f64, rng: &mut ChaCha8Rng) -> Option<&'static str> {
    let pick = |r: f64, options: &[&'static str]| {
        options[((r * options.len() as f64) as usize).min(options.len() - 1)]
    };
    let class = DetClass::from_category(category);
    let base = match class {
        Some(DetClass::Pedestrian) => Some(if speed > 0.3 {
            "pedestrian.moving"
        } else {
            pick(
                rng.random(),
                &["pedestrian.standing", "pedestrian.sitting_lying_down"],
            )
        }),
        Some(DetClass::Bicycle | DetClass::Motorcycle) => Some(if speed > 0.5 {
            "cycle.with_rider"
        } else {
            pick(rng.random(), &["cycle.with_rider", "cycle.without_rider"])
        }),
        Some(DetClass::TrafficCone | DetClass::Barrier) => None,
        Some(_) => Some(if speed > 0.5 {
            "vehicle.moving"
        } else {
            pick(rng.random(), &["vehicle.parked", "vehicle.stopped"])
        }),
        None if category == "vehicle.emergency.police" => Some("vehicle.moving"),
        None => None,
    };
    // Some annotations lack their attribute (about 0.4 % in the real data; more here).
    if base.is_some() && rng.random::<f64>() < 0.1 {
        None
    } else {
        base
    }
}

/// The keyframes: per scene a straight ego drive at 5 m/s from a fixed start and heading.
fn keyframes() -> Vec<TreeSample> {
    let mut samples = Vec::new();
    for scene in 0..SCENES {
        let (start, yaw): ([f64; 2], f64) = if scene == 0 {
            ([600.25, 1200.5], 0.0)
        } else {
            ([1650.0, 2100.0], 0.7)
        };
        for frame in 0..FRAMES {
            let d = 2.5 * frame as f64;
            samples.push(TreeSample {
                token: format!("sample-{scene}-{frame}"),
                scene,
                frame,
                timestamp: 1_533_000_000_000_000
                    + scene as i64 * 100_000_000
                    + frame as i64 * 500_000,
                ego_translation: [start[0] + d * yaw.cos(), start[1] + d * yaw.sin(), 0.0],
                ego_yaw: yaw,
            });
        }
    }
    samples
}

/// Instances of every category in each scene: random frame spans (single frames, 2 s gaps,
/// chains), placements around the ego, headings and speeds.
fn random_instances(samples: &[TreeSample], rng: &mut ChaCha8Rng) -> Vec<InstanceSpec> {
    let ego = |scene: usize, frame: usize| samples[scene * FRAMES + frame].ego_translation;
    let mut specs: Vec<InstanceSpec> = Vec::new();
    let population: [(&'static str, usize); 15] = [
        ("vehicle.car", 8),
        ("vehicle.truck", 3),
        ("vehicle.bus.rigid", 2),
        ("vehicle.trailer", 2),
        ("vehicle.construction", 2),
        ("human.pedestrian.adult", 6),
        ("human.pedestrian.child", 1),
        ("vehicle.motorcycle", 2),
        ("vehicle.bicycle", 2),
        ("movable_object.trafficcone", 4),
        ("movable_object.barrier", 4),
        ("animal", 1),
        ("vehicle.emergency.police", 1),
        ("movable_object.debris", 1),
        ("static_object.bicycle_rack", 1),
    ];
    for scene in 0..SCENES {
        let heading = samples[scene * FRAMES].ego_yaw;
        for &(category, count) in &population {
            for _ in 0..count {
                let r: f64 = rng.random();
                let frames: Vec<usize> = if r < 0.15 {
                    vec![rng.random_range(0..FRAMES)]
                } else if r < 0.25 {
                    let a = rng.random_range(0..2);
                    vec![a, a + 4]
                } else {
                    let a = rng.random_range(0..FRAMES - 1);
                    let b = rng.random_range(a + 1..FRAMES);
                    (a..=b).collect()
                };
                let along = rng.random_range(-20.0..65.0);
                let across = rng.random_range(-45.0..45.0);
                let e = ego(scene, frames[0]);
                let (s, c) = f64::sin_cos(heading);
                let start = [
                    e[0] + c * along - s * across,
                    e[1] + s * along + c * across,
                    rng.random_range(0.3..1.5),
                ];
                let yaw = rng.random_range(-PI..PI);
                let top = max_speed(category);
                let speed = if top == 0.0 || rng.random::<f64>() < 0.3 {
                    0.0
                } else {
                    rng.random_range(0.0..top)
                };
                specs.push(InstanceSpec {
                    category,
                    scene,
                    frames,
                    start,
                    velocity: [speed * yaw.cos(), speed * yaw.sin()],
                    yaw,
                    size_wlh: size_of(category),
                    fixed_points: None,
                });
            }
        }
    }
    specs
}

/// Appends static instances in scene 0 at exact range boundaries (ego yaw 0, exactly
/// representable coordinates), and a bicycle rack with two bicycles inside and a motorcycle just
/// outside.
fn push_boundary_instances(samples: &[TreeSample], specs: &mut Vec<InstanceSpec>) {
    let at = |frame: usize, dx: f64, dy: f64| {
        let e = samples[frame].ego_translation; // scene 0's keyframe `frame`
        [e[0] + dx, e[1] + dy, 0.8]
    };
    let fixed =
        |category: &'static str, frames: Vec<usize>, start: [f64; 3], yaw: f64| InstanceSpec {
            category,
            scene: 0,
            frames,
            start,
            velocity: [0.0, 0.0],
            yaw,
            size_wlh: size_of(category),
            fixed_points: Some((12, 0)),
        };
    specs.push(fixed("vehicle.car", vec![2], at(2, 30.0, 40.0), 0.3)); // exactly 50 m: dropped
    specs.push(fixed("vehicle.car", vec![2], at(2, 29.75, 40.0), 1.0)); // just inside
    specs.push(fixed(
        "human.pedestrian.adult",
        vec![3],
        at(3, 24.0, -32.0),
        0.0,
    )); // exactly 40 m
    specs.push(fixed(
        "movable_object.barrier",
        vec![1],
        at(1, -18.0, 24.0),
        0.5,
    )); // exactly 30 m
    // A bicycle rack with two bicycles inside and a motorcycle just outside, all static.
    let all: Vec<usize> = (0..FRAMES).collect();
    specs.push(fixed(
        "static_object.bicycle_rack",
        all.clone(),
        at(0, 10.0, 6.0),
        0.0,
    ));
    specs.push(fixed("vehicle.bicycle", all.clone(), at(0, 10.5, 6.2), 0.1));
    specs.push(fixed("vehicle.bicycle", all.clone(), at(0, 9.2, 5.5), -0.1));
    specs.push(fixed("vehicle.motorcycle", all, at(0, 10.0, 8.0), 0.0));
}

/// The annotations of every instance, chained per instance in frame order, with point counts
/// (random unless fixed) and attributes; and the category of each instance.
fn annotate(
    specs: &[InstanceSpec],
    rng: &mut ChaCha8Rng,
) -> (Vec<TreeAnnotation>, Vec<&'static str>) {
    let mut annotations = Vec::new();
    let mut instances = Vec::new();
    for (inst, spec) in specs.iter().enumerate() {
        instances.push(spec.category);
        let first_ann = annotations.len();
        let speed = (spec.velocity[0].powi(2) + spec.velocity[1].powi(2)).sqrt();
        for (i, &frame) in spec.frames.iter().enumerate() {
            let dt = 0.5 * (frame - spec.frames[0]) as f64;
            let (num_lidar_pts, num_radar_pts) = spec.fixed_points.unwrap_or_else(|| {
                let lidar = if rng.random::<f64>() < 0.12 {
                    0
                } else {
                    rng.random_range(1..60)
                };
                let radar = if rng.random::<f64>() < 0.6 {
                    0
                } else {
                    rng.random_range(1..10)
                };
                (lidar, radar)
            });
            annotations.push(TreeAnnotation {
                token: format!("ann-{inst}-{frame}"),
                sample: spec.scene * FRAMES + frame,
                instance: inst,
                category: spec.category,
                translation: [
                    spec.start[0] + spec.velocity[0] * dt,
                    spec.start[1] + spec.velocity[1] * dt,
                    spec.start[2],
                ],
                size_wlh: spec.size_wlh,
                rotation_wxyz: yaw_quat(spec.yaw),
                attribute: attribute_for(spec.category, speed, rng),
                num_lidar_pts,
                num_radar_pts,
                prev: if i == 0 {
                    None
                } else {
                    Some(first_ann + i - 1)
                },
                next: if i + 1 == spec.frames.len() {
                    None
                } else {
                    Some(first_ann + i + 1)
                },
            });
        }
    }
    (annotations, instances)
}

impl DevkitTree {
    /// Generates the world from a seed.
    pub fn generate(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let samples = keyframes();
        let mut specs = random_instances(&samples, &mut rng);
        push_boundary_instances(&samples, &mut specs);
        let (annotations, instances) = annotate(&specs, &mut rng);
        Self {
            samples,
            annotations,
            instances,
        }
    }

    /// The devkit's `box_velocity(token)[:2]` of annotation `a` (`None` where it is NaN).
    pub fn box_velocity(&self, a: usize) -> Option<[f64; 2]> {
        let cur = &self.annotations[a];
        if cur.prev.is_none() && cur.next.is_none() {
            return None;
        }
        let first = &self.annotations[cur.prev.unwrap_or(a)];
        let last = &self.annotations[cur.next.unwrap_or(a)];
        let t_last = 1e-6 * self.samples[last.sample].timestamp as f64;
        let t_first = 1e-6 * self.samples[first.sample].timestamp as f64;
        let dt = t_last - t_first;
        let max_dt = if cur.prev.is_some() && cur.next.is_some() {
            3.0
        } else {
            1.5
        };
        if dt > max_dt {
            return None;
        }
        Some([
            (last.translation[0] - first.translation[0]) / dt,
            (last.translation[1] - first.translation[1]) / dt,
        ])
    }

    /// The GT side of the detection evaluation, one entry per sample (no predictions yet): detection
    /// boxes in `sample.anns` order (including those without points), bicycle racks, ego pose.
    pub fn detection_samples(&self) -> Vec<DetectionSample> {
        self.samples
            .iter()
            .enumerate()
            .map(|(si, s)| {
                let anns: Vec<(usize, &TreeAnnotation)> = self
                    .annotations
                    .iter()
                    .enumerate()
                    .filter(|(_, a)| a.sample == si)
                    .collect();
                DetectionSample {
                    token: s.token.clone(),
                    ego_translation: s.ego_translation,
                    gt: anns
                        .iter()
                        .filter_map(|&(ai, a)| {
                            Some(DetectionGtBox {
                                class: DetClass::from_category(a.category)?,
                                translation: a.translation,
                                size_wlh: a.size_wlh,
                                rotation_wxyz: a.rotation_wxyz,
                                velocity_xy: self.box_velocity(ai),
                                attribute: a.attribute.map(str::to_string),
                                num_pts: a.num_lidar_pts + a.num_radar_pts,
                            })
                        })
                        .collect(),
                    bicycle_racks: anns
                        .iter()
                        .filter(|(_, a)| a.category == "static_object.bicycle_rack")
                        .map(|(_, a)| BicycleRack {
                            translation: a.translation,
                            size_wlh: a.size_wlh,
                            rotation_wxyz: a.rotation_wxyz,
                        })
                        .collect(),
                    predictions: vec![],
                }
            })
            .collect()
    }

    /// Writes the tree under `root`.
    pub fn write(&self, root: &Path) -> std::io::Result<()> {
        let mut tree = TreeBuilder::new();
        self.push_vehicle_and_scenes(&mut tree);
        self.push_keyframes(&mut tree);
        self.push_annotations(&mut tree);
        std::fs::create_dir_all(root.join("maps"))?;
        std::fs::write(root.join("maps").join(format!("{MAP_TOKEN}.png")), PNG_1X1)?;
        tree.write(root, VERSION)?;
        let scene_names: Vec<String> = (0..SCENES).map(scene_name).collect();
        let splits =
            serde_json::to_vec(&json!({ SPLIT: scene_names })).map_err(std::io::Error::other)?;
        std::fs::write(root.join(VERSION).join("splits.json"), splits)
    }

    /// The lidar, its calibration, the logs, the map and the scenes (one log each).
    fn push_vehicle_and_scenes(&self, tree: &mut TreeBuilder) {
        let lidar = tree.add_sensor("LIDAR_TOP", Modality::Lidar);
        let t = &mut tree.tables;
        for s in 0..SCENES {
            t.calibrated_sensor.push(CalibratedSensor {
                token: format!("cs-{s}"),
                sensor_token: lidar.clone(),
                translation: [0.94, 0.0, 1.84],
                rotation: yaw_quat(-PI / 2.0),
                camera_intrinsic: Vec::new(),
            });
            t.log.push(Log {
                token: format!("log-{s}"),
                logfile: format!("n015-2018-07-2{s}-11-22-45+0800"),
                vehicle: "n015".into(),
                date_captured: "2018-07-24".into(),
                location: "singapore-onenorth".into(),
            });
            t.scene.push(Scene {
                token: format!("scene-tok-{s}"),
                log_token: format!("log-{s}"),
                nbr_samples: FRAMES as u32,
                first_sample_token: format!("sample-{s}-0"),
                last_sample_token: format!("sample-{s}-{}", FRAMES - 1),
                name: scene_name(s),
                description: String::new(),
            });
        }
        t.map.push(Map {
            category: "semantic_prior".into(),
            token: MAP_TOKEN.into(),
            filename: format!("maps/{MAP_TOKEN}.png"),
            log_tokens: (0..SCENES).map(|s| format!("log-{s}")).collect(),
        });
    }

    /// The samples with their LIDAR_TOP keyframe sample_data and ego poses.
    fn push_keyframes(&self, tree: &mut TreeBuilder) {
        let chain = |s: &TreeSample, prefix: &str, d: isize| -> String {
            let f = s.frame as isize + d;
            if f < 0 || f >= FRAMES as isize {
                String::new()
            } else {
                format!("{prefix}-{}-{f}", s.scene)
            }
        };
        let t = &mut tree.tables;
        for s in &self.samples {
            let sd = format!("sd-{}-{}", s.scene, s.frame);
            t.sample.push(Sample {
                token: s.token.clone(),
                timestamp: s.timestamp,
                prev: chain(s, "sample", -1),
                next: chain(s, "sample", 1),
                scene_token: format!("scene-tok-{}", s.scene),
            });
            t.sample_data.push(SampleData {
                token: sd.clone(),
                sample_token: s.token.clone(),
                ego_pose_token: sd.clone(),
                calibrated_sensor_token: format!("cs-{}", s.scene),
                timestamp: s.timestamp,
                fileformat: "pcd".into(),
                is_key_frame: true,
                height: 0,
                width: 0,
                filename: format!("samples/LIDAR_TOP/n015__LIDAR_TOP__{}.pcd.bin", s.timestamp),
                prev: chain(s, "sd", -1),
                next: chain(s, "sd", 1),
            });
            t.ego_pose.push(EgoPose {
                token: sd,
                timestamp: s.timestamp,
                rotation: yaw_quat(s.ego_yaw),
                translation: s.ego_translation,
            });
        }
    }

    /// The instances and their annotations.
    fn push_annotations(&self, tree: &mut TreeBuilder) {
        let t = &mut tree.tables;
        for (i, cat) in self.instances.iter().enumerate() {
            let anns: Vec<&TreeAnnotation> = self
                .annotations
                .iter()
                .filter(|a| a.instance == i)
                .collect();
            t.instance.push(Instance {
                token: format!("inst-{i}"),
                category_token: TreeBuilder::category_token(cat),
                nbr_annotations: anns.len() as u32,
                first_annotation_token: anns.first().map(|a| a.token.clone()).unwrap_or_default(),
                last_annotation_token: anns.last().map(|a| a.token.clone()).unwrap_or_default(),
            });
        }
        let tok = |i: Option<usize>| {
            i.map(|i| self.annotations[i].token.clone())
                .unwrap_or_default()
        };
        for a in &self.annotations {
            t.sample_annotation.push(SampleAnnotation {
                token: a.token.clone(),
                sample_token: self.samples[a.sample].token.clone(),
                instance_token: format!("inst-{}", a.instance),
                visibility_token: "4".into(),
                attribute_tokens: a
                    .attribute
                    .map(|n| vec![TreeBuilder::attribute_token(n)])
                    .unwrap_or_default(),
                translation: a.translation,
                size: a.size_wlh,
                rotation: a.rotation_wxyz,
                prev: tok(a.prev),
                next: tok(a.next),
                num_lidar_pts: a.num_lidar_pts,
                num_radar_pts: a.num_radar_pts,
            });
        }
    }
}

/// The name of scene `s`.
fn scene_name(s: usize) -> String {
    format!("scene-{:04}", s + 1)
}

/// The semantic-prior map's token (the PNG only has to exist).
const MAP_TOKEN: &str = "53992ee3023e5494b90c316c183be829";

/// A valid 1×1 grayscale PNG.
const PNG_1X1: &[u8] = &[
    0x89, 0x50, 0x4E, 0x47, 0x0D, 0x0A, 0x1A, 0x0A, 0x00, 0x00, 0x00, 0x0D, 0x49, 0x48, 0x44, 0x52,
    0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x08, 0x00, 0x00, 0x00, 0x00, 0x3A, 0x7E, 0x9B,
    0x55, 0x00, 0x00, 0x00, 0x0A, 0x49, 0x44, 0x41, 0x54, 0x78, 0x9C, 0x63, 0x60, 0x00, 0x00, 0x00,
    0x02, 0x00, 0x01, 0x48, 0xAF, 0xA4, 0x71, 0x00, 0x00, 0x00, 0x00, 0x49, 0x45, 0x4E, 0x44, 0xAE,
    0x42, 0x60, 0x82,
];
