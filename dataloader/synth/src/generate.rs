//! [`generate`]: builds the towns, simulates the scenes, renders the cameras, casts the lidar and
//! writes the whole nuScenes v1.0 tree (tables, samples/, sweeps/, maps/, maps/expansion/,
//! can_bus/, splits.json). Work is parallel (rayon) but every file's bytes depend only on the
//! config, never on scheduling.

use momad_dataloader::portable_math::PortableMath;
use std::collections::BTreeMap;
use std::path::Path;

use glam::{DMat3, DVec2, DVec3};
use rand::Rng;
use rayon::prelude::*;
use serde_json::json;

use super::agent::{AgentKind, Look};
use super::can_bus;
use super::config::SynthConfig;
use super::error::SynthError;
use super::lidar::{self, Target};
use super::map_expansion::{expansion_json, map_hash};
use super::output::Output;
use super::raster::Material;
use super::render::{self, GroundTexture, Lighting, Solid, View};
use super::rig::{CAMERAS, Intrinsics, LIDAR_TRANSLATION, camera_rotation, lidar_rotation};
use super::scenario::{self, KEYFRAME_S, Scene, has_turning_sample, lidar_lateral};
use super::seed::{stream, sub_seed};
use super::summary::{SynthProgress, SynthSummary};
use super::token::token;
use super::town::Town;
use super::track::{AgentTrack, EgoState, SimOutput};
use momad_dataloader::classes::{ATTRIBUTES, CATEGORIES, Command, DetClass, LOCATIONS};
use momad_dataloader::geometry::{quat_to_wxyz, wxyz_from_yaw};
use momad_dataloader::nuscenes::tables::{self, Modality, Tables};

/// Agents within this distance of LIDAR_TOP (xy) are annotated at a keyframe (m).
pub const ANNOTATION_RADIUS: f64 = 60.0;
/// Scene ids the devkit's CAN bus API refuses (no CAN data) or warns about (misaligned route).
const SKIPPED_SCENE_IDS: [u32; 21] = [
    161, 162, 163, 164, 165, 166, 167, 168, 169, 170, 171, 172, 173, 174, 175, 176, 309, 310, 311,
    312, 313,
];
/// Scene ids with a devkit route warning.
const ROUTE_WARNING_IDS: [u32; 10] = [71, 73, 74, 75, 76, 85, 100, 101, 106, 107];

/// The `scene-NNNN` names of `n` scenes, skipping ids the CAN bus API rejects or warns about.
pub fn scene_names(n: usize) -> Vec<String> {
    let mut out = Vec::with_capacity(n);
    let mut id = 1u32;
    while out.len() < n {
        let warned = ROUTE_WARNING_IDS.contains(&id) || (108..=119).contains(&id) || id == 314;
        if !SKIPPED_SCENE_IDS.contains(&id) && !warned && id < 10_000 {
            out.push(format!("scene-{id:04}"));
        }
        id += 1;
    }
    out
}

/// Days since 1970-01-01 of a civil date (proleptic Gregorian).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Everything fixed about a scene before simulation.
struct Plan {
    index: usize,
    name: String,
    location: &'static str,
    logfile: String,
    vehicle: &'static str,
    date: String,
    t0_us: i64,
    turn_focused: bool,
    lighting: Lighting,
}

fn plan_scenes(cfg: &SynthConfig) -> Vec<Plan> {
    scene_names(cfg.scenes)
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            let location = LOCATIONS[i % cfg.locations];
            let mut rng = stream(cfg.seed, "plan", i as u64);
            let boston = location.starts_with("boston");
            let (vehicle, tz_h, base) = if boston {
                ("n008", -4i64, days_from_civil(2018, 8, 1))
            } else {
                ("n015", 8i64, days_from_civil(2018, 7, 23))
            };
            let day = base + (i / cfg.locations) as i64;
            let (y, m, d) = civil_from_days(day);
            let (hh, mm, ss) = (
                rng.random_range(8..18i64),
                rng.random_range(0..60i64),
                rng.random_range(0..60i64),
            );
            let local_s = day * 86_400 + hh * 3600 + mm * 60 + ss;
            let t0_us = (local_s - tz_h * 3600) * 1_000_000 + rng.random_range(0..1_000_000i64);
            let tz = if tz_h >= 0 {
                format!("+{:02}00", tz_h)
            } else {
                format!("-{:02}00", -tz_h)
            };
            let date = format!("{y:04}-{m:02}-{d:02}");
            let logfile = format!("{vehicle}-{date}-{hh:02}-{mm:02}-{ss:02}{tz}");
            // Seven scenes in ten are curated to contain a turn.
            let turn_focused = !matches!(i % 10, 3 | 6 | 9);
            let lighting = Lighting::random(&mut stream(cfg.seed, "lighting", i as u64));
            Plan {
                index: i,
                name,
                location,
                logfile,
                vehicle,
                date,
                t0_us,
                turn_focused,
                lighting,
            }
        })
        .collect()
}

/// An annotated agent at one keyframe.
#[derive(Debug, Clone, Copy)]
struct Slot {
    agent: usize,
    obb: super::obb::Obb,
    velocity: DVec2,
    speed: f64,
}

/// A sample_data record to write: timestamp, keyframe index (`None` for sweeps), sample index.
type ChannelRecord = (i64, Option<usize>, usize);

/// One sensor capture to produce.
#[derive(Debug, Clone, Copy)]
enum Job {
    Lidar { key: Option<usize>, t_us: i64 },
    Camera { key: usize, cam: usize, t_us: i64 },
}

enum JobResult {
    Lidar(Vec<u32>),
    Camera(Vec<(usize, u32, u32)>),
}

fn lidar_pose(e: &EgoState) -> (DVec3, f64) {
    let (s, c) = e.yaw.psin_cos();
    let t = LIDAR_TRANSLATION;
    (
        DVec3::new(e.x + c * t[0] - s * t[1], e.y + s * t[0] + c * t[1], t[2]),
        e.yaw + super::rig::LIDAR_YAW_DEG.to_radians(),
    )
}

fn intensity_of(kind: AgentKind) -> f32 {
    match kind {
        AgentKind::Cone => 70.0,
        AgentKind::Barrier => 50.0,
        k if k.is_pedestrian() => 14.0,
        AgentKind::Bicycle => 18.0,
        _ => 32.0,
    }
}

fn channel_path(folder: &str, channel: &str, logfile: &str, t_us: i64, ext: &str) -> String {
    format!("{folder}/{channel}/{logfile}__{channel}__{t_us}.{ext}")
}

fn attribute_of(track: &AgentTrack, speed: f64) -> Option<&'static str> {
    let k = track.spec.kind;
    if k.is_object() {
        None
    } else if k.is_pedestrian() {
        Some(if speed > 0.3 {
            "pedestrian.moving"
        } else {
            "pedestrian.standing"
        })
    } else if k.is_cycle() {
        Some("cycle.with_rider")
    } else if track.spec.parked {
        Some("vehicle.parked")
    } else {
        Some(if speed > 0.5 {
            "vehicle.moving"
        } else {
            "vehicle.stopped"
        })
    }
}

fn visibility_token(covered: u32, visible: u32) -> &'static str {
    if covered == 0 {
        return "1";
    }
    let f = f64::from(visible) / f64::from(covered);
    if f < 0.4 {
        "1"
    } else if f < 0.6 {
        "2"
    } else if f < 0.8 {
        "3"
    } else {
        "4"
    }
}

/// Generates the synthetic dataset described by `cfg` into `out`, reporting progress.
///
/// # Errors
/// Any [`SynthError`]: invalid config (names the field), a foreign non-empty directory, or an
/// I/O or encoding failure naming the file.
pub fn generate(
    cfg: &SynthConfig,
    out: &Path,
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<SynthSummary, SynthError> {
    cfg.validate()?;
    let output = Output::prepare(out)?;
    let used: Vec<&'static str> = LOCATIONS[..cfg.locations].to_vec();
    let towns = build_towns(cfg, progress)?;
    let plans = plan_scenes(cfg);
    let scenes = simulate_scenes(cfg, &plans, &towns, progress)?;
    let mut t = static_tables();
    let textures = ground_textures(cfg, &towns, &used);
    let intrinsics: Vec<Intrinsics> = CAMERAS
        .iter()
        .map(|m| Intrinsics::scaled(m.focal_full, cfg.image_width, cfg.image_height))
        .collect();
    let mut totals = WorldTotals::default();
    for (si, (plan, scene)) in plans.iter().zip(&scenes).enumerate() {
        let town = town_index(plan.location);
        let Some(texture) = textures[town].as_ref() else {
            return Err(SynthError::Scene {
                scene: plan.name.clone(),
                message: "no ground texture".into(),
            });
        };
        let ctx = SceneContext {
            cfg,
            out,
            output: &output,
            town: &towns[town],
            texture,
            intrinsics: &intrinsics,
        };
        write_scene(&ctx, plan, scene, &mut t, &mut totals)?;
        progress(SynthProgress {
            done: si + 1,
            total: plans.len(),
            stage: "sensors",
        });
    }
    for (loc, logs) in &totals.logs_by_location {
        if let Some(hash) = map_hash(loc) {
            t.map.push(tables::Map {
                category: "semantic_prior".into(),
                token: hash.into(),
                filename: format!("maps/{hash}.png"),
                log_tokens: logs.clone(),
            });
        }
    }
    let velocities = std::mem::take(&mut totals.velocities);
    let split = write_tables_and_splits(
        cfg,
        (out, &output),
        &t,
        (&plans, &scenes),
        velocities,
        progress,
    )?;
    write_maps((out, &output), &towns, &used, progress)?;
    write_can_bus(cfg, (out, &output), &plans, &scenes, progress)?;
    let summary = summarize(cfg, (&plans, &scenes), &t, &output, split, totals);
    let summary_json = serde_json::to_value(&summary).map_err(|e| SynthError::Json {
        path: out.join(super::output::MARKER),
        source: e,
    })?;
    let config_json = serde_json::to_value(cfg).map_err(|e| SynthError::Json {
        path: out.join(super::output::MARKER),
        source: e,
    })?;
    output.finish(&config_json, &summary_json)?;
    progress(SynthProgress {
        done: 1,
        total: 1,
        stage: "done",
    });
    Ok(summary)
}

/// Index of `loc` in [`LOCATIONS`] (the towns are built in that order).
fn town_index(loc: &str) -> usize {
    LOCATIONS.iter().position(|l| *l == loc).unwrap_or(0)
}

/// Builds the towns of all four locations (VAD/SparseDrive load every map).
fn build_towns(
    cfg: &SynthConfig,
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<Vec<Town>, SynthError> {
    progress(SynthProgress {
        done: 0,
        total: LOCATIONS.len(),
        stage: "towns",
    });
    let towns: Vec<Town> = LOCATIONS
        .par_iter()
        .map(|loc| Town::build(loc, cfg.seed))
        .collect::<Result<_, _>>()?;
    progress(SynthProgress {
        done: LOCATIONS.len(),
        total: LOCATIONS.len(),
        stage: "towns",
    });
    Ok(towns)
}

/// Simulates every planned scene, a few at a time in parallel.
fn simulate_scenes(
    cfg: &SynthConfig,
    plans: &[Plan],
    towns: &[Town],
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<Vec<Scene>, SynthError> {
    let frames = cfg.frames_per_scene;
    let mut scenes: Vec<Scene> = Vec::with_capacity(plans.len());
    let chunk = rayon::current_num_threads().max(1) * 2;
    for group in plans.chunks(chunk) {
        let sims: Vec<Scene> = group
            .par_iter()
            .map(|p| {
                scenario::build_scene(
                    &towns[town_index(p.location)],
                    cfg.seed,
                    p.index,
                    &p.name,
                    frames,
                    p.turn_focused,
                )
            })
            .collect::<Result<_, _>>()?;
        scenes.extend(sims);
        progress(SynthProgress {
            done: scenes.len(),
            total: plans.len(),
            stage: "simulate",
        });
    }
    Ok(scenes)
}

/// The tables that do not depend on the scenes: attributes, visibilities, categories, sensors.
fn static_tables() -> Tables {
    let mut t = Tables::default();
    for name in ATTRIBUTES {
        t.attribute.push(tables::Attribute {
            token: token(&format!("attribute/{name}")),
            name: name.to_string(),
            description: format!("synthetic {name}"),
        });
    }
    for (tok, level, desc) in [
        (
            "1",
            "v0-40",
            "visibility of whole object is between 0 and 40%",
        ),
        (
            "2",
            "v40-60",
            "visibility of whole object is between 40 and 60%",
        ),
        (
            "3",
            "v60-80",
            "visibility of whole object is between 60 and 80%",
        ),
        (
            "4",
            "v80-100",
            "visibility of whole object is between 80 and 100%",
        ),
    ] {
        t.visibility.push(tables::Visibility {
            token: tok.into(),
            level: level.into(),
            description: desc.into(),
        });
    }
    for name in CATEGORIES {
        t.category.push(tables::Category {
            token: token(&format!("category/{name}")),
            name: name.to_string(),
            description: format!("synthetic {name}"),
            index: None,
        });
    }
    for m in &CAMERAS {
        t.sensor.push(tables::Sensor {
            token: token(&format!("sensor/{}", m.channel)),
            channel: m.channel.into(),
            modality: Modality::Camera,
        });
    }
    t.sensor.push(tables::Sensor {
        token: token("sensor/LIDAR_TOP"),
        channel: "LIDAR_TOP".into(),
        modality: Modality::Lidar,
    });
    t
}

/// The ground texture of every town that has scenes.
fn ground_textures<'a>(
    cfg: &SynthConfig,
    towns: &'a [Town],
    used: &[&'static str],
) -> Vec<Option<GroundTexture<'a>>> {
    towns
        .par_iter()
        .map(|tw| {
            used.contains(&tw.location.as_str()).then(|| {
                GroundTexture::new(
                    &tw.raster,
                    tw.yellow_centre,
                    sub_seed(cfg.seed, "texture", 0),
                )
            })
        })
        .collect()
}

/// Per-scene records of the whole world, filled scene by scene.
#[derive(Default)]
struct WorldTotals {
    logs_by_location: BTreeMap<&'static str, Vec<String>>,
    velocities: serde_json::Map<String, serde_json::Value>,
    class_histogram: BTreeMap<String, usize>,
    category_histogram: BTreeMap<String, usize>,
    removed: usize,
}

/// What the sensor and table steps of one scene share.
struct SceneContext<'a> {
    cfg: &'a SynthConfig,
    out: &'a Path,
    output: &'a Output,
    town: &'a Town,
    texture: &'a GroundTexture<'a>,
    intrinsics: &'a [Intrinsics],
}

/// One scene's captures: keyframe times, annotated agents, sensor jobs and what they saw.
struct Captured {
    key_us: Vec<i64>,
    slots: Vec<Vec<Slot>>,
    jobs: Vec<Job>,
    /// Lidar points per annotated agent and keyframe.
    counts: Vec<Vec<u32>>,
    /// Camera (covered, visible) pixels per annotated agent and keyframe.
    vis: Vec<Vec<(u32, u32)>>,
}

/// Renders and scans one scene, then adds its tables.
fn write_scene(
    ctx: &SceneContext<'_>,
    plan: &Plan,
    scene: &Scene,
    t: &mut Tables,
    totals: &mut WorldTotals,
) -> Result<(), SynthError> {
    let frames = ctx.cfg.frames_per_scene;
    let sim = &scene.sim;
    totals.removed += scene.removed;
    let key_us: Vec<i64> = (0..frames)
        .map(|k| plan.t0_us + k as i64 * 500_000)
        .collect();
    let slots = keyframe_slots(sim, frames);
    let jobs = sensor_jobs(ctx.cfg, plan, &key_us);
    let scenery = scenery(ctx.town);
    let results = capture(ctx, plan, sim, &slots, &scenery, &jobs)?;
    let (counts, vis) = keyframe_visibility(&jobs, results, &slots, frames);
    let cap = Captured {
        key_us,
        slots,
        jobs,
        counts,
        vis,
    };
    scene_tables(ctx, plan, scene, &cap, t, totals);
    Ok(())
}

/// The agents annotated at each keyframe (within [`ANNOTATION_RADIUS`] of LIDAR_TOP).
fn keyframe_slots(sim: &SimOutput, frames: usize) -> Vec<Vec<Slot>> {
    (0..frames)
        .map(|k| {
            let tk = k as f64 * KEYFRAME_S;
            let (origin, _) = lidar_pose(&sim.ego_at(tk));
            sim.agents
                .iter()
                .enumerate()
                .filter_map(|(ai, a)| {
                    let obb = a.obb_at(sim.t_begin, tk);
                    let d = (obb.center.truncate() - origin.truncate()).length();
                    (d <= ANNOTATION_RADIUS).then(|| {
                        let velocity = a.velocity_at(sim.t_begin, tk);
                        Slot {
                            agent: ai,
                            obb,
                            velocity,
                            speed: a.at(sim.t_begin, tk).v,
                        }
                    })
                })
                .collect()
        })
        .collect()
}

/// The captures of one scene: a lidar sweep at every keyframe and between keyframes, and every
/// camera near each keyframe (its mount's offset plus a seeded jitter).
fn sensor_jobs(cfg: &SynthConfig, plan: &Plan, key_us: &[i64]) -> Vec<Job> {
    let frames = key_us.len();
    let mut jobs = Vec::new();
    for (k, &t_key) in key_us.iter().enumerate() {
        jobs.push(Job::Lidar {
            key: Some(k),
            t_us: t_key,
        });
        if k + 1 < frames {
            for j in 1..=cfg.lidar_sweeps {
                jobs.push(Job::Lidar {
                    key: None,
                    t_us: t_key + (j as i64 * 500_000) / (cfg.lidar_sweeps as i64 + 1),
                });
            }
        }
        let mut jitter = stream(cfg.seed, "camera-jitter", (plan.index * 100_000 + k) as u64);
        for (c, m) in CAMERAS.iter().enumerate() {
            jobs.push(Job::Camera {
                key: k,
                cam: c,
                t_us: t_key + m.offset_us + jitter.random_range(-1500..=1500i64),
            });
        }
    }
    jobs
}

/// Buildings and trees of the town as camera solids and lidar targets (never annotated).
fn scenery(town: &Town) -> Vec<(Solid, Target)> {
    let mut buildings: Vec<(Solid, Target)> = town
        .buildings
        .iter()
        .map(|b| {
            (
                Solid {
                    obb: b.obb,
                    look: Look::building(b.style),
                    target: None,
                },
                Target {
                    obb: b.obb,
                    intensity: 25.0,
                    annotation: None,
                },
            )
        })
        .collect();
    for tree in &town.trees {
        for (obb, look, intensity) in [
            (tree.trunk, Look::trunk(), 18.0),
            (tree.canopy, Look::canopy(tree.shade), 9.0),
        ] {
            buildings.push((
                Solid {
                    obb,
                    look,
                    target: None,
                },
                Target {
                    obb,
                    intensity,
                    annotation: None,
                },
            ));
        }
    }
    buildings
}

/// Runs every sensor job of a scene in parallel, writing each lidar sweep and camera JPEG, and
/// returns what each saw of the annotated agents.
fn capture(
    ctx: &SceneContext<'_>,
    plan: &Plan,
    sim: &SimOutput,
    slots: &[Vec<Slot>],
    buildings: &[(Solid, Target)],
    jobs: &[Job],
) -> Result<Vec<JobResult>, SynthError> {
    let scene = SceneCapture {
        ctx,
        plan,
        sim,
        slots,
        buildings,
    };
    jobs.par_iter()
        .map(|job| match *job {
            Job::Lidar { key, t_us } => scene.lidar(key, t_us),
            Job::Camera { key, cam, t_us } => scene.camera(key, cam, t_us),
        })
        .collect::<Result<_, _>>()
}

/// What every sensor job of one scene reads.
struct SceneCapture<'a> {
    ctx: &'a SceneContext<'a>,
    plan: &'a Plan,
    sim: &'a SimOutput,
    /// The annotated agents of each keyframe.
    slots: &'a [Vec<Slot>],
    buildings: &'a [(Solid, Target)],
}

impl SceneCapture<'_> {
    /// Scene time (s) of `u` µs.
    fn scene_t(&self, u: i64) -> f64 {
        (u - self.plan.t0_us) as f64 / 1e6
    }

    /// One lidar sweep at `t_us` (keyframe `key`: annotated boxes are the keyframe's), written as
    /// `.pcd.bin`; returns the points per annotated box.
    fn lidar(&self, key: Option<usize>, t_us: i64) -> Result<JobResult, SynthError> {
        let (cfg, output, town) = (self.ctx.cfg, self.ctx.output, self.ctx.town);
        let (plan, sim, slots, buildings) = (self.plan, self.sim, self.slots, self.buildings);
        let tt = self.scene_t(t_us);
        let ego = sim.ego_at(tt);
        let (origin, yaw) = lidar_pose(&ego);
        let mut targets: Vec<Target> = Vec::new();
        let slot_of = |ai: usize| key.and_then(|k| slots[k].iter().position(|s| s.agent == ai));
        for (ai, a) in sim.agents.iter().enumerate() {
            let obb = match key {
                Some(k) => match slot_of(ai) {
                    Some(si) => slots[k][si].obb,
                    None => a.obb_at(sim.t_begin, tt),
                },
                None => a.obb_at(sim.t_begin, tt),
            };
            if (obb.center - origin).truncate().length() < lidar::MAX_RANGE + 15.0 {
                targets.push(Target {
                    obb,
                    intensity: intensity_of(a.spec.kind),
                    annotation: slot_of(ai),
                });
            }
        }
        targets.extend(
            buildings
                .iter()
                .filter(|(_, b)| {
                    (b.obb.center - origin).truncate().length() < lidar::MAX_RANGE + 40.0
                })
                .map(|(_, b)| *b),
        );
        let n_ann = key.map_or(0, |k| slots[k].len());
        let scan = lidar::scan(
            origin,
            yaw,
            &targets,
            &town.raster,
            n_ann,
            sub_seed(cfg.seed, &plan.name, t_us as u64),
        );
        let folder = if key.is_some() { "samples" } else { "sweeps" };
        output.write(
            &channel_path(folder, "LIDAR_TOP", &plan.logfile, t_us, "pcd.bin"),
            &scan.to_bytes(),
        )?;
        Ok(JobResult::Lidar(scan.counts))
    }

    /// One camera image of keyframe `key` from camera `cam` at `t_us`, written as JPEG; returns
    /// the annotated agents' coverage.
    fn camera(&self, key: usize, cam: usize, t_us: i64) -> Result<JobResult, SynthError> {
        let (cfg, out, output, texture) = (
            self.ctx.cfg,
            self.ctx.out,
            self.ctx.output,
            self.ctx.texture,
        );
        let (plan, sim, slots, buildings) = (self.plan, self.sim, self.slots, self.buildings);
        let intrinsics = self.ctx.intrinsics;
        let (w, h) = (cfg.image_width, cfg.image_height);
        let tt = self.scene_t(t_us);
        let ego = sim.ego_at(tt);
        let mount = &CAMERAS[cam];
        let k = &intrinsics[cam];
        let ego_rot = DMat3::from_rotation_z(ego.yaw);
        let center = DVec3::new(ego.x, ego.y, 0.0) + ego_rot * DVec3::from_array(mount.translation);
        let view = View {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: w as usize,
            height: h as usize,
            rotation: ego_rot * DMat3::from_quat(camera_rotation(mount)),
            center,
        };
        let mut solids: Vec<Solid> = Vec::new();
        for (ai, a) in sim.agents.iter().enumerate() {
            let obb = a.obb_at(sim.t_begin, tt);
            if (obb.center - center).truncate().length() < 110.0 {
                let target = slots[key].iter().position(|s| s.agent == ai);
                solids.push(Solid {
                    obb,
                    look: a.spec.look,
                    target,
                });
            }
        }
        solids.extend(
            buildings
                .iter()
                .filter(|(b, _)| (b.obb.center - center).truncate().length() < 220.0)
                .map(|(b, _)| *b),
        );
        let frame = render::render(
            &view,
            texture,
            &solids,
            &plan.lighting,
            sub_seed(cfg.seed, &plan.name, t_us as u64),
        );
        let path = channel_path("samples", mount.channel, &plan.logfile, t_us, "jpg");
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, cfg.jpeg_quality)
            .encode(&frame.rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| SynthError::Image {
                path: out.join(&path),
                source: e,
            })?;
        output.write(&path, &jpeg)?;
        Ok(JobResult::Camera(frame.coverage))
    }
}

/// Per-keyframe lidar point counts and camera visibility of the annotated agents.
#[allow(clippy::type_complexity)]
fn keyframe_visibility(
    jobs: &[Job],
    results: Vec<JobResult>,
    slots: &[Vec<Slot>],
    frames: usize,
) -> (Vec<Vec<u32>>, Vec<Vec<(u32, u32)>>) {
    let mut counts: Vec<Vec<u32>> = vec![Vec::new(); frames];
    let mut vis: Vec<Vec<(u32, u32)>> = slots.iter().map(|s| vec![(0, 0); s.len()]).collect();
    for (job, res) in jobs.iter().zip(results) {
        match (job, res) {
            (Job::Lidar { key: Some(k), .. }, JobResult::Lidar(c)) => counts[*k] = c,
            (Job::Camera { key, .. }, JobResult::Camera(cov)) => {
                for (slot, covered, visible) in cov {
                    if let Some(v) = vis[*key].get_mut(slot) {
                        v.0 += covered;
                        v.1 += visible;
                    }
                }
            }
            _ => {}
        }
    }
    (counts, vis)
}

/// The tables of one scene: log, samples, calibration, sample_data chains, instances and
/// annotations, the scene record.
fn scene_tables(
    ctx: &SceneContext<'_>,
    plan: &Plan,
    scene: &Scene,
    cap: &Captured,
    t: &mut Tables,
    totals: &mut WorldTotals,
) {
    let frames = ctx.cfg.frames_per_scene;
    let log_token = token(&format!("log/{}", plan.logfile));
    t.log.push(tables::Log {
        token: log_token.clone(),
        logfile: plan.logfile.clone(),
        vehicle: plan.vehicle.into(),
        date_captured: plan.date.clone(),
        location: plan.location.into(),
    });
    totals
        .logs_by_location
        .entry(plan.location)
        .or_default()
        .push(log_token.clone());
    let (scene_token, sample_tokens) = push_samples(plan, &cap.key_us, t);
    push_calibration(plan, ctx.intrinsics, t);
    push_sample_data(ctx, plan, &scene.sim, cap, &sample_tokens, t);
    push_annotations(plan, &scene.sim, cap, &sample_tokens, t, totals);
    let description = describe(scene, plan, frames);
    t.scene.push(tables::Scene {
        token: scene_token,
        log_token,
        nbr_samples: frames as u32,
        first_sample_token: sample_tokens[0].clone(),
        last_sample_token: sample_tokens[frames - 1].clone(),
        name: plan.name.clone(),
        description,
    });
}

/// The sample records of one scene (one per keyframe, chained); returns the scene token and the
/// sample tokens.
fn push_samples(plan: &Plan, key_us: &[i64], t: &mut Tables) -> (String, Vec<String>) {
    let frames = key_us.len();
    let scene_token = token(&format!("scene/{}", plan.name));
    let sample_tokens: Vec<String> = (0..frames)
        .map(|k| token(&format!("sample/{}/{k}", plan.name)))
        .collect();
    for k in 0..frames {
        t.sample.push(tables::Sample {
            token: sample_tokens[k].clone(),
            timestamp: key_us[k],
            prev: if k > 0 {
                sample_tokens[k - 1].clone()
            } else {
                String::new()
            },
            next: if k + 1 < frames {
                sample_tokens[k + 1].clone()
            } else {
                String::new()
            },
            scene_token: scene_token.clone(),
        });
    }
    (scene_token, sample_tokens)
}

/// The calibrated sensors of one scene (every camera and LIDAR_TOP).
fn push_calibration(plan: &Plan, intrinsics: &[Intrinsics], t: &mut Tables) {
    let calib_token = |ch: &str| token(&format!("calibrated_sensor/{}/{ch}", plan.name));
    for (c, m) in CAMERAS.iter().enumerate() {
        t.calibrated_sensor.push(tables::CalibratedSensor {
            token: calib_token(m.channel),
            sensor_token: token(&format!("sensor/{}", m.channel)),
            translation: m.translation,
            rotation: quat_to_wxyz(camera_rotation(m)),
            camera_intrinsic: intrinsics[c].matrix().iter().map(|r| r.to_vec()).collect(),
        });
    }
    t.calibrated_sensor.push(tables::CalibratedSensor {
        token: calib_token("LIDAR_TOP"),
        sensor_token: token("sensor/LIDAR_TOP"),
        translation: LIDAR_TRANSLATION,
        rotation: quat_to_wxyz(lidar_rotation()),
        camera_intrinsic: Vec::new(),
    });
}

/// The sample_data records and their ego poses, chained per channel in time order.
fn push_sample_data(
    ctx: &SceneContext<'_>,
    plan: &Plan,
    sim: &SimOutput,
    cap: &Captured,
    sample_tokens: &[String],
    t: &mut Tables,
) {
    let (jobs, key_us) = (&cap.jobs, &cap.key_us);
    let frames = key_us.len();
    let (w, h) = (ctx.cfg.image_width, ctx.cfg.image_height);
    let scene_t = |u: i64| (u - plan.t0_us) as f64 / 1e6;
    let calib_token = |ch: &str| token(&format!("calibrated_sensor/{}/{ch}", plan.name));
    // sample_data chains per channel.
    let mut channels: BTreeMap<&str, Vec<ChannelRecord>> = BTreeMap::new();
    for job in jobs {
        match *job {
            Job::Lidar { key, t_us } => {
                let sample =
                    key.unwrap_or_else(|| key_us.partition_point(|&u| u < t_us).min(frames - 1));
                channels
                    .entry("LIDAR_TOP")
                    .or_default()
                    .push((t_us, key, sample));
            }
            Job::Camera { key, cam, t_us } => channels
                .entry(CAMERAS[cam].channel)
                .or_default()
                .push((t_us, Some(key), key)),
        }
    }
    for (ch, mut recs) in channels {
        recs.sort_by_key(|r| r.0);
        let lidar = ch == "LIDAR_TOP";
        let toks: Vec<String> = recs
            .iter()
            .map(|r| token(&format!("sample_data/{}/{ch}/{}", plan.name, r.0)))
            .collect();
        for (i, (t_us, key, sample)) in recs.iter().enumerate() {
            let e = sim.ego_at(scene_t(*t_us));
            t.ego_pose.push(tables::EgoPose {
                token: toks[i].clone(),
                timestamp: *t_us,
                rotation: wxyz_from_yaw(e.yaw),
                translation: [e.x, e.y, 0.0],
            });
            let folder = if key.is_some() { "samples" } else { "sweeps" };
            t.sample_data.push(tables::SampleData {
                token: toks[i].clone(),
                sample_token: sample_tokens[*sample].clone(),
                ego_pose_token: toks[i].clone(),
                calibrated_sensor_token: calib_token(ch),
                timestamp: *t_us,
                fileformat: if lidar { "pcd".into() } else { "jpg".into() },
                is_key_frame: key.is_some(),
                height: if lidar { 0 } else { h },
                width: if lidar { 0 } else { w },
                filename: channel_path(
                    folder,
                    ch,
                    &plan.logfile,
                    *t_us,
                    if lidar { "pcd.bin" } else { "jpg" },
                ),
                prev: if i > 0 {
                    toks[i - 1].clone()
                } else {
                    String::new()
                },
                next: if i + 1 < toks.len() {
                    toks[i + 1].clone()
                } else {
                    String::new()
                },
            });
        }
    }
}

/// Instances and annotations: one instance per contiguous run of keyframes of an agent.
fn push_annotations(
    plan: &Plan,
    sim: &SimOutput,
    cap: &Captured,
    sample_tokens: &[String],
    t: &mut Tables,
    totals: &mut WorldTotals,
) {
    let (slots, counts, vis) = (&cap.slots, &cap.counts, &cap.vis);
    let velocities = &mut totals.velocities;
    let summary_cat = &mut totals.category_histogram;
    let summary_cls = &mut totals.class_histogram;
    let mut runs: BTreeMap<usize, Vec<Vec<(usize, usize)>>> = BTreeMap::new();
    for (k, ks) in slots.iter().enumerate() {
        for (si, s) in ks.iter().enumerate() {
            let r = runs.entry(s.agent).or_default();
            let extend = r
                .last()
                .and_then(|run| run.last())
                .is_some_and(|&(pk, _)| pk + 1 == k);
            if extend {
                if let Some(run) = r.last_mut() {
                    run.push((k, si));
                }
            } else {
                r.push(vec![(k, si)]);
            }
        }
    }
    for (agent, agent_runs) in runs {
        let track = &sim.agents[agent];
        let category = track.spec.kind.category();
        for (ri, run) in agent_runs.iter().enumerate() {
            let inst = token(&format!("instance/{}/{}/{ri}", plan.name, track.spec.id));
            let ann: Vec<String> = run
                .iter()
                .map(|(k, _)| {
                    token(&format!(
                        "sample_annotation/{}/{}/{k}",
                        plan.name, track.spec.id
                    ))
                })
                .collect();
            t.instance.push(tables::Instance {
                token: inst.clone(),
                category_token: token(&format!("category/{category}")),
                nbr_annotations: run.len() as u32,
                first_annotation_token: ann[0].clone(),
                last_annotation_token: ann[ann.len() - 1].clone(),
            });
            for (i, &(k, si)) in run.iter().enumerate() {
                let s = &slots[k][si];
                let n_pts = counts[k].get(si).copied().unwrap_or(0);
                let (cov, visible) = vis[k][si];
                let attribute = attribute_of(track, s.speed);
                t.sample_annotation.push(tables::SampleAnnotation {
                    token: ann[i].clone(),
                    sample_token: sample_tokens[k].clone(),
                    instance_token: inst.clone(),
                    visibility_token: visibility_token(cov, visible).into(),
                    attribute_tokens: attribute
                        .map(|a| token(&format!("attribute/{a}")))
                        .into_iter()
                        .collect(),
                    translation: s.obb.center.to_array(),
                    size: [s.obb.half.y * 2.0, s.obb.half.x * 2.0, s.obb.half.z * 2.0],
                    rotation: wxyz_from_yaw(s.obb.yaw),
                    prev: if i > 0 {
                        ann[i - 1].clone()
                    } else {
                        String::new()
                    },
                    next: if i + 1 < ann.len() {
                        ann[i + 1].clone()
                    } else {
                        String::new()
                    },
                    num_lidar_pts: n_pts,
                    num_radar_pts: 0,
                });
                velocities.insert(ann[i].clone(), json!([s.velocity.x, s.velocity.y]));
                *summary_cat.entry(category.to_string()).or_default() += 1;
                if n_pts > 0
                    && let Some(c) = DetClass::from_category(category)
                {
                    *summary_cls.entry(c.name().to_string()).or_default() += 1;
                }
            }
        }
    }
}

/// Train/val scene names and which scenes have a turning sample.
struct Split {
    turning: Vec<bool>,
    val: Vec<usize>,
    train_scenes: Vec<String>,
    val_scenes: Vec<String>,
}

/// Writes the tables, `splits.json` and the annotation velocities.
fn write_tables_and_splits(
    cfg: &SynthConfig,
    (out, output): (&Path, &Output),
    t: &Tables,
    (plans, scenes): (&[Plan], &[Scene]),
    velocities: serde_json::Map<String, serde_json::Value>,
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<Split, SynthError> {
    let frames = cfg.frames_per_scene;
    progress(SynthProgress {
        done: 0,
        total: 1,
        stage: "tables",
    });
    let version = &cfg.version;
    for (name, bytes) in t.to_json().map_err(|(name, e)| SynthError::Json {
        path: name.path(out, version),
        source: e,
    })? {
        output.write(&format!("{version}/{}", name.file_name()), &bytes)?;
    }
    let names: Vec<String> = plans.iter().map(|p| p.name.clone()).collect();
    let turning: Vec<bool> = scenes
        .iter()
        .map(|s| has_turning_sample(&s.sim, frames, 2.5))
        .collect();
    let val = choose_val(cfg, &turning);
    let train_scenes: Vec<String> = (0..names.len())
        .filter(|i| !val.contains(i))
        .map(|i| names[i].clone())
        .collect();
    let val_scenes: Vec<String> = val.iter().map(|&i| names[i].clone()).collect();
    let splits = json!({"synth_all": names, "synth_train": train_scenes, "synth_val": val_scenes});
    let bytes = serde_json::to_vec_pretty(&splits).map_err(|e| SynthError::Json {
        path: out.join(version).join("splits.json"),
        source: e,
    })?;
    output.write(&format!("{version}/splits.json"), &bytes)?;
    let bytes = serde_json::to_vec(&serde_json::Value::Object(velocities)).map_err(|e| {
        SynthError::Json {
            path: out.join("synth_meta/annotation_velocity.json"),
            source: e,
        }
    })?;
    output.write("synth_meta/annotation_velocity.json", &bytes)?;
    progress(SynthProgress {
        done: 1,
        total: 1,
        stage: "tables",
    });
    Ok(Split {
        turning,
        val,
        train_scenes,
        val_scenes,
    })
}

/// Writes every location's map expansion and basemap, and the semantic prior of those with
/// scenes.
fn write_maps(
    (out, output): (&Path, &Output),
    towns: &[Town],
    used: &[&'static str],
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<(), SynthError> {
    progress(SynthProgress {
        done: 0,
        total: towns.len(),
        stage: "maps",
    });
    towns
        .par_iter()
        .map(|town| -> Result<(), SynthError> {
            let loc = town.location.as_str();
            let rel = format!("maps/expansion/{loc}.json");
            let bytes =
                serde_json::to_vec(&expansion_json(town)).map_err(|e| SynthError::Json {
                    path: out.join(&rel),
                    source: e,
                })?;
            output.write(&rel, &bytes)?;
            let base = format!("maps/basemap/{loc}.png");
            let png = town
                .raster
                .to_png(|m| match m {
                    Material::Grass | Material::Building => 0,
                    Material::Asphalt | Material::Shoulder => 70,
                    Material::Sidewalk => 120,
                    Material::Kerb => 160,
                    Material::PaintWhite | Material::PaintYellow => 255,
                })
                .map_err(|e| SynthError::Image {
                    path: out.join(&base),
                    source: e,
                })?;
            output.write(&base, &png)?;
            if used.contains(&loc)
                && let Some(hash) = map_hash(loc)
            {
                let rel = format!("maps/{hash}.png");
                let png = town
                    .raster
                    .to_png(|m| {
                        if m.is_drivable() || matches!(m, Material::Sidewalk | Material::Kerb) {
                            255
                        } else {
                            0
                        }
                    })
                    .map_err(|e| SynthError::Image {
                        path: out.join(&rel),
                        source: e,
                    })?;
                output.write(&rel, &png)?;
            }
            Ok(())
        })
        .collect::<Result<Vec<()>, _>>()?;
    progress(SynthProgress {
        done: towns.len(),
        total: towns.len(),
        stage: "maps",
    });
    Ok(())
}

/// Writes the CAN bus files of every scene.
fn write_can_bus(
    cfg: &SynthConfig,
    (out, output): (&Path, &Output),
    plans: &[Plan],
    scenes: &[Scene],
    progress: &mut dyn FnMut(SynthProgress),
) -> Result<(), SynthError> {
    let frames = cfg.frames_per_scene;
    let t_last = (frames - 1) as f64 * KEYFRAME_S;
    plans
        .par_iter()
        .zip(scenes.par_iter())
        .map(|(plan, scene)| -> Result<(), SynthError> {
            let files =
                can_bus::scene_files(&plan.name, &scene.sim, plan.t0_us, -1.0, t_last + 1.0)
                    .map_err(|e| SynthError::Json {
                        path: out.join("can_bus").join(&plan.name),
                        source: e,
                    })?;
            for (name, bytes) in files {
                output.write(&format!("can_bus/{name}"), &bytes)?;
            }
            Ok(())
        })
        .collect::<Result<Vec<()>, _>>()?;
    progress(SynthProgress {
        done: plans.len(),
        total: plans.len(),
        stage: "can_bus",
    });
    Ok(())
}

/// The world's statistics.
fn summarize(
    cfg: &SynthConfig,
    (plans, scenes): (&[Plan], &[Scene]),
    t: &Tables,
    output: &Output,
    split: Split,
    totals: WorldTotals,
) -> SynthSummary {
    let frames = cfg.frames_per_scene;
    let t_last = (frames - 1) as f64 * KEYFRAME_S;
    let Split {
        turning,
        val,
        train_scenes,
        val_scenes,
    } = split;
    let WorldTotals {
        class_histogram: summary_cls,
        category_histogram: summary_cat,
        removed,
        ..
    } = totals;
    let mut commands: BTreeMap<String, usize> = Command::ALL
        .iter()
        .map(|c| (c.name().to_string(), 0))
        .collect();
    let mut stopped = 0usize;
    let (mut max_v, mut max_a, mut max_lat) = (0.0f64, 0.0f64, 0.0f64);
    for s in scenes {
        for c in scenario::commands(&s.sim, frames) {
            *commands.entry(c.name().to_string()).or_default() += 1;
        }
        for k in 0..frames {
            stopped += usize::from(s.sim.ego_at(k as f64 * KEYFRAME_S).v < 0.2);
        }
        for (i, e) in s.sim.ego.iter().enumerate() {
            let tt = s.sim.t_begin + i as f64 * super::track::SIM_DT;
            if tt >= -1.0 && tt <= t_last + 1.0 {
                max_v = max_v.max(e.v);
                max_a = max_a.max(e.a.abs());
                max_lat = max_lat.max(e.lateral_accel().abs());
            }
        }
    }
    let future: usize = commands.values().sum();
    let turning_kf =
        commands.get("left").copied().unwrap_or(0) + commands.get("right").copied().unwrap_or(0);
    let mut per_location: BTreeMap<String, usize> = BTreeMap::new();
    for p in plans {
        *per_location.entry(p.location.to_string()).or_default() += 1;
    }
    let (files, bytes) = output.counts();
    SynthSummary {
        scenes: plans.len(),
        samples: t.sample.len(),
        files,
        bytes,
        sample_data: t.sample_data.len(),
        annotations: t.sample_annotation.len(),
        instances: t.instance.len(),
        future_keyframes: future,
        turning_share: if future > 0 {
            turning_kf as f64 / future as f64
        } else {
            0.0
        },
        command_histogram: commands,
        class_histogram: summary_cls,
        category_histogram: summary_cat,
        scenes_per_location: per_location,
        train_scenes,
        val_turning_scenes: val.iter().filter(|&&i| turning[i]).count(),
        val_scenes,
        removed_agents: removed,
        max_ego_speed: max_v,
        max_ego_accel: max_a,
        max_ego_lateral_accel: max_lat,
        ego_stopped_share: stopped as f64 / (plans.len() * frames) as f64,
    }
}

/// Validation scenes: a seeded draw of about `val_fraction` of the scenes, swapped so that at least
/// one turning scene is in it when any exists.
fn choose_val(cfg: &SynthConfig, turning: &[bool]) -> Vec<usize> {
    let n = turning.len();
    let mut count = (cfg.val_fraction * n as f64).round() as usize;
    if cfg.val_fraction > 0.0 && n >= 2 {
        count = count.clamp(1, n - 1);
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| sub_seed(cfg.seed, "split", i as u64));
    let mut val: Vec<usize> = order[..count.min(n)].to_vec();
    if !val.is_empty()
        && !val.iter().any(|&i| turning[i])
        && let Some(&swap) = order[count..].iter().find(|&&i| turning[i])
    {
        val[0] = swap;
    }
    val.sort_unstable();
    val
}

fn describe(scene: &Scene, plan: &Plan, frames: usize) -> String {
    let cmds = scenario::commands(&scene.sim, frames);
    let left = cmds.iter().filter(|c| **c == Command::Left).count();
    let right = cmds.iter().filter(|c| **c == Command::Right).count();
    let mut what = Vec::new();
    if left > 0 {
        what.push("left turn");
    }
    if right > 0 {
        what.push("right turn");
    }
    if what.is_empty() {
        what.push("straight drive");
    }
    let stops = (0..frames).any(|k| scene.sim.ego_at(k as f64 * KEYFRAME_S).v < 0.2);
    if stops {
        what.push("stop");
    }
    if scene
        .sim
        .agents
        .iter()
        .any(|a| a.spec.kind == AgentKind::Cone)
    {
        what.push("roadworks");
    }
    let lateral = lidar_lateral(&scene.sim, 0, frames.saturating_sub(1).min(6));
    format!(
        "Synthetic {} in {}: {} (lateral {:+.1} m over the first 3 s)",
        if plan.turn_focused {
            "urban drive"
        } else {
            "drive"
        },
        plan.location,
        what.join(", "),
        lateral
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_names_skip_can_blacklist() {
        let names = scene_names(400);
        assert_eq!(names[0], "scene-0001");
        for bad in [
            "scene-0161",
            "scene-0170",
            "scene-0176",
            "scene-0309",
            "scene-0314",
            "scene-0071",
        ] {
            assert!(!names.contains(&bad.to_string()), "{bad}");
        }
        let unique: std::collections::BTreeSet<&String> = names.iter().collect();
        assert_eq!(unique.len(), 400);
    }

    #[test]
    fn civil_dates_round_trip() {
        assert_eq!(days_from_civil(1970, 1, 1), 0);
        assert_eq!(days_from_civil(2018, 7, 24), 17_736);
        assert_eq!(civil_from_days(17_736), (2018, 7, 24));
        for d in [0, 59, 60, 365, 17_000, 20_000] {
            let (y, m, dd) = civil_from_days(d);
            assert_eq!(days_from_civil(y, m, dd), d);
        }
    }

    fn tree(root: &Path) -> BTreeMap<String, Vec<u8>> {
        let mut out = BTreeMap::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).expect("read_dir") {
                let p = e.expect("entry").path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    let rel = p
                        .strip_prefix(root)
                        .expect("prefix")
                        .to_string_lossy()
                        .into_owned();
                    out.insert(rel, std::fs::read(&p).expect("read"));
                }
            }
        }
        out
    }

    #[test]
    fn output_is_byte_identical_whatever_the_thread_count() {
        let cfg = SynthConfig {
            scenes: 2,
            frames_per_scene: 3,
            image_width: 64,
            image_height: 36,
            lidar_sweeps: 1,
            seed: 3,
            ..Default::default()
        };
        let base =
            std::env::temp_dir().join(format!("momad_synth_determinism_{}", std::process::id()));
        let mut trees = Vec::new();
        let mut summaries = Vec::new();
        for threads in [1usize, 2] {
            let dir = base.join(format!("t{threads}"));
            let _ = std::fs::remove_dir_all(&dir);
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let summary = pool
                .install(|| generate(&cfg, &dir, &mut |_| {}))
                .expect("generate");
            trees.push(tree(&dir));
            summaries.push(summary);
        }
        assert_eq!(summaries[0], summaries[1]);
        let (a, b) = (&trees[0], &trees[1]);
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        for (name, bytes) in a {
            assert!(bytes == &b[name], "{name} differs between 1 and 2 threads");
        }
        // Every file is counted in the summary (the marker aside).
        assert_eq!(a.len() - 1, summaries[0].files);
        assert_eq!(
            a.iter()
                .filter(|(n, _)| !n.ends_with(super::super::output::MARKER))
                .map(|(_, b)| b.len() as u64)
                .sum::<u64>(),
            summaries[0].bytes
        );
        // A different seed gives a different world.
        let other = base.join("other");
        let _ = std::fs::remove_dir_all(&other);
        generate(
            &SynthConfig {
                seed: 4,
                ..cfg.clone()
            },
            &other,
            &mut |_| {},
        )
        .expect("generate");
        let c = tree(&other);
        assert!(
            c.keys().any(|k| k.contains("scene-0001_pose"))
                && c.iter().any(|(k, v)| a.get(k).is_some_and(|w| w != v))
        );
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn rejects_bad_config_before_touching_the_disk() {
        let dir = std::env::temp_dir().join(format!("momad_synth_badcfg_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let err = generate(
            &SynthConfig {
                image_width: 8,
                ..Default::default()
            },
            &dir,
            &mut |_| {},
        )
        .expect_err("bad width");
        assert!(err.to_string().contains("image_width"), "{err}");
        assert!(!dir.exists());
    }

    #[test]
    fn validation_split_contains_a_turning_scene() {
        let cfg = SynthConfig {
            scenes: 8,
            ..Default::default()
        };
        let mut turning = vec![false; 8];
        turning[5] = true;
        let val = choose_val(&cfg, &turning);
        assert_eq!(val.len(), 2);
        assert!(val.contains(&5));
    }
}
