//! The loaded nuScenes database: the 13 tables with token → index maps, the fields the devkit
//! derives at load, and each scene's keyframes in chain order.
//!
//! Derived exactly like `NuScenes.__make_reverse_index__` in nuscenes-devkit 1.2.0:
//! - `sample.data[channel]` = the keyframe `sample_data` of that channel (a second keyframe of the
//!   same channel silently replaces the first, as in the devkit; `momad data check` reports it);
//! - `sample.anns` = the sample's annotations in `sample_annotation.json` order;
//! - `sample_data.channel` / `sensor_modality` from `calibrated_sensor → sensor`;
//! - `sample_annotation.category_name` from `instance → category`;
//! - `log → map` from `map.log_tokens` (every log must be covered).
//!
//! Unlike the devkit, every foreign key is resolved at load, so a dangling token fails here with
//! the table, record, field and missing token instead of a `KeyError` deep inside a later call.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use super::tables::{
    Attribute, CalibratedSensor, Category, EgoPose, Instance, Log, Map, Modality, Record, Sample,
    SampleAnnotation, SampleData, Scene, Sensor, TableError, TableName, Tables, Visibility,
};

/// Failure to load or query the database.
#[derive(Debug, thiserror::Error)]
pub enum DatabaseError {
    /// The requested version folder does not exist.
    #[error(
        "{}: version folder {version:?} not found{}",
        root.display(),
        if available.is_empty() { String::from(" (no v1.0-* folder there)") } else { format!("; found {}", available.join(", ")) }
    )]
    VersionNotFound {
        /// The dataroot.
        root: PathBuf,
        /// The version asked for.
        version: String,
        /// Version folders that do exist (`v1.0-trainval`, …).
        available: Vec<String>,
    },
    /// A table file could not be read.
    #[error(transparent)]
    Table(#[from] TableError),
    /// Two records of one table share a token.
    #[error("{table}.json: duplicate token {token}")]
    DuplicateToken {
        /// The table.
        table: TableName,
        /// The repeated token.
        token: String,
    },
    /// A record refers to a token that does not exist.
    #[error(
        "{table}.json: record {token}: field {field} refers to missing {target} token {missing:?}"
    )]
    Dangling {
        /// The table of the referring record.
        table: TableName,
        /// The referring record's token.
        token: String,
        /// The foreign-key field.
        field: &'static str,
        /// The table the field points into.
        target: TableName,
        /// The token that is missing.
        missing: String,
    },
    /// A log is not listed in any `map.log_tokens`.
    #[error("map.json: log {log} ({location}) is not listed in any map's log_tokens")]
    LogWithoutMap {
        /// The log token.
        log: String,
        /// Its location.
        location: String,
    },
    /// A scene's sample chain is broken (cycle, wrong scene, or does not end at `last_sample_token`).
    #[error("scene.json: scene {scene} ({name}): sample chain broken at sample {sample}: {reason}")]
    BrokenSceneChain {
        /// The scene token.
        scene: String,
        /// The scene name.
        name: String,
        /// The sample where the chain breaks.
        sample: String,
        /// What is wrong.
        reason: String,
    },
    /// A lookup by token found nothing.
    #[error("{table}.json: no record with token {token:?}")]
    UnknownToken {
        /// The table searched.
        table: TableName,
        /// The token.
        token: String,
    },
    /// A lookup by scene name found nothing.
    #[error("scene.json: no scene named {0:?}")]
    UnknownScene(String),
}

/// One table: the records in file order and a token → index map.
#[derive(Debug, Clone)]
pub struct Table<T> {
    rows: Vec<T>,
    index: HashMap<String, usize>,
}

impl<T: Record> Table<T> {
    fn new(rows: Vec<T>) -> Result<Self, DatabaseError> {
        let mut index = HashMap::with_capacity(rows.len());
        for (i, r) in rows.iter().enumerate() {
            if index.insert(r.token().to_owned(), i).is_some() {
                return Err(DatabaseError::DuplicateToken {
                    table: T::TABLE,
                    token: r.token().to_owned(),
                });
            }
        }
        Ok(Self { rows, index })
    }

    /// The records in file order.
    pub fn rows(&self) -> &[T] {
        &self.rows
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the table is empty.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Index of the record with `token`.
    pub fn index_of(&self, token: &str) -> Option<usize> {
        self.index.get(token).copied()
    }

    /// The record with `token`.
    pub fn get(&self, token: &str) -> Option<&T> {
        self.index_of(token).map(|i| &self.rows[i])
    }

    /// The record with `token`, or an error naming the table and token.
    pub fn try_get(&self, token: &str) -> Result<&T, DatabaseError> {
        self.get(token).ok_or_else(|| DatabaseError::UnknownToken {
            table: T::TABLE,
            token: token.to_owned(),
        })
    }

    /// Index of the record with `token`, or an error naming the table and token.
    pub fn try_index(&self, token: &str) -> Result<usize, DatabaseError> {
        self.index_of(token)
            .ok_or_else(|| DatabaseError::UnknownToken {
                table: T::TABLE,
                token: token.to_owned(),
            })
    }

    /// Resolves a foreign key of record `from` (of table `table`, field `field`).
    fn resolve(
        &self,
        table: TableName,
        from: &str,
        field: &'static str,
        token: &str,
    ) -> Result<usize, DatabaseError> {
        self.index_of(token).ok_or_else(|| DatabaseError::Dangling {
            table,
            token: from.to_owned(),
            field,
            target: T::TABLE,
            missing: token.to_owned(),
        })
    }

    /// Like [`Table::resolve`] but `""` (no link) resolves to `None`.
    fn resolve_opt(
        &self,
        table: TableName,
        from: &str,
        field: &'static str,
        token: &str,
    ) -> Result<Option<usize>, DatabaseError> {
        if token.is_empty() {
            Ok(None)
        } else {
            self.resolve(table, from, field, token).map(Some)
        }
    }
}

impl<T> std::ops::Index<usize> for Table<T> {
    type Output = T;
    fn index(&self, i: usize) -> &T {
        &self.rows[i]
    }
}

/// Version folders (`v1.0-*`, or any folder holding a `scene.json`) under a dataroot, sorted.
pub fn available_versions(root: &Path) -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .filter_map(|e| e.file_name().to_str().map(str::to_owned))
        .filter(|n| n.starts_with("v1.0") || root.join(n).join("scene.json").is_file())
        .collect();
    out.sort();
    out
}

/// The nuScenes database of one version folder.
#[derive(Debug, Clone)]
pub struct Database {
    root: PathBuf,
    version: String,
    /// `attribute`
    pub attribute: Table<Attribute>,
    /// `calibrated_sensor`
    pub calibrated_sensor: Table<CalibratedSensor>,
    /// `category`
    pub category: Table<Category>,
    /// `ego_pose`
    pub ego_pose: Table<EgoPose>,
    /// `instance`
    pub instance: Table<Instance>,
    /// `log`
    pub log: Table<Log>,
    /// `map`
    pub map: Table<Map>,
    /// `sample`
    pub sample: Table<Sample>,
    /// `sample_annotation`
    pub sample_annotation: Table<SampleAnnotation>,
    /// `sample_data`
    pub sample_data: Table<SampleData>,
    /// `scene`
    pub scene: Table<Scene>,
    /// `sensor`
    pub sensor: Table<Sensor>,
    /// `visibility`
    pub visibility: Table<Visibility>,
    sample_keyframes: Vec<BTreeMap<String, usize>>,
    sample_anns: Vec<Vec<usize>>,
    sample_scene: Vec<usize>,
    sample_frame: Vec<usize>,
    scene_samples: Vec<Vec<usize>>,
    scene_by_name: HashMap<String, usize>,
    scene_log: Vec<usize>,
    sample_data_sensor: Vec<usize>,
    sample_data_ego_pose: Vec<usize>,
    sample_data_calib: Vec<usize>,
    annotation_category: Vec<usize>,
    log_map: Vec<usize>,
}

impl Database {
    /// Loads `<root>/<version>/`: reads the 13 tables, checks every foreign key and builds the
    /// derived fields. `version` is the folder name verbatim (`v1.0-mini`, `v1.0-trainval`,
    /// `v1.0-test`, or a custom one).
    pub fn load(root: impl AsRef<Path>, version: &str) -> Result<Self, DatabaseError> {
        let root = root.as_ref();
        if !root.join(version).is_dir() {
            return Err(DatabaseError::VersionNotFound {
                root: root.to_path_buf(),
                version: version.to_owned(),
                available: available_versions(root),
            });
        }
        let tables = Tables::read(root, version)?;
        Self::from_tables(root, version, tables)
    }

    /// Builds the database from tables already read, resolving every foreign key (the first
    /// broken one is the error).
    pub fn from_tables(root: &Path, version: &str, t: Tables) -> Result<Self, DatabaseError> {
        let attribute = Table::new(t.attribute)?;
        let calibrated_sensor = Table::new(t.calibrated_sensor)?;
        let category = Table::new(t.category)?;
        let ego_pose = Table::new(t.ego_pose)?;
        let instance = Table::new(t.instance)?;
        let log = Table::new(t.log)?;
        let map = Table::new(t.map)?;
        let sample = Table::new(t.sample)?;
        let sample_annotation = Table::new(t.sample_annotation)?;
        let sample_data = Table::new(t.sample_data)?;
        let scene = Table::new(t.scene)?;
        let sensor = Table::new(t.sensor)?;
        let visibility = Table::new(t.visibility)?;

        let sd = SampleDataLinks::resolve(
            &calibrated_sensor,
            &sensor,
            &ego_pose,
            &sample,
            &sample_data,
        )?;
        let anns = AnnotationLinks::resolve(
            &instance,
            &category,
            &sample,
            &sample_annotation,
            &attribute,
            &visibility,
        )?;
        let log_map = log_maps(&log, &map)?;
        let chains = SceneChains::resolve(&scene, &sample, &log)?;
        Ok(Self {
            root: root.to_path_buf(),
            version: version.to_owned(),
            attribute,
            calibrated_sensor,
            category,
            ego_pose,
            instance,
            log,
            map,
            sample,
            sample_annotation,
            sample_data,
            scene,
            sensor,
            visibility,
            sample_keyframes: sd.keyframes,
            sample_anns: anns.sample_anns,
            sample_scene: chains.sample_scene,
            sample_frame: chains.sample_frame,
            scene_samples: chains.scene_samples,
            scene_by_name: chains.scene_by_name,
            scene_log: chains.scene_log,
            sample_data_sensor: sd.sensor,
            sample_data_ego_pose: sd.ego_pose,
            sample_data_calib: sd.calib,
            annotation_category: anns.category,
            log_map,
        })
    }

    /// The dataroot.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The version folder name.
    pub fn version(&self) -> &str {
        &self.version
    }

    /// `sample.data`: channel → keyframe `sample_data` index of sample `sample`.
    pub fn keyframes(&self, sample: usize) -> &BTreeMap<String, usize> {
        &self.sample_keyframes[sample]
    }

    /// The keyframe `sample_data` index of `channel` in sample `sample`.
    pub fn keyframe(&self, sample: usize, channel: &str) -> Option<usize> {
        self.sample_keyframes[sample].get(channel).copied()
    }

    /// `sample.anns`: annotation indices of sample `sample`, in table order.
    pub fn sample_annotations(&self, sample: usize) -> &[usize] {
        &self.sample_anns[sample]
    }

    /// Scene index of sample `sample`.
    pub fn scene_of_sample(&self, sample: usize) -> usize {
        self.sample_scene[sample]
    }

    /// Position of sample `sample` in its scene's chain.
    pub fn frame_index(&self, sample: usize) -> usize {
        self.sample_frame[sample]
    }

    /// The samples of scene `scene` in chain (time) order.
    pub fn scene_samples(&self, scene: usize) -> &[usize] {
        &self.scene_samples[scene]
    }

    /// Index of the scene named `name` (first one when names repeat).
    pub fn scene_index_by_name(&self, name: &str) -> Result<usize, DatabaseError> {
        self.scene_by_name
            .get(name)
            .copied()
            .ok_or_else(|| DatabaseError::UnknownScene(name.to_owned()))
    }

    /// Sensor index of `sample_data` `sd`.
    pub fn sensor_of(&self, sd: usize) -> usize {
        self.sample_data_sensor[sd]
    }

    /// `sample_data.channel`.
    pub fn channel(&self, sd: usize) -> &str {
        &self.sensor[self.sample_data_sensor[sd]].channel
    }

    /// `sample_data.sensor_modality`.
    pub fn modality(&self, sd: usize) -> Modality {
        self.sensor[self.sample_data_sensor[sd]].modality
    }

    /// The ego pose of `sample_data` `sd`.
    pub fn ego_pose_of(&self, sd: usize) -> &EgoPose {
        &self.ego_pose[self.sample_data_ego_pose[sd]]
    }

    /// The calibration of `sample_data` `sd`.
    pub fn calibration_of(&self, sd: usize) -> &CalibratedSensor {
        &self.calibrated_sensor[self.sample_data_calib[sd]]
    }

    /// `sample_annotation.category_name`.
    pub fn category_name(&self, ann: usize) -> &str {
        &self.category[self.annotation_category[ann]].name
    }

    /// The log of scene `scene`.
    pub fn log_of_scene(&self, scene: usize) -> &Log {
        &self.log[self.scene_log[scene]]
    }

    /// Index of the log of scene `scene`.
    pub fn log_index_of_scene(&self, scene: usize) -> usize {
        self.scene_log[scene]
    }

    /// The map record of log `log`.
    pub fn map_of_log(&self, log: usize) -> &Map {
        &self.map[self.log_map[log]]
    }

    /// Absolute path of a file named relative to the dataroot.
    pub fn path(&self, relative: &str) -> PathBuf {
        self.root.join(relative)
    }

    /// The map locations used by the logs, sorted and deduplicated.
    pub fn locations(&self) -> Vec<String> {
        let mut v: Vec<String> = self.log.rows().iter().map(|l| l.location.clone()).collect();
        v.sort();
        v.dedup();
        v
    }
}

/// `sample_data` → calibrated sensor, sensor, ego pose and sample; each sample's keyframes.
struct SampleDataLinks {
    keyframes: Vec<BTreeMap<String, usize>>,
    sensor: Vec<usize>,
    ego_pose: Vec<usize>,
    calib: Vec<usize>,
}

impl SampleDataLinks {
    fn resolve(
        calibrated_sensor: &Table<CalibratedSensor>,
        sensor: &Table<Sensor>,
        ego_pose: &Table<EgoPose>,
        sample: &Table<Sample>,
        sample_data: &Table<SampleData>,
    ) -> Result<Self, DatabaseError> {
        use TableName as N;
        // calibrated_sensor → sensor
        let calib_sensor = calibrated_sensor
            .rows()
            .iter()
            .map(|c| {
                sensor.resolve(
                    N::CalibratedSensor,
                    &c.token,
                    "sensor_token",
                    &c.sensor_token,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        // sample_data → calibrated_sensor, ego_pose, sample (+ prev/next); keyframes into sample.data
        let mut sample_keyframes = vec![BTreeMap::new(); sample.len()];
        let mut sample_data_sensor = Vec::with_capacity(sample_data.len());
        let mut sample_data_ego_pose = Vec::with_capacity(sample_data.len());
        let mut sample_data_calib = Vec::with_capacity(sample_data.len());
        for (i, sd) in sample_data.rows().iter().enumerate() {
            let c = calibrated_sensor.resolve(
                N::SampleData,
                &sd.token,
                "calibrated_sensor_token",
                &sd.calibrated_sensor_token,
            )?;
            let e = ego_pose.resolve(
                N::SampleData,
                &sd.token,
                "ego_pose_token",
                &sd.ego_pose_token,
            )?;
            let s = sample.resolve(N::SampleData, &sd.token, "sample_token", &sd.sample_token)?;
            sample_data.resolve_opt(N::SampleData, &sd.token, "prev", &sd.prev)?;
            sample_data.resolve_opt(N::SampleData, &sd.token, "next", &sd.next)?;
            sample_data_calib.push(c);
            sample_data_ego_pose.push(e);
            sample_data_sensor.push(calib_sensor[c]);
            if sd.is_key_frame {
                sample_keyframes[s].insert(sensor[calib_sensor[c]].channel.clone(), i);
            }
        }
        Ok(Self {
            keyframes: sample_keyframes,
            sensor: sample_data_sensor,
            ego_pose: sample_data_ego_pose,
            calib: sample_data_calib,
        })
    }
}

/// `instance` → category (and its annotation pointers); `sample_annotation` → sample, instance,
/// attributes, visibility.
struct AnnotationLinks {
    /// Annotation indices of each sample, in table order.
    sample_anns: Vec<Vec<usize>>,
    /// Category of each annotation.
    category: Vec<usize>,
}

impl AnnotationLinks {
    fn resolve(
        instance: &Table<Instance>,
        category: &Table<Category>,
        sample: &Table<Sample>,
        sample_annotation: &Table<SampleAnnotation>,
        attribute: &Table<Attribute>,
        visibility: &Table<Visibility>,
    ) -> Result<Self, DatabaseError> {
        use TableName as N;
        // instance → category
        let instance_category = instance
            .rows()
            .iter()
            .map(|r| category.resolve(N::Instance, &r.token, "category_token", &r.category_token))
            .collect::<Result<Vec<_>, _>>()?;
        for r in instance.rows() {
            sample_annotation.resolve_opt(
                N::Instance,
                &r.token,
                "first_annotation_token",
                &r.first_annotation_token,
            )?;
            sample_annotation.resolve_opt(
                N::Instance,
                &r.token,
                "last_annotation_token",
                &r.last_annotation_token,
            )?;
        }
        // sample_annotation → sample, instance, attribute, visibility (+ prev/next)
        let mut sample_anns = vec![Vec::new(); sample.len()];
        let mut annotation_category = Vec::with_capacity(sample_annotation.len());
        for (i, a) in sample_annotation.rows().iter().enumerate() {
            let s = sample.resolve(
                N::SampleAnnotation,
                &a.token,
                "sample_token",
                &a.sample_token,
            )?;
            let inst = instance.resolve(
                N::SampleAnnotation,
                &a.token,
                "instance_token",
                &a.instance_token,
            )?;
            for at in &a.attribute_tokens {
                attribute.resolve(N::SampleAnnotation, &a.token, "attribute_tokens", at)?;
            }
            visibility.resolve_opt(
                N::SampleAnnotation,
                &a.token,
                "visibility_token",
                &a.visibility_token,
            )?;
            sample_annotation.resolve_opt(N::SampleAnnotation, &a.token, "prev", &a.prev)?;
            sample_annotation.resolve_opt(N::SampleAnnotation, &a.token, "next", &a.next)?;
            sample_anns[s].push(i);
            annotation_category.push(instance_category[inst]);
        }
        Ok(Self {
            sample_anns,
            category: annotation_category,
        })
    }
}

/// The map of every log; a log without one is an error.
fn log_maps(log: &Table<Log>, map: &Table<Map>) -> Result<Vec<usize>, DatabaseError> {
    use TableName as N;
    // log → map
    let mut log_map = vec![usize::MAX; log.len()];
    for (mi, m) in map.rows().iter().enumerate() {
        for lt in &m.log_tokens {
            let li = log.resolve(N::Map, &m.token, "log_tokens", lt)?;
            log_map[li] = mi;
        }
    }
    if let Some(li) = log_map.iter().position(|m| *m == usize::MAX) {
        return Err(DatabaseError::LogWithoutMap {
            log: log[li].token.clone(),
            location: log[li].location.clone(),
        });
    }
    Ok(log_map)
}

/// Each scene's log and sample chain, and where every sample sits in it; a sample outside its
/// scene's chain is an error.
struct SceneChains {
    sample_scene: Vec<usize>,
    sample_frame: Vec<usize>,
    scene_samples: Vec<Vec<usize>>,
    scene_by_name: HashMap<String, usize>,
    scene_log: Vec<usize>,
}

impl SceneChains {
    fn resolve(
        scene: &Table<Scene>,
        sample: &Table<Sample>,
        log: &Table<Log>,
    ) -> Result<Self, DatabaseError> {
        use TableName as N;
        // scene → log, and each scene's sample chain
        let mut sample_scene = vec![usize::MAX; sample.len()];
        let mut sample_frame = vec![0; sample.len()];
        let mut scene_samples = Vec::with_capacity(scene.len());
        let mut scene_by_name = HashMap::with_capacity(scene.len());
        let mut scene_log = Vec::with_capacity(scene.len());
        for (si, sc) in scene.rows().iter().enumerate() {
            scene_log.push(log.resolve(N::Scene, &sc.token, "log_token", &sc.log_token)?);
            let chain = walk_scene(sample, sc)?;
            for (k, &s) in chain.iter().enumerate() {
                sample_scene[s] = si;
                sample_frame[s] = k;
            }
            scene_samples.push(chain);
            scene_by_name.entry(sc.name.clone()).or_insert(si);
        }
        for (i, s) in sample.rows().iter().enumerate() {
            let sc = scene.resolve(N::Sample, &s.token, "scene_token", &s.scene_token)?;
            if sample_scene[i] != sc {
                return Err(DatabaseError::BrokenSceneChain {
                    scene: scene[sc].token.clone(),
                    name: scene[sc].name.clone(),
                    sample: s.token.clone(),
                    reason: "sample is not reachable from the scene's first_sample_token".into(),
                });
            }
        }
        Ok(Self {
            sample_scene,
            sample_frame,
            scene_samples,
            scene_by_name,
            scene_log,
        })
    }
}

/// Walks a scene's `first_sample_token → next` chain.
fn walk_scene(sample: &Table<Sample>, sc: &Scene) -> Result<Vec<usize>, DatabaseError> {
    let broken = |at: &str, reason: String| DatabaseError::BrokenSceneChain {
        scene: sc.token.clone(),
        name: sc.name.clone(),
        sample: at.to_owned(),
        reason,
    };
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    let mut cur = sample.resolve(
        TableName::Scene,
        &sc.token,
        "first_sample_token",
        &sc.first_sample_token,
    )?;
    sample.resolve(
        TableName::Scene,
        &sc.token,
        "last_sample_token",
        &sc.last_sample_token,
    )?;
    loop {
        let rec = &sample[cur];
        if !seen.insert(cur) {
            return Err(broken(&rec.token, "the chain loops".into()));
        }
        if rec.scene_token != sc.token {
            return Err(broken(
                &rec.token,
                format!("sample belongs to scene {}", rec.scene_token),
            ));
        }
        out.push(cur);
        if rec.next.is_empty() {
            break;
        }
        let next = sample.resolve(TableName::Sample, &rec.token, "next", &rec.next)?;
        if sample[next].prev != rec.token {
            return Err(broken(
                &sample[next].token,
                format!("prev is {:?}, expected {:?}", sample[next].prev, rec.token),
            ));
        }
        cur = next;
    }
    let last = &sample[*out.last().unwrap_or(&cur)];
    if last.token != sc.last_sample_token {
        return Err(broken(
            &last.token,
            format!(
                "chain ends here, but last_sample_token is {}",
                sc.last_sample_token
            ),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use momad_testkit::fixture::{SceneSpec, TreeSpec};

    fn tree() -> (tempfile::TempDir, TreeSpec) {
        let dir = tempfile::tempdir().unwrap();
        let spec = TreeSpec::two_scenes();
        spec.write(dir.path()).unwrap();
        (dir, spec)
    }

    fn edit(dir: &Path, table: &str, f: impl FnOnce(&mut Vec<serde_json::Value>)) {
        let p = dir.join("v1.0-mini").join(format!("{table}.json"));
        let mut rows: Vec<serde_json::Value> =
            serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        f(&mut rows);
        std::fs::write(&p, serde_json::to_vec(&rows).unwrap()).unwrap();
    }

    #[test]
    fn loads_and_derives_like_the_devkit() {
        let (dir, spec) = tree();
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        assert_eq!(db.scene.len(), 2);
        assert_eq!(db.sample.len(), 10);
        assert_eq!(db.sensor.len(), 7);
        // sample.data: 6 cameras + LIDAR_TOP keyframes, each pointing at a keyframe of its sample
        for s in 0..db.sample.len() {
            let kf = db.keyframes(s);
            assert_eq!(kf.len(), 7);
            for (ch, &sd) in kf {
                assert!(db.sample_data[sd].is_key_frame);
                assert_eq!(db.sample_data[sd].sample_token, db.sample[s].token);
                assert_eq!(db.channel(sd), ch);
            }
            let lidar = db.keyframe(s, "LIDAR_TOP").unwrap();
            assert_eq!(db.modality(lidar), Modality::Lidar);
            assert_eq!(db.sample_data[lidar].timestamp, db.sample[s].timestamp);
        }
        // sample.anns in table order, category names via instance
        let s0 = db.sample.try_index("scene-0061-sample-0").unwrap();
        let cats: Vec<&str> = db
            .sample_annotations(s0)
            .iter()
            .map(|&a| db.category_name(a))
            .collect();
        assert_eq!(
            cats,
            [
                "vehicle.car",
                "vehicle.car",
                "human.pedestrian.adult",
                "movable_object.barrier"
            ]
        );
        let s1 = db.sample.try_index("scene-0061-sample-1").unwrap();
        assert_eq!(
            db.sample_annotations(s1).len(),
            5,
            "debris appears from sample 1"
        );
        // scene chains
        let sc = db.scene_index_by_name("scene-0103").unwrap();
        let chain = db.scene_samples(sc);
        assert_eq!(chain.len(), spec.scenes[1].n_samples);
        for (k, &s) in chain.iter().enumerate() {
            assert_eq!(db.frame_index(s), k);
            assert_eq!(db.scene_of_sample(s), sc);
        }
        assert_eq!(db.log_of_scene(sc).location, "boston-seaport");
        assert_eq!(
            db.map_of_log(db.log_index_of_scene(sc)).token,
            "map-boston-seaport"
        );
        assert_eq!(db.locations(), vec!["boston-seaport", "singapore-onenorth"]);
    }

    #[test]
    fn wrong_version_lists_what_exists() {
        let (dir, _) = tree();
        let err = Database::load(dir.path(), "v1.0-trainval").unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, DatabaseError::VersionNotFound { ref available, .. } if available == &["v1.0-mini"])
        );
        assert!(
            text.contains("v1.0-trainval") && text.contains("found v1.0-mini"),
            "{text}"
        );
    }

    #[test]
    fn missing_table_names_the_file() {
        let (dir, _) = tree();
        std::fs::remove_file(dir.path().join("v1.0-mini/instance.json")).unwrap();
        let err = Database::load(dir.path(), "v1.0-mini")
            .unwrap_err()
            .to_string();
        assert!(err.contains("instance.json"), "{err}");
    }

    #[test]
    fn dangling_token_names_table_record_field_and_token() {
        let (dir, _) = tree();
        edit(dir.path(), "sample_annotation", |rows| {
            rows[3]["instance_token"] = "nope".into()
        });
        let err = Database::load(dir.path(), "v1.0-mini").unwrap_err();
        match &err {
            DatabaseError::Dangling {
                table,
                token,
                field,
                target,
                missing,
            } => {
                assert_eq!(*table, TableName::SampleAnnotation);
                assert_eq!(token, "ann-scene-0061-lead_car-3");
                assert_eq!(*field, "instance_token");
                assert_eq!(*target, TableName::Instance);
                assert_eq!(missing, "nope");
            }
            other => panic!("unexpected {other}"),
        }
    }

    #[test]
    fn uncovered_log_and_duplicate_token_fail() {
        let (dir, _) = tree();
        edit(dir.path(), "map", |rows| {
            rows[0]["log_tokens"] = serde_json::json!([])
        });
        let err = Database::load(dir.path(), "v1.0-mini").unwrap_err();
        assert!(matches!(err, DatabaseError::LogWithoutMap { .. }), "{err}");

        let (dir, _) = tree();
        edit(dir.path(), "attribute", |rows| {
            let r = rows[0].clone();
            rows.push(r)
        });
        let err = Database::load(dir.path(), "v1.0-mini").unwrap_err();
        assert!(
            matches!(
                err,
                DatabaseError::DuplicateToken {
                    table: TableName::Attribute,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn broken_scene_chain_is_reported() {
        let (dir, _) = tree();
        edit(dir.path(), "sample", |rows| {
            rows[2]["prev"] = "scene-0061-sample-0".into()
        });
        let err = Database::load(dir.path(), "v1.0-mini").unwrap_err();
        assert!(
            matches!(err, DatabaseError::BrokenSceneChain { ref sample, .. } if sample == "scene-0061-sample-2"),
            "{err}"
        );
    }

    #[test]
    fn second_keyframe_of_a_channel_replaces_the_first() {
        let dir = tempfile::tempdir().unwrap();
        TreeSpec::one_scene(SceneSpec::new("scene-0001", "boston-seaport", 2, 1.0, 0.0))
            .write(dir.path())
            .unwrap();
        // Mark sample 1's CAM_FRONT keyframe as belonging to sample 0 too: the later row wins.
        edit(dir.path(), "sample_data", |rows| {
            for r in rows.iter_mut() {
                if r["token"]
                    .as_str()
                    .is_some_and(|t| t.contains("CAM_FRONT-") && t.ends_with("160451"))
                {
                    r["sample_token"] = "scene-0001-sample-0".into();
                }
            }
        });
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        let sd = db.keyframe(0, "CAM_FRONT").unwrap();
        assert!(
            db.sample_data[sd].token.ends_with("160451"),
            "{}",
            db.sample_data[sd].token
        );
    }
}
