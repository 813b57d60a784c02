//! Sample assembly: one nuScenes keyframe → one [`Sample`] in the conventions of `docs/frames.md`,
//! computed the way SparseDrive's converter (`tools/data_converter/nuscenes_converter.py`) and the
//! devkit compute it.
//!
//! - Cameras: `obtain_sensor2top` (the camera's own ego pose, through the global frame), then
//!   `lidar2img = [K 0; 0 1] · lidar2cam`.
//! - Boxes: `get_sample_data(LIDAR_TOP)` boxes (centre and orientation moved by the inverse ego
//!   pose, then the inverse calibration), sizes `[l, w, h]`, yaw = pyquaternion's
//!   `yaw_pitch_roll[0]` ([`pyquaternion_yaw`]); velocity =
//!   `box_velocity` (centred difference, 1.5 s `max_time_diff`, doubled when centred) with
//!   `[vx, vy, 0]` rotated into the lidar frame; only annotations with
//!   `num_lidar_pts + num_radar_pts > 0` (SparseDrive's `valid_flag`), every category kept.
//! - Agent futures: `PredictHelper.get_future_for_agent(seconds = 6, in_agent_frame = True)`
//!   (at most 12 annotations less than 6.15 s ahead) mapped back with
//!   `convert_local_coords_to_global(·, box.center, box.orientation)`, as per-step offsets.
//! - Ego future: LIDAR_TOP keyframe origins of the next 12 samples in the current lidar frame,
//!   held at the scene end (offset 0, mask false). Commands from the held absolute position at
//!   step 6 (3 s) and step 12 (6 s).
//! - Ego status: the nearest CAN `pose` / `steeranglefeedback` messages (`locate_message`); for
//!   a scene without CAN bus files, [`EgoStatusFallback`].
//! - Map: [`crate::map_vector::vectorize`] at `lidar2global`.

use crate::portable_math::PortableMath;
use std::collections::BTreeMap;

use glam::{DAffine3, DMat3, DMat4, DQuat, DVec2, DVec3};
use rayon::prelude::*;

use crate::classes::{CAMERAS, Command, DetClass, LIDAR};
use crate::geometry::{mat4_to_rows_f32, pose, quat_from_wxyz, viewpad, yaw_of};
use crate::map_vector::{MapVectorConfig, vectorize};
use crate::nuscenes::tables::SampleAnnotation;
use crate::nuscenes::{
    CanBusError, CanBusScene, Database, DatabaseError, MapExpansion, MapExpansionError, SplitError,
    Splits,
};
use crate::sample::{CameraInfo, FUTURE_STEPS, GlobalBox, GtBox, Sample, Trajectory};

/// The devkit's `box_velocity` default `max_time_diff` (s).
pub const MAX_TIME_DIFF_S: f64 = 1.5;
/// PredictHelper's look-ahead for agent futures (s): `fut_ts / 2` with `fut_ts = 12`.
pub const AGENT_FUTURE_SECONDS: f64 = 6.0;
/// PredictHelper's `BUFFER` (s).
pub const PREDICT_BUFFER_S: f64 = 0.15;
/// Steps of the 3 s horizon (command, 3 s models).
pub const SHORT_HORIZON_STEPS: usize = 6;

/// What `ego_status` holds for a scene without CAN bus files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EgoStatusFallback {
    /// Finite differences of the LIDAR_TOP ego poses around the keyframe (the neighbouring
    /// `sample_data` of the chain, sweeps included): velocity (centred where both neighbours
    /// exist), acceleration (second difference, kinematic only: no gravity term, unlike CAN),
    /// rotation rate (axis-angle of the relative rotation over the time span), steering 0; all in
    /// the keyframe's ego frame.
    #[default]
    FiniteDifference,
    /// All ten values zero (SparseDrive's converter on a CAN bus error).
    Zeros,
}

/// Options of the assembly.
#[derive(Debug, Clone, PartialEq)]
pub struct AssembleConfig {
    /// Compute the vectorised map (needs `maps/expansion/<location>.json` of every log). Default true.
    pub map_vectors: bool,
    /// Map ROI and margins.
    pub map: MapVectorConfig,
    /// Ego status for scenes without CAN bus files.
    pub ego_status_fallback: EgoStatusFallback,
}

impl Default for AssembleConfig {
    fn default() -> Self {
        Self {
            map_vectors: true,
            map: MapVectorConfig::default(),
            ego_status_fallback: EgoStatusFallback::default(),
        }
    }
}

/// Failure to assemble a sample.
#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    /// A token lookup failed.
    #[error(transparent)]
    Database(#[from] DatabaseError),
    /// A sample has no keyframe of a required channel.
    #[error("sample {sample}: no {channel} keyframe in sample_data.json")]
    MissingKeyframe {
        /// The sample token.
        sample: String,
        /// The channel (`LIDAR_TOP`, `CAM_FRONT`, …).
        channel: String,
    },
    /// A camera calibration has no 3×3 `camera_intrinsic`.
    #[error("calibrated_sensor.json: record {token} ({channel}): camera_intrinsic is not 3x3")]
    MissingIntrinsic {
        /// The calibrated_sensor token.
        token: String,
        /// The channel.
        channel: String,
    },
    /// The map expansion of a location could not be read.
    #[error(transparent)]
    Map(#[from] MapExpansionError),
    /// A CAN bus file is malformed.
    #[error(transparent)]
    CanBus(#[from] CanBusError),
    /// A split could not be resolved.
    #[error(transparent)]
    Split(#[from] SplitError),
}

/// Assembles [`Sample`]s from a loaded [`Database`].
#[derive(Debug)]
pub struct SampleAssembler<'a> {
    db: &'a Database,
    config: AssembleConfig,
    maps: BTreeMap<String, MapExpansion>,
}

impl<'a> SampleAssembler<'a> {
    /// Prepares an assembler; with `map_vectors` it reads the map expansion of every location used
    /// by the database's logs (an error names the missing or malformed file).
    pub fn new(db: &'a Database, config: AssembleConfig) -> Result<Self, AssembleError> {
        let mut maps = BTreeMap::new();
        if config.map_vectors {
            for loc in db.locations() {
                let m = MapExpansion::load(db.root(), &loc)?;
                maps.insert(loc, m);
            }
        }
        Ok(Self { db, config, maps })
    }

    /// The database.
    pub fn database(&self) -> &'a Database {
        self.db
    }

    /// Assembles one sample (reads the scene's CAN bus files for it).
    pub fn assemble(&self, sample_token: &str) -> Result<Sample, AssembleError> {
        let s = self.db.sample.try_index(sample_token)?;
        let scene = self.db.scene_of_sample(s);
        let can = CanBusScene::load(self.db.root(), &self.db.scene[scene].name)?;
        self.assemble_index(s, can.as_ref())
    }

    /// Assembles every sample of a scene, in chain order (CAN bus read once).
    pub fn assemble_scene(&self, scene: usize) -> Result<Vec<Sample>, AssembleError> {
        let can = CanBusScene::load(self.db.root(), &self.db.scene[scene].name)?;
        self.db
            .scene_samples(scene)
            .iter()
            .map(|&s| self.assemble_index(s, can.as_ref()))
            .collect()
    }

    /// Assembles the scenes named `scene_names` that exist in the database (names not present are
    /// skipped, as SparseDrive's converter filters a split to the available scenes), in timestamp
    /// order (ties by token). Scenes are assembled in parallel.
    pub fn assemble_scenes(&self, scene_names: &[String]) -> Result<Vec<Sample>, AssembleError> {
        let mut scenes: Vec<usize> = scene_names
            .iter()
            .filter_map(|n| self.db.scene_index_by_name(n).ok())
            .collect();
        scenes.sort_unstable();
        scenes.dedup();
        let per_scene = scenes
            .par_iter()
            .map(|&sc| self.assemble_scene(sc))
            .collect::<Result<Vec<_>, _>>()?;
        let mut out: Vec<Sample> = per_scene.into_iter().flatten().collect();
        out.sort_by(|a, b| {
            a.timestamp_us
                .cmp(&b.timestamp_us)
                .then_with(|| a.token.cmp(&b.token))
        });
        Ok(out)
    }

    /// Assembles a split (official or custom, see [`Splits`]) in timestamp order.
    pub fn assemble_split(&self, split: &str) -> Result<Vec<Sample>, AssembleError> {
        let splits = Splits::load(self.db.root(), self.db.version())?;
        self.assemble_scenes(&splits.scenes(split)?)
    }

    /// Assembles every scene of the database in timestamp order.
    pub fn assemble_all(&self) -> Result<Vec<Sample>, AssembleError> {
        let names: Vec<String> = self
            .db
            .scene
            .rows()
            .iter()
            .map(|s| s.name.clone())
            .collect();
        self.assemble_scenes(&names)
    }

    fn keyframe(&self, s: usize, channel: &str) -> Result<usize, AssembleError> {
        self.db
            .keyframe(s, channel)
            .ok_or_else(|| AssembleError::MissingKeyframe {
                sample: self.db.sample[s].token.clone(),
                channel: channel.to_owned(),
            })
    }

    /// `ego2global · lidar2ego` of sample `s`'s LIDAR_TOP keyframe, and the two parts.
    fn lidar_pose(&self, s: usize) -> Result<(DAffine3, DAffine3, usize), AssembleError> {
        let sd = self.keyframe(s, LIDAR)?;
        let cs = self.db.calibration_of(sd);
        let ep = self.db.ego_pose_of(sd);
        Ok((
            pose(cs.translation, cs.rotation),
            pose(ep.translation, ep.rotation),
            sd,
        ))
    }

    fn assemble_index(&self, s: usize, can: Option<&CanBusScene>) -> Result<Sample, AssembleError> {
        let db = self.db;
        let rec = &db.sample[s];
        let scene = db.scene_of_sample(s);
        let location = db.log_of_scene(scene).location.clone();
        let (lidar2ego, ego2global, lidar_sd) = self.lidar_pose(s)?;
        let lidar2global = ego2global * lidar2ego;
        let global2lidar = lidar2global.inverse();

        let cameras = CAMERAS
            .iter()
            .map(|ch| self.camera(s, ch, &global2lidar))
            .collect::<Result<Vec<_>, _>>()?;

        let mut boxes = Vec::new();
        for &a in db.sample_annotations(s) {
            let ann = &db.sample_annotation[a];
            if ann.num_lidar_pts + ann.num_radar_pts == 0 {
                continue;
            }
            boxes.push(self.gt_box(a, lidar_sd, &global2lidar)?);
        }

        let (ego_future, command, command_6s) = self.ego_future(s, &global2lidar)?;
        let ego_status = match can {
            Some(c) => c.ego_status(rec.timestamp),
            None => match self.config.ego_status_fallback {
                EgoStatusFallback::Zeros => [0.0; 10],
                EgoStatusFallback::FiniteDifference => self.finite_difference_status(lidar_sd),
            },
        };
        let map = match self.maps.get(&location) {
            Some(m) if self.config.map_vectors => vectorize(m, &lidar2global, &self.config.map),
            _ => Vec::new(),
        };
        Ok(Sample {
            token: rec.token.clone(),
            scene_token: rec.scene_token.clone(),
            scene_name: db.scene[scene].name.clone(),
            location,
            timestamp_us: rec.timestamp,
            frame_index: db.frame_index(s),
            scene_len: db.scene_samples(scene).len(),
            lidar_token: db.sample_data[lidar_sd].token.clone(),
            lidar_filename: db.sample_data[lidar_sd].filename.clone(),
            lidar2ego,
            ego2global,
            cameras,
            boxes,
            ego_future,
            command,
            command_6s,
            ego_status,
            map,
        })
    }

    fn camera(
        &self,
        s: usize,
        channel: &str,
        global2lidar: &DAffine3,
    ) -> Result<CameraInfo, AssembleError> {
        let db = self.db;
        let sd = self.keyframe(s, channel)?;
        let rec = &db.sample_data[sd];
        let cs = db.calibration_of(sd);
        let ep = db.ego_pose_of(sd);
        let intrinsic = cs
            .intrinsic()
            .ok_or_else(|| AssembleError::MissingIntrinsic {
                token: cs.token.clone(),
                channel: channel.to_owned(),
            })?;
        let cam2ego = pose(cs.translation, cs.rotation);
        let cam_ego2global = pose(ep.translation, ep.rotation);
        let cam2lidar = *global2lidar * cam_ego2global * cam2ego;
        let lidar2cam = cam2lidar.inverse();
        let lidar2img = viewpad(&intrinsic) * DMat4::from(lidar2cam);
        Ok(CameraInfo {
            channel: channel.to_owned(),
            sample_data_token: rec.token.clone(),
            filename: rec.filename.clone(),
            timestamp_us: rec.timestamp,
            width: rec.width,
            height: rec.height,
            intrinsic,
            cam2ego,
            ego2global: cam_ego2global,
            lidar2cam,
            lidar2img: mat4_to_rows_f32(&lidar2img),
        })
    }

    fn gt_box(
        &self,
        a: usize,
        lidar_sd: usize,
        global2lidar: &DAffine3,
    ) -> Result<GtBox, AssembleError> {
        let db = self.db;
        let ann = &db.sample_annotation[a];
        let center = global2lidar.transform_point3(DVec3::from_array(ann.translation));
        let lidar_rot = quat_from_wxyz(db.calibration_of(lidar_sd).rotation);
        let ego_rot = quat_from_wxyz(db.ego_pose_of(lidar_sd).rotation);
        let q_lidar: DQuat = lidar_rot.inverse() * ego_rot.inverse() * quat_from_wxyz(ann.rotation);
        let yaw = pyquaternion_yaw(q_lidar);
        // PredictHelper converts with `quaternion_yaw` (the heading of R·x), not the box yaw above.
        let heading = yaw_of(&DMat3::from_quat(q_lidar));

        let velocity_global = self.box_velocity(a)?;
        let velocity = velocity_global.map(|v| {
            let v = global2lidar.matrix3 * DVec3::new(v[0], v[1], 0.0);
            [v.x as f32, v.y as f32]
        });
        let future = self.agent_future(ann, center, heading)?;
        let category = db.category_name(a).to_owned();
        let attribute = match ann.attribute_tokens.first() {
            Some(t) => Some(db.attribute.try_get(t)?.name.clone()),
            None => None,
        };
        Ok(GtBox {
            instance_token: ann.instance_token.clone(),
            annotation_token: ann.token.clone(),
            label: DetClass::from_category(&category),
            category,
            center: center.to_array(),
            size_lwh: [ann.size[1] as f32, ann.size[0] as f32, ann.size[2] as f32],
            yaw: yaw as f32,
            velocity,
            num_lidar_pts: ann.num_lidar_pts,
            num_radar_pts: ann.num_radar_pts,
            future,
            global: GlobalBox {
                translation: ann.translation,
                size_wlh: ann.size,
                rotation_wxyz: ann.rotation,
                velocity_xy: velocity_global.map(|v| [v[0], v[1]]),
                attribute,
            },
        })
    }

    fn sample_time_s(&self, ann: &SampleAnnotation) -> Result<f64, AssembleError> {
        Ok(1e-6 * self.db.sample.try_get(&ann.sample_token)?.timestamp as f64)
    }

    /// The devkit's `box_velocity` (global frame, m/s); `None` where it returns NaN.
    pub fn box_velocity(&self, ann: usize) -> Result<Option<[f64; 3]>, AssembleError> {
        let db = self.db;
        let cur = &db.sample_annotation[ann];
        let has_prev = !cur.prev.is_empty();
        let has_next = !cur.next.is_empty();
        if !has_prev && !has_next {
            return Ok(None);
        }
        let first = if has_prev {
            db.sample_annotation.try_get(&cur.prev)?
        } else {
            cur
        };
        let last = if has_next {
            db.sample_annotation.try_get(&cur.next)?
        } else {
            cur
        };
        let time_diff = self.sample_time_s(last)? - self.sample_time_s(first)?;
        let max = if has_prev && has_next {
            2.0 * MAX_TIME_DIFF_S
        } else {
            MAX_TIME_DIFF_S
        };
        if time_diff > max {
            return Ok(None);
        }
        let v = [
            (last.translation[0] - first.translation[0]) / time_diff,
            (last.translation[1] - first.translation[1]) / time_diff,
            (last.translation[2] - first.translation[2]) / time_diff,
        ];
        Ok(if v.iter().all(|x| x.is_finite()) {
            Some(v)
        } else {
            None
        })
    }

    /// SparseDrive's agent future: PredictHelper's annotation walk, agent frame and back.
    fn agent_future(
        &self,
        start: &SampleAnnotation,
        center: DVec3,
        yaw_lidar: f64,
    ) -> Result<Trajectory, AssembleError> {
        let db = self.db;
        let start_time = db.sample.try_get(&start.sample_token)?.timestamp;
        let with_buffer = AGENT_FUTURE_SECONDS + PREDICT_BUFFER_S;
        let max_annotations = (2.0 * AGENT_FUTURE_SECONDS) as usize;
        let mut seq: Vec<[f64; 2]> = Vec::new();
        let mut cur = start;
        let mut elapsed = 0.0;
        while elapsed <= with_buffer && seq.len() < max_annotations {
            if cur.next.is_empty() {
                break;
            }
            cur = db.sample_annotation.try_get(&cur.next)?;
            let t = db.sample.try_get(&cur.sample_token)?.timestamp;
            elapsed = (t - start_time).abs() as f64 / 1e6;
            if elapsed < with_buffer {
                seq.push([cur.translation[0], cur.translation[1]]);
            }
        }
        let mut traj = Trajectory::empty(FUTURE_STEPS);
        if seq.is_empty() {
            return Ok(traj);
        }
        // convert_global_coords_to_local(coords, start.translation, start.rotation)
        let yaw_agent = yaw_of(&DMat3::from_quat(quat_from_wxyz(start.rotation)));
        let to_local = rot2(std::f64::consts::FRAC_PI_2 - yaw_agent);
        // convert_local_coords_to_global(local, box.center, box.orientation)
        let to_lidar = rot2(-(std::f64::consts::FRAC_PI_2 - yaw_lidar));
        let c = DVec2::new(center.x, center.y);
        let t0 = DVec2::new(start.translation[0], start.translation[1]);
        let mut prev = c;
        for (k, p) in seq.iter().take(FUTURE_STEPS).enumerate() {
            let local = mul2(&to_local, DVec2::new(p[0], p[1]) - t0);
            let scene = mul2(&to_lidar, local) + c;
            let d = scene - prev;
            traj.offsets[k] = [d.x as f32, d.y as f32];
            traj.mask[k] = true;
            prev = scene;
        }
        Ok(traj)
    }

    /// SparseDrive's ego future and the two commands.
    fn ego_future(
        &self,
        s: usize,
        global2lidar: &DAffine3,
    ) -> Result<(Trajectory, Command, Command), AssembleError> {
        let db = self.db;
        let mut positions = Vec::with_capacity(FUTURE_STEPS + 1);
        let mut valid = Vec::with_capacity(FUTURE_STEPS + 1);
        let mut cur = s;
        let mut ended = false;
        for _ in 0..=FUTURE_STEPS {
            if ended {
                let held = positions.last().copied().unwrap_or(DVec3::ZERO);
                positions.push(held);
                valid.push(false);
                continue;
            }
            let (l2e, e2g, _) = self.lidar_pose(cur)?;
            positions.push(global2lidar.transform_point3((e2g * l2e).translation));
            valid.push(true);
            let next = &db.sample[cur].next;
            if next.is_empty() {
                ended = true;
            } else {
                cur = db.sample.try_index(next)?;
            }
        }
        let mut traj = Trajectory::empty(FUTURE_STEPS);
        for k in 0..FUTURE_STEPS {
            let d = positions[k + 1] - positions[k];
            traj.offsets[k] = [d.x as f32, d.y as f32];
            traj.mask[k] = valid[k + 1];
        }
        let command = Command::from_lateral(positions[SHORT_HORIZON_STEPS].x);
        let command_6s = Command::from_lateral(positions[FUTURE_STEPS].x);
        Ok((traj, command, command_6s))
    }

    fn finite_difference_status(&self, lidar_sd: usize) -> [f32; 10] {
        let db = self.db;
        let rec = &db.sample_data[lidar_sd];
        let state = |sd: usize| {
            let ep = db.ego_pose_of(sd);
            (
                DVec3::from_array(ep.translation),
                quat_from_wxyz(ep.rotation),
                ep.timestamp as f64 * 1e-6,
            )
        };
        let here = state(lidar_sd);
        let prev = db.sample_data.index_of(&rec.prev).map(state);
        let next = db.sample_data.index_of(&rec.next).map(state);
        let to_ego = here.1.inverse();
        let rate = |a: (DVec3, DQuat, f64), b: (DVec3, DQuat, f64)| -> Option<DVec3> {
            let dt = b.2 - a.2;
            (dt > 0.0).then(|| (b.0 - a.0) / dt)
        };
        let vel = match (prev, next) {
            (Some(p), Some(n)) => rate(p, n),
            (None, Some(n)) => rate(here, n),
            (Some(p), None) => rate(p, here),
            (None, None) => None,
        }
        .unwrap_or(DVec3::ZERO);
        let accel = match (prev, next) {
            (Some(p), Some(n)) => match (rate(p, here), rate(here, n)) {
                (Some(v0), Some(v1)) => (v1 - v0) / ((n.2 - p.2) / 2.0),
                _ => DVec3::ZERO,
            },
            _ => DVec3::ZERO,
        };
        let (a, b) = (prev.unwrap_or(here), next.unwrap_or(here));
        let dt = b.2 - a.2;
        let rotation_rate = if dt > 0.0 {
            let rel = a.1.inverse() * b.1;
            let (axis, angle) = rel.to_axis_angle();
            axis * wrap_pi(angle) / dt
        } else {
            DVec3::ZERO
        };
        let (vel, accel) = (to_ego * vel, to_ego * accel);
        [
            accel.x as f32,
            accel.y as f32,
            accel.z as f32,
            rotation_rate.x as f32,
            rotation_rate.y as f32,
            rotation_rate.z as f32,
            vel.x as f32,
            vel.y as f32,
            vel.z as f32,
            0.0,
        ]
    }
}

/// `Quaternion.yaw_pitch_roll[0]` of pyquaternion, which SparseDrive's converter stores as the
/// lidar-frame box yaw: `atan2(2(wz − xy), 1 − 2(y² + z²))`. It equals the heading of `R·x`
/// (`quaternion_yaw`) for rotations about z only and differs by O(tilt²) otherwise.
pub fn pyquaternion_yaw(q: DQuat) -> f64 {
    let q = q.normalize();
    (2.0 * (q.w * q.z - q.x * q.y)).patan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z))
}

fn wrap_pi(a: f64) -> f64 {
    if a > std::f64::consts::PI {
        a - std::f64::consts::TAU
    } else {
        a
    }
}

/// The devkit's `make_2d_rotation_matrix` (row-major).
fn rot2(angle: f64) -> [[f64; 2]; 2] {
    [[angle.pcos(), -angle.psin()], [angle.psin(), angle.pcos()]]
}

fn mul2(m: &[[f64; 2]; 2], v: DVec2) -> DVec2 {
    DVec2::new(m[0][0] * v.x + m[0][1] * v.y, m[1][0] * v.x + m[1][1] * v.y)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classes::MapClass;
    use momad_testkit::fixture::{self, ObjSpec, SceneSpec, TreeSpec};
    use std::path::Path;

    fn write(spec: &TreeSpec) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        spec.write(dir.path()).unwrap();
        dir
    }

    fn edit(dir: &Path, table: &str, f: impl FnOnce(&mut Vec<serde_json::Value>)) {
        let p = dir.join("v1.0-mini").join(format!("{table}.json"));
        let mut rows: Vec<serde_json::Value> =
            serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        f(&mut rows);
        std::fs::write(&p, serde_json::to_vec(&rows).unwrap()).unwrap();
    }

    fn assemble_all(dir: &Path, config: AssembleConfig) -> Vec<Sample> {
        let db = Database::load(dir, "v1.0-mini").unwrap();
        SampleAssembler::new(&db, config)
            .unwrap()
            .assemble_all()
            .unwrap()
    }

    /// A global point in the lidar frame of a fixture scene at `t_us`, computed by hand from the
    /// fixture's analytic pose (lidar: −90° yaw, no tilt, at `LIDAR_TRANSLATION`).
    fn hand_lidar(scene: &SceneSpec, t_us: i64, p: [f64; 2]) -> [f64; 2] {
        let (e, _, yaw) = scene.ego(t_us);
        let (dx, dy) = (p[0] - e[0], p[1] - e[1]);
        let (xe, ye) = (
            yaw.pcos() * dx + yaw.psin() * dy,
            -yaw.psin() * dx + yaw.pcos() * dy,
        );
        [
            -(ye - fixture::LIDAR_TRANSLATION[1]),
            xe - fixture::LIDAR_TRANSLATION[0],
        ]
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn pyquaternion_yaw_matches_pyquaternion() {
        // Quaternion(axis=z, 0.7) * Quaternion(axis=x, 0.2) * Quaternion(axis=y, -0.1) in pyquaternion:
        // yaw_pitch_roll[0] = 0.684387567899533, quaternion_yaw = 0.6800692173360859.
        let q = quat_from_wxyz([
            0.9352225756077079,
            0.11071571607115017,
            -0.01252464027206026,
            0.3360712687430944,
        ]);
        assert!(close(pyquaternion_yaw(q), 0.684387567899533, 1e-12));
        assert!(close(
            yaw_of(&DMat3::from_quat(q)),
            0.6800692173360859,
            1e-12
        ));
        assert!(close(
            pyquaternion_yaw(quat_from_wxyz(fixture::q_yaw(-2.5))),
            -2.5,
            1e-12
        ));
    }

    #[test]
    fn straight_ego_future_offsets_masks_and_command() {
        let scene = SceneSpec::new("scene-0001", "boston-seaport", 5, 5.0, 0.0);
        let dir = write(&TreeSpec::one_scene(scene));
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        assert_eq!(samples.len(), 5);
        for (k, s) in samples.iter().enumerate() {
            assert_eq!(s.frame_index, k);
            assert_eq!(s.scene_len, 5);
            let remaining = 4 - k;
            for step in 0..FUTURE_STEPS {
                let valid = step < remaining;
                assert_eq!(s.ego_future.mask[step], valid, "sample {k} step {step}");
                let expect = if valid { [0.0, 2.5] } else { [0.0, 0.0] };
                let got = s.ego_future.offsets[step];
                assert!(
                    close(got[0] as f64, expect[0], 1e-5) && close(got[1] as f64, expect[1], 1e-5),
                    "{got:?}"
                );
            }
            assert_eq!(s.command, Command::Straight);
            assert_eq!(s.command_6s, Command::Straight);
        }
    }

    #[test]
    fn turning_ego_future_matches_hand_transform_and_gives_left() {
        let scene = SceneSpec::new("scene-0002", "boston-seaport", 14, 5.0, 0.3);
        let dir = write(&TreeSpec::one_scene(scene.clone()));
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        let s = &samples[0];
        let positions = s.ego_future.positions();
        for (step, pos) in positions.iter().enumerate() {
            let t = scene.sample_time(step + 1);
            let (e, _, yaw) = scene.ego(t);
            // future lidar origin in the global frame
            let g = [
                e[0] + yaw.pcos() * fixture::LIDAR_TRANSLATION[0],
                e[1] + yaw.psin() * fixture::LIDAR_TRANSLATION[0],
            ];
            let want = hand_lidar(&scene, scene.t0_us, g);
            assert!(
                close(pos[0] as f64, want[0], 1e-4) && close(pos[1] as f64, want[1], 1e-4),
                "step {step}: {pos:?} vs {want:?}"
            );
        }
        assert!(s.ego_future.mask.iter().all(|m| *m));
        // turning left: lidar x (right) goes negative beyond 2 m within 3 s
        assert!(positions[5][0] < -2.0, "{:?}", positions[5]);
        assert_eq!(s.command, Command::Left);
        assert_eq!(s.command_6s, Command::Left);
        // near the scene end the 3 s command uses the held (last valid) position
        let last_but_one = &samples[12];
        assert_eq!(last_but_one.ego_future.valid_prefix(), 1);
        let x = last_but_one.ego_future.positions()[5][0] as f64;
        assert_eq!(last_but_one.command, Command::from_lateral(x));
    }

    #[test]
    fn boxes_are_filtered_by_points_and_keep_all_categories() {
        let dir = write(&TreeSpec::two_scenes());
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        let s1 = samples
            .iter()
            .find(|s| s.token == "scene-0061-sample-1")
            .unwrap();
        let names: Vec<&str> = s1.boxes.iter().map(|b| b.instance_token.as_str()).collect();
        // the barrier has no points; debris (not a detection class) is kept with label None
        assert_eq!(
            names,
            [
                "inst-scene-0061-lead_car",
                "inst-scene-0061-parked_car",
                "inst-scene-0061-ped",
                "inst-scene-0061-debris"
            ]
        );
        let debris = &s1.boxes[3];
        assert_eq!(debris.label, None);
        assert_eq!(debris.category, "movable_object.debris");
        assert_eq!(s1.boxes[0].label, Some(DetClass::Car));
        assert_eq!(s1.detection_boxes().count(), 3);
        // radar points alone are enough
        let s2 = samples
            .iter()
            .find(|s| s.token == "scene-0103-sample-0")
            .unwrap();
        let bike = s2
            .boxes
            .iter()
            .find(|b| b.instance_token.ends_with("bike"))
            .unwrap();
        assert_eq!((bike.num_lidar_pts, bike.num_radar_pts), (0, 2));
        assert_eq!(bike.global.attribute.as_deref(), Some("cycle.with_rider"));
        assert_eq!(bike.label, Some(DetClass::Bicycle));
    }

    #[test]
    fn box_pose_velocity_and_future_in_the_lidar_frame() {
        let spec = TreeSpec {
            lidar_tilt: (0.0, 0.0),
            ..TreeSpec::two_scenes()
        };
        let scene = spec.scenes[0].clone();
        let dir = write(&spec);
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        for k in 0..5 {
            let s = samples
                .iter()
                .find(|s| s.token == format!("scene-0061-sample-{k}"))
                .unwrap();
            let lead = &s.boxes[0];
            let o = &scene.objects[0];
            let (c, _) = scene.object_state(o, scene.sample_time(k));
            let want = hand_lidar(&scene, scene.sample_time(k), [c[0], c[1]]);
            assert!(close(lead.center[0], want[0], 1e-9) && close(lead.center[1], want[1], 1e-9));
            assert!(close(
                lead.center[2],
                o.wlh[2] / 2.0 - fixture::LIDAR_TRANSLATION[2],
                1e-9
            ));
            assert_eq!(lead.size_lwh, [4.6, 1.9, 1.6]);
            // same heading as the ego: lidar yaw = +90°
            assert!(
                close(lead.yaw as f64, std::f64::consts::FRAC_PI_2, 1e-6),
                "{}",
                lead.yaw
            );
            // 5.5 m/s straight ahead = lidar +y (one-sided at the ends, centred inside)
            let v = lead.velocity.unwrap();
            assert!(
                close(v[0] as f64, 0.0, 1e-5) && close(v[1] as f64, 5.5, 1e-5),
                "{v:?}"
            );
            let gv = lead.global.velocity_xy.unwrap();
            assert!(
                close(gv[0], 5.5 * scene.yaw0.pcos(), 1e-9)
                    && close(gv[1], 5.5 * scene.yaw0.psin(), 1e-9)
            );
            // future: 2.75 m forward per step until the scene ends
            assert_eq!(lead.future.valid_prefix(), 4 - k);
            for step in 0..4 - k {
                let off = lead.future.offsets[step];
                assert!(
                    close(off[0] as f64, 0.0, 1e-5) && close(off[1] as f64, 2.75, 1e-5),
                    "{off:?}"
                );
            }
            // the pedestrian crosses to the left (lidar −x) at 1.2 m/s
            let ped = s
                .boxes
                .iter()
                .find(|b| b.instance_token.ends_with("-ped"))
                .unwrap();
            if k < 4 {
                let off = ped.future.offsets[0];
                assert!(
                    close(off[0] as f64, -0.6, 1e-5) && close(off[1] as f64, 0.0, 1e-5),
                    "{off:?}"
                );
            }
            let parked = &s.boxes[1];
            assert_eq!(parked.velocity, Some([0.0, 0.0]));
        }
        // a single annotation has no velocity and no future
        let s2 = samples
            .iter()
            .find(|s| s.token == "scene-0103-sample-0")
            .unwrap();
        let ped2 = s2
            .boxes
            .iter()
            .find(|b| b.instance_token.ends_with("ped2"))
            .unwrap();
        assert_eq!(ped2.velocity, None);
        assert_eq!(ped2.global.velocity_xy, None);
        assert_eq!(ped2.future.valid_prefix(), 0);
    }

    #[test]
    fn velocity_follows_the_max_time_diff_rule() {
        let mut scene = SceneSpec::new("scene-0003", "boston-seaport", 8, 0.0, 0.0);
        scene.objects = vec![ObjSpec::new("car", "vehicle.car", [10.0, 0.0], 0.0, 2.0)];
        let dir = write(&TreeSpec::one_scene(scene));
        // Chain 0 → 4 (2 s) for the first annotation, and 3 ← 4 → 7 (2 s, centred 2.5 s) around 4.
        let ann = |k: usize| format!("ann-scene-0003-car-{k}");
        edit(dir.path(), "sample_annotation", |rows| {
            for r in rows.iter_mut() {
                let t = r["token"].as_str().unwrap().to_owned();
                if t == ann(0) {
                    r["next"] = ann(4).into();
                }
                if t == ann(4) {
                    r["prev"] = ann(3).into();
                    r["next"] = ann(7).into();
                }
            }
        });
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let asm = SampleAssembler::new(&db, AssembleConfig::default()).unwrap();
        let idx = |k: usize| db.sample_annotation.index_of(&ann(k)).unwrap();
        assert_eq!(
            asm.box_velocity(idx(0)).unwrap(),
            None,
            "one-sided over 2 s > 1.5 s"
        );
        let v = asm.box_velocity(idx(4)).unwrap().unwrap();
        let yaw = 0.3f64;
        assert!(
            close(v[0], 2.0 * yaw.pcos(), 1e-9) && close(v[1], 2.0 * yaw.psin(), 1e-9),
            "centred over 2.5 s ≤ 3 s: {v:?}"
        );
    }

    #[test]
    fn lidar2img_projects_like_the_camera_model() {
        let spec = TreeSpec {
            lidar_tilt: (0.0, 0.0),
            ..TreeSpec::two_scenes()
        };
        let scene = spec.scenes[0].clone();
        let dir = write(&spec);
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let asm = SampleAssembler::new(&db, AssembleConfig::default()).unwrap();
        let s = asm.assemble("scene-0061-sample-2").unwrap();
        let cam = &s.cameras[0];
        assert_eq!(cam.channel, "CAM_FRONT");
        let lead = &s.boxes[0];
        let m = cam.lidar2img;
        let p = [
            lead.center[0] as f32,
            lead.center[1] as f32,
            lead.center[2] as f32,
            1.0,
        ];
        let row = |r: usize| (0..4).map(|c| m[r][c] as f64 * p[c] as f64).sum::<f64>();
        let (u, v, w) = (row(0) / row(2), row(1) / row(2), row(2));
        // by hand: the car in the ego frame at the camera's own time, then the optical frame
        let t_cam = scene.sample_time(2) + 12_500;
        let (c, _) = scene.object_state(&scene.objects[0], scene.sample_time(2));
        let (e, _, yaw) = scene.ego(t_cam);
        let (dx, dy) = (c[0] - e[0], c[1] - e[1]);
        let (xe, ye, ze) = (
            yaw.pcos() * dx + yaw.psin() * dy,
            -yaw.psin() * dx + yaw.pcos() * dy,
            c[2],
        );
        let [tx, ty, tz] = fixture::CAMERAS[0].2;
        let (xc, yc, zc) = (-(ye - ty), -(ze - tz), xe - tx);
        let (f, cx, cy) = (
            spec.focal,
            spec.image_size.0 as f64 / 2.0,
            spec.image_size.1 as f64 / 2.0,
        );
        assert!(close(w, zc, 1e-3), "depth {w} vs {zc}");
        assert!(
            close(u, f * xc / zc + cx, 1e-3) && close(v, f * yc / zc + cy, 1e-3),
            "({u}, {v})"
        );
        assert_eq!(s.cameras.len(), 6);
        assert_eq!(
            s.cameras
                .iter()
                .map(|c| c.channel.as_str())
                .collect::<Vec<_>>(),
            CAMERAS
        );
        assert_eq!((cam.width, cam.height), spec.image_size);
    }

    #[test]
    fn ego_status_from_can_bus_or_fallbacks() {
        let mut scene = SceneSpec::new("scene-0004", "boston-seaport", 5, 5.0, 0.3);
        scene.can_bus = true;
        let dir = write(&TreeSpec::one_scene(scene.clone()));
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        for (k, s) in samples.iter().enumerate() {
            let e = s.ego_status;
            assert_eq!(&e[..9], &[0.0, 1.5, 9.81, 0.0, 0.0, 0.3, 5.0, 0.0, 0.0]);
            assert!(
                close(e[9] as f64, 3.0 + k as f64 * 0.5e6 * 1e-9, 1e-6),
                "{}",
                e[9]
            );
        }
        std::fs::remove_dir_all(dir.path().join("can_bus")).unwrap();
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        let mid = samples[2].ego_status;
        assert!(
            close(mid[6] as f64, 5.0, 0.05) && close(mid[7] as f64, 0.0, 0.05),
            "{mid:?}"
        );
        assert!(close(mid[5] as f64, 0.3, 1e-6), "yaw rate {mid:?}");
        assert!(
            close(mid[1] as f64, 1.5, 0.05),
            "centripetal accel v·ω {mid:?}"
        );
        assert_eq!(mid[9], 0.0);
        let zeros = assemble_all(
            dir.path(),
            AssembleConfig {
                ego_status_fallback: EgoStatusFallback::Zeros,
                ..AssembleConfig::default()
            },
        );
        assert!(zeros.iter().all(|s| s.ego_status == [0.0; 10]));
    }

    #[test]
    fn map_vectors_and_their_errors() {
        let dir = write(&TreeSpec::two_scenes());
        let samples = assemble_all(dir.path(), AssembleConfig::default());
        let s0 = &samples[0];
        let count = |c: MapClass| s0.map.iter().filter(|e| e.class == c).count();
        assert_eq!(
            (
                count(MapClass::PedCrossing),
                count(MapClass::Divider),
                count(MapClass::Boundary)
            ),
            (1, 2, 2)
        );
        let off = assemble_all(
            dir.path(),
            AssembleConfig {
                map_vectors: false,
                ..AssembleConfig::default()
            },
        );
        assert!(off.iter().all(|s| s.map.is_empty()));
        std::fs::remove_file(dir.path().join("maps/expansion/boston-seaport.json")).unwrap();
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let err = SampleAssembler::new(&db, AssembleConfig::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("boston-seaport.json"), "{err}");
    }

    #[test]
    fn missing_intrinsic_and_keyframe_are_named() {
        let dir = write(&TreeSpec::one_scene(SceneSpec::new(
            "scene-0005",
            "boston-seaport",
            2,
            1.0,
            0.0,
        )));
        edit(dir.path(), "calibrated_sensor", |rows| {
            rows[1]["camera_intrinsic"] = serde_json::json!([])
        });
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let asm = SampleAssembler::new(&db, AssembleConfig::default()).unwrap();
        let err = asm.assemble("scene-0005-sample-0").unwrap_err().to_string();
        assert!(err.contains("cs-scene-0005-CAM_FRONT_RIGHT"), "{err}");

        let dir = write(&TreeSpec::one_scene(SceneSpec::new(
            "scene-0005",
            "boston-seaport",
            2,
            1.0,
            0.0,
        )));
        edit(dir.path(), "sample_data", |rows| {
            for r in rows
                .iter_mut()
                .filter(|r| r["token"].as_str().unwrap().contains("LIDAR_TOP"))
            {
                r["is_key_frame"] = false.into();
            }
        });
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let asm = SampleAssembler::new(&db, AssembleConfig::default()).unwrap();
        let err = asm.assemble("scene-0005-sample-1").unwrap_err().to_string();
        assert!(
            err.contains("LIDAR_TOP") && err.contains("scene-0005-sample-1"),
            "{err}"
        );
    }

    #[test]
    fn splits_assemble_in_timestamp_order() {
        let dir = write(&TreeSpec::two_scenes());
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let asm = SampleAssembler::new(&db, AssembleConfig::default()).unwrap();
        let all = asm.assemble_split("synth_all").unwrap();
        assert_eq!(all.len(), 10);
        assert!(
            all.windows(2)
                .all(|w| w[0].timestamp_us <= w[1].timestamp_us)
        );
        // official mini_val = scene-0103 (+ scene-0916, absent here and skipped)
        let val = asm.assemble_split("mini_val").unwrap();
        assert_eq!(val.len(), 5);
        assert!(val.iter().all(|s| s.scene_name == "scene-0103"));
        assert!(matches!(
            asm.assemble_split("val"),
            Err(AssembleError::Split(SplitError::WrongVersion { .. }))
        ));
        let one = asm.assemble("scene-0103-sample-3").unwrap();
        assert_eq!(one, val[3]);
        assert_eq!(
            one.lidar_filename,
            db.sample_data[db
                .keyframe(db.sample.index_of(&one.token).unwrap(), LIDAR)
                .unwrap()]
            .filename
        );
    }
}
