//! Tree validation for `momad data check DIR`: lists **every** problem of a nuScenes tree
//! instead of stopping at the first one, each naming the file (relative to the dataroot) and,
//! where there is one, the record token.
//!
//! Checked: the version folder; the 13 tables (missing, invalid JSON with line/column, records not
//! matching the schema, duplicate tokens); every foreign key; `prev`/`next` chains of samples,
//! sample_data and annotations, and each scene's sample chain; one keyframe per channel per
//! sample (and the 6 cameras + LIDAR_TOP present); sensor files (missing, JPEG decodes and matches
//! `width`/`height`, lidar size a multiple of 5 float32); camera intrinsics; unit quaternions; map PNGs, map
//! coverage of every log, the map expansion of every used location; malformed CAN bus files.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::classes::{CAMERAS, LIDAR};
use crate::nuscenes::can_bus::{CanBusError, CanBusScene};
use crate::nuscenes::database::available_versions;
use crate::nuscenes::map_expansion::MapExpansion;
use crate::nuscenes::tables::{self, Modality, Record, TableError, TableName, read_table_all};

/// What is wrong.
#[derive(Debug, Clone, PartialEq)]
pub enum ProblemKind {
    /// The dataroot does not exist.
    MissingRoot,
    /// The version folder asked for does not exist.
    WrongVersion {
        /// The version asked for.
        asked: String,
        /// The version folders that exist.
        available: Vec<String>,
    },
    /// A required table file is missing.
    MissingTable,
    /// A file is not valid JSON (truncated, syntax error).
    InvalidJson {
        /// 1-based line (0 when unknown).
        line: usize,
        /// 1-based column (0 when unknown).
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A record does not match the schema (missing field, wrong type).
    InvalidRecord {
        /// Position in the table.
        index: usize,
        /// serde's message (names the field).
        message: String,
    },
    /// Two records share a token.
    DuplicateToken,
    /// A field refers to a token that does not exist.
    DanglingToken {
        /// The field.
        field: &'static str,
        /// The table it points into.
        target: TableName,
        /// The missing token.
        missing: String,
    },
    /// A `prev`/`next` chain (or a scene's sample chain) is inconsistent.
    BrokenChain {
        /// What is wrong.
        message: String,
    },
    /// More than one keyframe of one channel in one sample (the last one silently wins).
    DuplicateKeyframe {
        /// The channel.
        channel: String,
        /// The keyframe sample_data tokens.
        sample_data: Vec<String>,
    },
    /// A sample has no keyframe of a channel the assembly needs.
    MissingKeyframe {
        /// The channel.
        channel: String,
    },
    /// A sensor file referenced by `sample_data` is missing.
    MissingFile {
        /// The `sample_data` channel.
        channel: String,
    },
    /// A camera file is not a decodable image.
    CorruptImage {
        /// The decoder's message.
        message: String,
    },
    /// The image size differs from `sample_data.width`/`height`.
    ImageSizeMismatch {
        /// `(width, height)` recorded in `sample_data`.
        recorded: (u32, u32),
        /// `(width, height)` of the file.
        actual: (u32, u32),
    },
    /// A lidar `.pcd.bin` whose size is not a multiple of 5 × float32.
    LidarSize {
        /// The file size in bytes.
        bytes: u64,
    },
    /// A camera calibration without a 3×3 `camera_intrinsic`.
    MissingIntrinsic,
    /// A `rotation` that is not a unit quaternion (norm off by more than 1e-3; transforms would be
    /// NaN or scaled).
    BadRotation {
        /// The quaternion's norm.
        norm: f64,
    },
    /// A map record's PNG is missing.
    MissingMapMask {
        /// The PNG path.
        png: String,
    },
    /// A log is not listed in any `map.log_tokens`.
    LogWithoutMap,
    /// The map expansion of a used location is missing.
    MissingMapExpansion,
    /// The map expansion of a used location cannot be read.
    InvalidMapExpansion {
        /// The reader's message.
        message: String,
    },
    /// A CAN bus file of a scene is malformed.
    InvalidCanBus {
        /// The reader's message.
        message: String,
    },
}

/// One problem found in a tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The file, relative to the dataroot (the dataroot itself for [`ProblemKind::MissingRoot`]).
    pub file: PathBuf,
    /// The record token, when the problem is about one record.
    pub token: Option<String>,
    /// What is wrong.
    pub kind: ProblemKind,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let ProblemKind::InvalidJson { line, column, .. } = &self.kind
            && *line > 0
        {
            write!(f, ":{line}:{column}")?;
        }
        if let Some(t) = &self.token {
            write!(f, ": {t}")?;
        }
        write!(f, ": ")?;
        match &self.kind {
            ProblemKind::MissingRoot => write!(f, "dataroot does not exist"),
            ProblemKind::WrongVersion { asked, available } if available.is_empty() => {
                write!(
                    f,
                    "version folder {asked} not found (no v1.0-* folder here)"
                )
            }
            ProblemKind::WrongVersion { asked, available } => {
                write!(
                    f,
                    "version folder {asked} not found; this tree has {}",
                    available.join(", ")
                )
            }
            ProblemKind::MissingTable => write!(f, "required table missing"),
            ProblemKind::InvalidJson { message, .. } => write!(f, "invalid JSON: {message}"),
            ProblemKind::InvalidRecord { index, message } => write!(f, "record {index}: {message}"),
            ProblemKind::DuplicateToken => write!(f, "duplicate token"),
            ProblemKind::DanglingToken {
                field,
                target,
                missing,
            } => {
                write!(
                    f,
                    "field {field} refers to missing {target} token {missing:?}"
                )
            }
            ProblemKind::BrokenChain { message } => write!(f, "broken chain: {message}"),
            ProblemKind::DuplicateKeyframe {
                channel,
                sample_data,
            } => {
                write!(
                    f,
                    "{} {channel} keyframes ({}); only one is allowed",
                    sample_data.len(),
                    sample_data.join(", ")
                )
            }
            ProblemKind::MissingKeyframe { channel } => write!(f, "no {channel} keyframe"),
            ProblemKind::MissingFile { channel } => write!(f, "{channel} file missing"),
            ProblemKind::CorruptImage { message } => write!(f, "image does not decode: {message}"),
            ProblemKind::ImageSizeMismatch { recorded, actual } => {
                write!(
                    f,
                    "sample_data says {}x{} but the image is {}x{}",
                    recorded.0, recorded.1, actual.0, actual.1
                )
            }
            ProblemKind::LidarSize { bytes } => {
                write!(
                    f,
                    "{bytes} bytes is not a whole number of 5-float32 points (20 bytes each)"
                )
            }
            ProblemKind::MissingIntrinsic => {
                write!(f, "camera calibration without a 3x3 camera_intrinsic")
            }
            ProblemKind::BadRotation { norm } => {
                write!(
                    f,
                    "rotation is not a unit [w, x, y, z] quaternion (norm {norm})"
                )
            }
            ProblemKind::MissingMapMask { png } => write!(f, "map mask {png} does not exist"),
            ProblemKind::LogWithoutMap => write!(f, "log is not listed in any map.log_tokens"),
            ProblemKind::MissingMapExpansion => {
                write!(f, "map expansion of a used location is missing")
            }
            ProblemKind::InvalidMapExpansion { message } => {
                write!(f, "map expansion unreadable: {message}")
            }
            ProblemKind::InvalidCanBus { message } => {
                write!(f, "CAN bus file unreadable: {message}")
            }
        }
    }
}

/// What to check beyond the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckOptions {
    /// Check that every sensor file exists (and lidar sizes). Default true.
    pub files: bool,
    /// Fully decode every camera JPEG (slow on the real trainval). Default true.
    pub decode_images: bool,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            files: true,
            decode_images: true,
        }
    }
}

/// Checks `<root>/<version>` with the default options. An empty list means the tree is valid.
pub fn check_tree(root: &Path, version: &str) -> Vec<Problem> {
    check_tree_with(root, version, &CheckOptions::default())
}

/// Checks `<root>/<version>` and lists every problem found, in a deterministic order.
pub fn check_tree_with(root: &Path, version: &str, options: &CheckOptions) -> Vec<Problem> {
    let mut c = Checker {
        root,
        version,
        problems: Vec::new(),
    };
    if !root.is_dir() {
        c.problems.push(Problem {
            file: PathBuf::new(),
            token: None,
            kind: ProblemKind::MissingRoot,
        });
        return c.problems;
    }
    if !root.join(version).is_dir() {
        c.problems.push(Problem {
            file: PathBuf::from(version),
            token: None,
            kind: ProblemKind::WrongVersion {
                asked: version.to_owned(),
                available: available_versions(root),
            },
        });
        return c.problems;
    }
    let t = c.read_all();
    c.check_tables(&t, options);
    c.problems
}

struct Loaded {
    attribute: Vec<tables::Attribute>,
    calibrated_sensor: Vec<tables::CalibratedSensor>,
    category: Vec<tables::Category>,
    ego_pose: Vec<tables::EgoPose>,
    instance: Vec<tables::Instance>,
    log: Vec<tables::Log>,
    map: Vec<tables::Map>,
    sample: Vec<tables::Sample>,
    sample_annotation: Vec<tables::SampleAnnotation>,
    sample_data: Vec<tables::SampleData>,
    scene: Vec<tables::Scene>,
    sensor: Vec<tables::Sensor>,
    visibility: Vec<tables::Visibility>,
}

/// Token → index of one table (first occurrence).
type Index<'a> = HashMap<&'a str, usize>;

/// The token index of every table of a tree.
struct Indexes<'t> {
    attribute: Index<'t>,
    calibrated_sensor: Index<'t>,
    category: Index<'t>,
    ego_pose: Index<'t>,
    instance: Index<'t>,
    log: Index<'t>,
    sample: Index<'t>,
    sample_annotation: Index<'t>,
    sample_data: Index<'t>,
    scene: Index<'t>,
    sensor: Index<'t>,
    visibility: Index<'t>,
}

/// The channel and modality of a sample_data record, through calibrated_sensor → sensor.
fn channel_of<'t>(
    t: &'t Loaded,
    ix: &Indexes<'_>,
    sd: &tables::SampleData,
) -> Option<(&'t str, Modality)> {
    let cs = &t.calibrated_sensor[*ix
        .calibrated_sensor
        .get(sd.calibrated_sensor_token.as_str())?];
    let s = &t.sensor[*ix.sensor.get(cs.sensor_token.as_str())?];
    Some((s.channel.as_str(), s.modality))
}

struct Checker<'a> {
    root: &'a Path,
    version: &'a str,
    problems: Vec<Problem>,
}

impl Checker<'_> {
    fn table_file(&self, t: TableName) -> PathBuf {
        PathBuf::from(self.version).join(t.file_name())
    }

    fn push(&mut self, file: PathBuf, token: Option<&str>, kind: ProblemKind) {
        self.problems.push(Problem {
            file,
            token: token.map(str::to_owned),
            kind,
        });
    }

    fn read<T: Record>(&mut self) -> Vec<T> {
        let rel = self.table_file(T::TABLE);
        let path = self.root.join(&rel);
        if !path.is_file() {
            self.push(rel, None, ProblemKind::MissingTable);
            return Vec::new();
        }
        match read_table_all::<T>(&path) {
            Ok((rows, errors)) => {
                for e in errors {
                    if let TableError::Record {
                        index,
                        token,
                        message,
                        ..
                    } = e
                    {
                        self.push(
                            rel.clone(),
                            token.as_deref(),
                            ProblemKind::InvalidRecord { index, message },
                        );
                    }
                }
                rows
            }
            Err(TableError::Json {
                line,
                column,
                message,
                ..
            }) => {
                self.push(
                    rel,
                    None,
                    ProblemKind::InvalidJson {
                        line,
                        column,
                        message,
                    },
                );
                Vec::new()
            }
            Err(e) => {
                self.push(
                    rel,
                    None,
                    ProblemKind::InvalidJson {
                        line: 0,
                        column: 0,
                        message: e.to_string(),
                    },
                );
                Vec::new()
            }
        }
    }

    fn read_all(&mut self) -> Loaded {
        Loaded {
            category: self.read(),
            attribute: self.read(),
            visibility: self.read(),
            instance: self.read(),
            sensor: self.read(),
            calibrated_sensor: self.read(),
            ego_pose: self.read(),
            log: self.read(),
            scene: self.read(),
            sample: self.read(),
            sample_data: self.read(),
            sample_annotation: self.read(),
            map: self.read(),
        }
    }

    fn index<'r, T: Record>(&mut self, rows: &'r [T]) -> Index<'r> {
        let mut idx = HashMap::with_capacity(rows.len());
        for (i, r) in rows.iter().enumerate() {
            if idx.insert(r.token(), i).is_some() {
                let file = self.table_file(T::TABLE);
                self.push(file, Some(r.token()), ProblemKind::DuplicateToken);
                idx.insert(r.token(), idx[r.token()].min(i));
            }
        }
        idx
    }

    /// Reports `token` (field `field` of record `from` in `table`) when it is not in `target`.
    #[allow(clippy::too_many_arguments)]
    fn fk(
        &mut self,
        table: TableName,
        from: &str,
        field: &'static str,
        token: &str,
        target: TableName,
        idx: &Index,
        optional: bool,
    ) {
        if (optional && token.is_empty()) || idx.contains_key(token) {
            return;
        }
        let file = self.table_file(table);
        self.push(
            file,
            Some(from),
            ProblemKind::DanglingToken {
                field,
                target,
                missing: token.to_owned(),
            },
        );
    }

    /// Checks `prev`/`next` consistency of one table; `same_group` says whether two records may be
    /// neighbours (same channel, same instance, same scene).
    fn chains<T: Record>(
        &mut self,
        rows: &[T],
        idx: &Index,
        links: impl Fn(&T) -> (&str, &str),
        same_group: impl Fn(&T, &T) -> Option<String>,
    ) {
        let table = T::TABLE;
        for r in rows {
            let (prev, next) = links(r);
            if let Some(&n) = idx.get(next) {
                let (np, _) = links(&rows[n]);
                if np != r.token() {
                    let file = self.table_file(table);
                    self.push(
                        file,
                        Some(r.token()),
                        ProblemKind::BrokenChain {
                            message: format!("next {next} has prev {np:?}, not this record"),
                        },
                    );
                }
                if let Some(why) = same_group(r, &rows[n]) {
                    let file = self.table_file(table);
                    self.push(
                        file,
                        Some(r.token()),
                        ProblemKind::BrokenChain {
                            message: format!("next {next} {why}"),
                        },
                    );
                }
            } else if !next.is_empty() {
                self.fk(table, r.token(), "next", next, table, idx, true);
            }
            if let Some(&p) = idx.get(prev) {
                let (_, pn) = links(&rows[p]);
                if pn != r.token() {
                    let file = self.table_file(table);
                    self.push(
                        file,
                        Some(r.token()),
                        ProblemKind::BrokenChain {
                            message: format!("prev {prev} has next {pn:?}, not this record"),
                        },
                    );
                }
            } else if !prev.is_empty() {
                self.fk(table, r.token(), "prev", prev, table, idx, true);
            }
        }
    }

    fn check_tables(&mut self, t: &Loaded, options: &CheckOptions) {
        let ix = self.index_tables(t);
        self.check_foreign_keys(t, &ix);
        self.check_chains(t, &ix);
        self.check_keyframes(t, &ix);
        self.check_rotations(t);
        self.check_intrinsics(t, &ix);
        if options.files {
            self.check_files(t, &ix, options);
        }
        self.check_maps(t);
        self.check_can_bus(t);
    }

    /// The token index of every table (a duplicate token is reported here).
    fn index_tables<'t>(&mut self, t: &'t Loaded) -> Indexes<'t> {
        let attribute = self.index(&t.attribute);
        let calibrated_sensor = self.index(&t.calibrated_sensor);
        let category = self.index(&t.category);
        let ego_pose = self.index(&t.ego_pose);
        let instance = self.index(&t.instance);
        let log = self.index(&t.log);
        self.index(&t.map);
        let sample = self.index(&t.sample);
        let sample_annotation = self.index(&t.sample_annotation);
        let sample_data = self.index(&t.sample_data);
        let scene = self.index(&t.scene);
        let sensor = self.index(&t.sensor);
        let visibility = self.index(&t.visibility);
        Indexes {
            attribute,
            calibrated_sensor,
            category,
            ego_pose,
            instance,
            log,
            sample,
            sample_annotation,
            sample_data,
            scene,
            sensor,
            visibility,
        }
    }

    /// Every foreign key names an existing record (problems in table order).
    fn check_foreign_keys(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        self.check_sensor_instance_scene_keys(t, ix);
        self.check_sample_keys(t, ix);
        self.check_annotation_and_map_keys(t, ix);
    }

    /// `calibrated_sensor`, `instance` and `scene` keys.
    fn check_sensor_instance_scene_keys(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        use TableName as N;
        let Indexes {
            sensor,
            category,
            sample_annotation,
            log,
            sample,
            ..
        } = ix;
        for r in &t.calibrated_sensor {
            self.fk(
                N::CalibratedSensor,
                &r.token,
                "sensor_token",
                &r.sensor_token,
                N::Sensor,
                &sensor,
                false,
            );
        }
        for r in &t.instance {
            self.fk(
                N::Instance,
                &r.token,
                "category_token",
                &r.category_token,
                N::Category,
                &category,
                false,
            );
            self.fk(
                N::Instance,
                &r.token,
                "first_annotation_token",
                &r.first_annotation_token,
                N::SampleAnnotation,
                &sample_annotation,
                true,
            );
            self.fk(
                N::Instance,
                &r.token,
                "last_annotation_token",
                &r.last_annotation_token,
                N::SampleAnnotation,
                &sample_annotation,
                true,
            );
        }
        for r in &t.scene {
            self.fk(
                N::Scene,
                &r.token,
                "log_token",
                &r.log_token,
                N::Log,
                &log,
                false,
            );
            self.fk(
                N::Scene,
                &r.token,
                "first_sample_token",
                &r.first_sample_token,
                N::Sample,
                &sample,
                false,
            );
            self.fk(
                N::Scene,
                &r.token,
                "last_sample_token",
                &r.last_sample_token,
                N::Sample,
                &sample,
                false,
            );
        }
    }

    /// `sample` and `sample_data` keys.
    fn check_sample_keys(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        use TableName as N;
        let Indexes {
            sample,
            scene,
            ego_pose,
            calibrated_sensor,
            ..
        } = ix;
        for r in &t.sample {
            self.fk(
                N::Sample,
                &r.token,
                "scene_token",
                &r.scene_token,
                N::Scene,
                &scene,
                false,
            );
        }
        for r in &t.sample_data {
            self.fk(
                N::SampleData,
                &r.token,
                "sample_token",
                &r.sample_token,
                N::Sample,
                &sample,
                false,
            );
            self.fk(
                N::SampleData,
                &r.token,
                "ego_pose_token",
                &r.ego_pose_token,
                N::EgoPose,
                &ego_pose,
                false,
            );
            self.fk(
                N::SampleData,
                &r.token,
                "calibrated_sensor_token",
                &r.calibrated_sensor_token,
                N::CalibratedSensor,
                &calibrated_sensor,
                false,
            );
        }
    }

    /// `sample_annotation` and `map` keys.
    fn check_annotation_and_map_keys(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        use TableName as N;
        let Indexes {
            sample,
            instance,
            attribute,
            visibility,
            log,
            ..
        } = ix;
        for r in &t.sample_annotation {
            self.fk(
                N::SampleAnnotation,
                &r.token,
                "sample_token",
                &r.sample_token,
                N::Sample,
                &sample,
                false,
            );
            self.fk(
                N::SampleAnnotation,
                &r.token,
                "instance_token",
                &r.instance_token,
                N::Instance,
                &instance,
                false,
            );
            for a in &r.attribute_tokens {
                self.fk(
                    N::SampleAnnotation,
                    &r.token,
                    "attribute_tokens",
                    a,
                    N::Attribute,
                    &attribute,
                    false,
                );
            }
            self.fk(
                N::SampleAnnotation,
                &r.token,
                "visibility_token",
                &r.visibility_token,
                N::Visibility,
                &visibility,
                true,
            );
        }
        for r in &t.map {
            for l in &r.log_tokens {
                self.fk(N::Map, &r.token, "log_tokens", l, N::Log, &log, false);
            }
        }
    }

    /// The prev/next chains of samples, sample_data and annotations, and each scene's samples.
    fn check_chains(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        let channel_of = |sd: &tables::SampleData| channel_of(t, ix, sd);
        let Indexes {
            sample,
            sample_annotation,
            sample_data,
            ..
        } = ix;
        self.chains(
            &t.sample,
            &sample,
            |r| (&r.prev, &r.next),
            |a, b| {
                (a.scene_token != b.scene_token)
                    .then(|| format!("belongs to scene {}", b.scene_token))
            },
        );
        self.chains(
            &t.sample_data,
            &sample_data,
            |r| (&r.prev, &r.next),
            |a, b| {
                let (ca, cb) = (channel_of(a).map(|c| c.0), channel_of(b).map(|c| c.0));
                (ca != cb).then(|| format!("is channel {}", cb.unwrap_or("?")))
            },
        );
        self.chains(
            &t.sample_annotation,
            &sample_annotation,
            |r| (&r.prev, &r.next),
            |a, b| {
                (a.instance_token != b.instance_token)
                    .then(|| format!("belongs to instance {}", b.instance_token))
            },
        );
        for sc in &t.scene {
            self.scene_chain(sc, &t.sample, &sample);
        }
    }

    /// One keyframe per sample and channel.
    fn check_keyframes(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        use TableName as N;
        let channel_of = |sd: &tables::SampleData| channel_of(t, ix, sd);
        let Indexes { sample, .. } = ix;
        let mut keyframes: BTreeMap<(usize, &str), Vec<&str>> = BTreeMap::new();
        for sd in t.sample_data.iter().filter(|sd| sd.is_key_frame) {
            if let (Some(&s), Some((ch, _))) =
                (sample.get(sd.sample_token.as_str()), channel_of(sd))
            {
                keyframes.entry((s, ch)).or_default().push(&sd.token);
            }
        }
        for ((s, ch), sds) in &keyframes {
            if sds.len() > 1 {
                let file = self.table_file(N::SampleData);
                self.push(
                    file,
                    Some(&t.sample[*s].token),
                    ProblemKind::DuplicateKeyframe {
                        channel: (*ch).to_owned(),
                        sample_data: sds.iter().map(|s| (*s).to_owned()).collect(),
                    },
                );
            }
        }
        for (i, s) in t.sample.iter().enumerate() {
            for ch in CAMERAS.iter().copied().chain([LIDAR]) {
                if !keyframes.contains_key(&(i, ch)) {
                    let file = self.table_file(N::SampleData);
                    self.push(
                        file,
                        Some(&s.token),
                        ProblemKind::MissingKeyframe {
                            channel: ch.to_owned(),
                        },
                    );
                }
            }
        }
    }

    /// Rotations are unit quaternions.
    fn check_rotations(&mut self, t: &Loaded) {
        use TableName as N;
        let mut rotation = |table: TableName, token: &str, q: &[f64; 4]| {
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
                let file = self.table_file(table);
                self.push(file, Some(token), ProblemKind::BadRotation { norm });
            }
        };
        for r in &t.calibrated_sensor {
            rotation(N::CalibratedSensor, &r.token, &r.rotation);
        }
        for r in &t.ego_pose {
            rotation(N::EgoPose, &r.token, &r.rotation);
        }
        for r in &t.sample_annotation {
            rotation(N::SampleAnnotation, &r.token, &r.rotation);
        }
    }

    /// Cameras have intrinsics.
    fn check_intrinsics(&mut self, t: &Loaded, ix: &Indexes<'_>) {
        use TableName as N;
        for cs in &t.calibrated_sensor {
            let is_camera = ix
                .sensor
                .get(cs.sensor_token.as_str())
                .is_some_and(|&s| t.sensor[s].modality == Modality::Camera);
            if is_camera && cs.intrinsic().is_none() {
                let file = self.table_file(N::CalibratedSensor);
                self.push(file, Some(&cs.token), ProblemKind::MissingIntrinsic);
            }
        }
    }

    /// Every sample_data file exists (and decodes, with `options.decode_images`), in parallel.
    fn check_files(&mut self, t: &Loaded, ix: &Indexes<'_>, options: &CheckOptions) {
        let jobs: Vec<(&tables::SampleData, Option<(&str, Modality)>)> = t
            .sample_data
            .iter()
            .map(|sd| (sd, channel_of(t, ix, sd)))
            .collect();
        let root = self.root;
        let found: Vec<Vec<Problem>> = jobs
            .par_iter()
            .map(|(sd, ch)| check_file(root, sd, *ch, options.decode_images))
            .collect();
        self.problems.extend(found.into_iter().flatten());
    }

    /// Map masks and expansions exist and parse; every log has a map.
    fn check_maps(&mut self, t: &Loaded) {
        use TableName as N;
        let covered: HashSet<&str> = t
            .map
            .iter()
            .flat_map(|m| m.log_tokens.iter().map(String::as_str))
            .collect();
        for m in &t.map {
            if !self.root.join(&m.filename).is_file() {
                let file = self.table_file(N::Map);
                self.push(
                    file,
                    Some(&m.token),
                    ProblemKind::MissingMapMask {
                        png: m.filename.clone(),
                    },
                );
            }
        }
        let mut locations = std::collections::BTreeSet::new();
        for l in &t.log {
            if !covered.contains(l.token.as_str()) {
                let file = self.table_file(N::Map);
                self.push(file, Some(&l.token), ProblemKind::LogWithoutMap);
            }
            locations.insert(l.location.as_str());
        }
        for loc in locations {
            let path = MapExpansion::path(self.root, loc);
            let rel = path
                .strip_prefix(self.root)
                .map(Path::to_path_buf)
                .unwrap_or_else(|_| path.clone());
            if !path.is_file() {
                self.push(rel, None, ProblemKind::MissingMapExpansion);
            } else if let Err(e) = MapExpansion::read(&path, loc) {
                self.push(
                    rel,
                    None,
                    ProblemKind::InvalidMapExpansion {
                        message: e.to_string(),
                    },
                );
            }
        }
    }

    /// CAN bus files that exist parse.
    fn check_can_bus(&mut self, t: &Loaded) {
        for sc in &t.scene {
            if let Err(e) = CanBusScene::load(self.root, &sc.name) {
                let path = match &e {
                    CanBusError::Io { path, .. } | CanBusError::Json { path, .. } => path.clone(),
                };
                let rel = path
                    .strip_prefix(self.root)
                    .map(Path::to_path_buf)
                    .unwrap_or(path);
                self.push(
                    rel,
                    Some(&sc.token),
                    ProblemKind::InvalidCanBus {
                        message: e.to_string(),
                    },
                );
            }
        }
    }

    fn scene_chain(&mut self, sc: &tables::Scene, samples: &[tables::Sample], idx: &Index) {
        let Some(&first) = idx.get(sc.first_sample_token.as_str()) else {
            return;
        };
        let file = self.table_file(TableName::Scene);
        let mut seen = HashSet::new();
        let mut cur = first;
        loop {
            let r = &samples[cur];
            if !seen.insert(cur) {
                self.push(
                    file,
                    Some(&sc.token),
                    ProblemKind::BrokenChain {
                        message: format!("sample chain loops at {}", r.token),
                    },
                );
                return;
            }
            if r.scene_token != sc.token {
                self.push(
                    file,
                    Some(&sc.token),
                    ProblemKind::BrokenChain {
                        message: format!(
                            "sample {} in the chain belongs to scene {}",
                            r.token, r.scene_token
                        ),
                    },
                );
                return;
            }
            match idx.get(r.next.as_str()) {
                Some(&n) if !r.next.is_empty() => cur = n,
                _ => break,
            }
        }
        let end = &samples[cur].token;
        if *end != sc.last_sample_token {
            self.push(
                file,
                Some(&sc.token),
                ProblemKind::BrokenChain {
                    message: format!(
                        "sample chain ends at {end}, but last_sample_token is {}",
                        sc.last_sample_token
                    ),
                },
            );
        }
    }
}

/// Problems of one sensor file.
fn check_file(
    root: &Path,
    sd: &tables::SampleData,
    channel: Option<(&str, Modality)>,
    decode: bool,
) -> Vec<Problem> {
    let mut out = Vec::new();
    let rel = PathBuf::from(&sd.filename);
    let path = root.join(&sd.filename);
    let ch = channel.map(|c| c.0).unwrap_or("sensor").to_owned();
    let problem = |kind| Problem {
        file: rel.clone(),
        token: Some(sd.token.clone()),
        kind,
    };
    let meta = match std::fs::metadata(&path) {
        Ok(m) if m.is_file() => m,
        _ => {
            out.push(problem(ProblemKind::MissingFile { channel: ch }));
            return out;
        }
    };
    match channel.map(|c| c.1) {
        Some(Modality::Camera) => {
            let decoded = if decode {
                image::ImageReader::open(&path)
                    .and_then(|r| r.with_guessed_format())
                    .map_err(|e| e.to_string())
                    .and_then(|r| r.decode().map_err(|e| e.to_string()))
                    .map(|img| (img.width(), img.height()))
            } else {
                image::image_dimensions(&path).map_err(|e| e.to_string())
            };
            match decoded {
                Err(message) => out.push(problem(ProblemKind::CorruptImage { message })),
                Ok(actual) if actual != (sd.width, sd.height) => {
                    out.push(problem(ProblemKind::ImageSizeMismatch {
                        recorded: (sd.width, sd.height),
                        actual,
                    }))
                }
                Ok(_) => {}
            }
        }
        Some(Modality::Lidar) if sd.filename.ends_with(".pcd.bin") && meta.len() % 20 != 0 => {
            out.push(problem(ProblemKind::LidarSize { bytes: meta.len() }));
        }
        _ => {}
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use momad_testkit::fixture::TreeSpec;

    fn tree() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        TreeSpec::two_scenes().write(dir.path()).unwrap();
        dir
    }

    fn edit(dir: &Path, table: &str, f: impl FnOnce(&mut Vec<serde_json::Value>)) {
        let p = dir.join("v1.0-mini").join(format!("{table}.json"));
        let mut rows: Vec<serde_json::Value> =
            serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        f(&mut rows);
        std::fs::write(&p, serde_json::to_vec_pretty(&rows).unwrap()).unwrap();
    }

    fn rows(dir: &Path, table: &str) -> Vec<serde_json::Value> {
        serde_json::from_slice(
            &std::fs::read(dir.join("v1.0-mini").join(format!("{table}.json"))).unwrap(),
        )
        .unwrap()
    }

    /// The first keyframe CAM_FRONT and LIDAR_TOP sample_data rows.
    fn keyframe(dir: &Path, channel: &str) -> serde_json::Value {
        rows(dir, "sample_data")
            .into_iter()
            .find(|r| {
                r["is_key_frame"] == true
                    && r["filename"]
                        .as_str()
                        .unwrap()
                        .contains(&format!("/{channel}/"))
            })
            .unwrap()
    }

    fn check(dir: &Path) -> Vec<Problem> {
        check_tree(dir, "v1.0-mini")
    }

    #[test]
    fn clean_tree_has_no_problems() {
        let dir = tree();
        let p = check(dir.path());
        assert!(p.is_empty(), "{p:#?}");
    }

    #[test]
    fn wrong_version_and_missing_root() {
        let dir = tree();
        let p = check_tree(dir.path(), "v1.0-trainval");
        assert_eq!(p.len(), 1);
        assert_eq!(
            p[0].kind,
            ProblemKind::WrongVersion {
                asked: "v1.0-trainval".into(),
                available: vec!["v1.0-mini".into()]
            }
        );
        assert!(
            p[0].to_string().contains("this tree has v1.0-mini"),
            "{}",
            p[0]
        );
        let p = check_tree(&dir.path().join("nope"), "v1.0-mini");
        assert_eq!(p[0].kind, ProblemKind::MissingRoot);
    }

    #[test]
    fn missing_table_truncated_json_and_missing_field() {
        let dir = tree();
        std::fs::remove_file(dir.path().join("v1.0-mini/visibility.json")).unwrap();
        let sample = dir.path().join("v1.0-mini/sample.json");
        let text = std::fs::read_to_string(&sample).unwrap();
        std::fs::write(&sample, &text[..text.len() / 2]).unwrap();
        let ego = rows(dir.path(), "ego_pose")[7]["token"]
            .as_str()
            .unwrap()
            .to_owned();
        edit(dir.path(), "ego_pose", |r| {
            r[7].as_object_mut().unwrap().remove("rotation");
        });
        let p = check(dir.path());
        let has = |f: &dyn Fn(&Problem) -> bool| p.iter().any(f);
        assert!(
            has(&|x| x.file == Path::new("v1.0-mini/visibility.json")
                && x.kind == ProblemKind::MissingTable),
            "{p:#?}"
        );
        assert!(
            has(&|x| x.file == Path::new("v1.0-mini/sample.json")
                && matches!(x.kind, ProblemKind::InvalidJson { line, column, .. } if line > 1 && column > 0)),
            "{p:#?}"
        );
        assert!(
            has(&|x| x.file == Path::new("v1.0-mini/ego_pose.json")
                && x.token.as_deref() == Some(ego.as_str())
                && matches!(&x.kind, ProblemKind::InvalidRecord { index: 7, message } if message.contains("rotation"))),
            "{p:#?}"
        );
        // the truncated sample table also makes every sample reference dangle: all of them are listed
        let dangling = p
            .iter()
            .filter(|x| {
                matches!(
                    &x.kind,
                    ProblemKind::DanglingToken {
                        target: TableName::Sample,
                        ..
                    }
                )
            })
            .count();
        assert!(dangling > 10, "{dangling}");
    }

    #[test]
    fn dangling_tokens_are_all_listed_with_table_record_field_and_token() {
        let dir = tree();
        edit(dir.path(), "sample_annotation", |r| {
            r[0]["instance_token"] = "ghost-instance".into()
        });
        edit(dir.path(), "calibrated_sensor", |r| {
            r[2]["sensor_token"] = "ghost-sensor".into()
        });
        let ann = rows(dir.path(), "sample_annotation")[0]["token"]
            .as_str()
            .unwrap()
            .to_owned();
        let cs = rows(dir.path(), "calibrated_sensor")[2]["token"]
            .as_str()
            .unwrap()
            .to_owned();
        let p = check(dir.path());
        assert!(
            p.contains(&Problem {
                file: "v1.0-mini/sample_annotation.json".into(),
                token: Some(ann),
                kind: ProblemKind::DanglingToken {
                    field: "instance_token",
                    target: TableName::Instance,
                    missing: "ghost-instance".into()
                },
            }),
            "{p:#?}"
        );
        assert!(
            p.contains(&Problem {
                file: "v1.0-mini/calibrated_sensor.json".into(),
                token: Some(cs),
                kind: ProblemKind::DanglingToken {
                    field: "sensor_token",
                    target: TableName::Sensor,
                    missing: "ghost-sensor".into()
                },
            }),
            "{p:#?}"
        );
        let text = p
            .iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join("\n");
        assert!(
            text.contains(
                "field instance_token refers to missing instance token \"ghost-instance\""
            ),
            "{text}"
        );
    }

    #[test]
    fn broken_chains_are_reported() {
        let dir = tree();
        edit(dir.path(), "sample", |r| {
            r[2]["prev"] = r[0]["token"].clone()
        });
        edit(dir.path(), "sample_annotation", |r| {
            r[1]["next"] = r[7]["token"].clone()
        });
        let p = check(dir.path());
        let broken: Vec<&Problem> = p
            .iter()
            .filter(|x| matches!(x.kind, ProblemKind::BrokenChain { .. }))
            .collect();
        assert!(
            broken
                .iter()
                .any(|x| x.file == Path::new("v1.0-mini/sample.json")
                    && x.token.as_deref() == Some("scene-0061-sample-2")),
            "{broken:#?}"
        );
        assert!(
            broken.iter().any(|x| x.file == Path::new("v1.0-mini/sample_annotation.json")
                && x.token.as_deref() == Some("ann-scene-0061-lead_car-1")
                && matches!(&x.kind, ProblemKind::BrokenChain { message } if message.contains("belongs to instance"))),
            "{broken:#?}"
        );
    }

    #[test]
    fn sensor_file_problems_name_the_file_and_sample_data() {
        let dir = tree();
        let cam = keyframe(dir.path(), "CAM_FRONT");
        let cam_file = cam["filename"].as_str().unwrap().to_owned();
        std::fs::remove_file(dir.path().join(&cam_file)).unwrap();
        let back = keyframe(dir.path(), "CAM_BACK");
        let back_file = back["filename"].as_str().unwrap().to_owned();
        let bytes = std::fs::read(dir.path().join(&back_file)).unwrap();
        std::fs::write(dir.path().join(&back_file), &bytes[..bytes.len() / 2]).unwrap();
        let left = keyframe(dir.path(), "CAM_FRONT_LEFT");
        std::fs::write(
            dir.path().join(left["filename"].as_str().unwrap()),
            b"not a jpeg at all",
        )
        .unwrap();
        let right = keyframe(dir.path(), "CAM_FRONT_RIGHT");
        let right_token = right["token"].clone();
        edit(dir.path(), "sample_data", |r| {
            for x in r.iter_mut().filter(|x| x["token"] == right_token) {
                x["width"] = 1600.into();
            }
        });
        let lidar = keyframe(dir.path(), "LIDAR_TOP");
        std::fs::write(
            dir.path().join(lidar["filename"].as_str().unwrap()),
            [0u8; 48],
        )
        .unwrap();
        let p = check(dir.path());
        let find = |tok: &serde_json::Value| {
            p.iter()
                .find(|x| x.token.as_deref() == tok.as_str())
                .unwrap_or_else(|| panic!("{tok}: {p:#?}"))
        };
        assert_eq!(find(&cam["token"]).file, Path::new(&cam_file));
        assert_eq!(
            find(&cam["token"]).kind,
            ProblemKind::MissingFile {
                channel: "CAM_FRONT".into()
            }
        );
        assert!(
            matches!(find(&back["token"]).kind, ProblemKind::CorruptImage { .. }),
            "truncated: {:?}",
            find(&back["token"])
        );
        assert!(matches!(
            find(&left["token"]).kind,
            ProblemKind::CorruptImage { .. }
        ));
        assert_eq!(
            find(&right_token).kind,
            ProblemKind::ImageSizeMismatch {
                recorded: (1600, 18),
                actual: (32, 18)
            }
        );
        assert_eq!(
            find(&lidar["token"]).kind,
            ProblemKind::LidarSize { bytes: 48 }
        );
        assert_eq!(p.len(), 5, "{p:#?}");
    }

    #[test]
    fn map_problems() {
        let dir = tree();
        std::fs::remove_file(dir.path().join("maps/map-boston-seaport.png")).unwrap();
        std::fs::remove_file(dir.path().join("maps/expansion/boston-seaport.json")).unwrap();
        let exp = dir.path().join("maps/expansion/singapore-onenorth.json");
        let mut m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&exp).unwrap()).unwrap();
        m.as_object_mut().unwrap().remove("walkway");
        std::fs::write(&exp, serde_json::to_vec(&m).unwrap()).unwrap();
        edit(dir.path(), "map", |r| {
            r[0]["log_tokens"] = serde_json::json!([])
        });
        let p = check(dir.path());
        let kinds: Vec<&ProblemKind> = p.iter().map(|x| &x.kind).collect();
        assert!(
            p.contains(&Problem {
                file: "v1.0-mini/map.json".into(),
                token: Some("map-boston-seaport".into()),
                kind: ProblemKind::MissingMapMask {
                    png: "maps/map-boston-seaport.png".into()
                },
            }),
            "{kinds:#?}"
        );
        assert!(p.contains(&Problem {
            file: "maps/expansion/boston-seaport.json".into(),
            token: None,
            kind: ProblemKind::MissingMapExpansion
        }));
        assert!(
            p.iter().any(|x| x.file == Path::new("maps/expansion/singapore-onenorth.json")
                && matches!(&x.kind, ProblemKind::InvalidMapExpansion { message } if message.contains("walkway"))),
            "{kinds:#?}"
        );
        // map[0] is boston-seaport (sorted by location): its log is no longer covered
        assert!(p.contains(&Problem {
            file: "v1.0-mini/map.json".into(),
            token: Some("log-scene-0103".into()),
            kind: ProblemKind::LogWithoutMap
        }));
        assert_eq!(p.len(), 4, "{kinds:#?}");
    }

    #[test]
    fn duplicate_and_missing_keyframes() {
        let dir = tree();
        // CAM_FRONT: give sample 1's keyframe to sample 0; sample 1 then lacks one.
        edit(dir.path(), "sample_data", |r| {
            for x in r.iter_mut() {
                let f = x["filename"].as_str().unwrap();
                if x["is_key_frame"] == true
                    && f.contains("/CAM_FRONT/")
                    && x["sample_token"] == "scene-0061-sample-1"
                {
                    x["sample_token"] = "scene-0061-sample-0".into();
                }
            }
        });
        let p = check(dir.path());
        assert!(p.iter().any(|x| x.token.as_deref() == Some("scene-0061-sample-0")
            && matches!(&x.kind, ProblemKind::DuplicateKeyframe { channel, sample_data } if channel == "CAM_FRONT" && sample_data.len() == 2)), "{p:#?}");
        assert!(
            p.iter()
                .any(|x| x.token.as_deref() == Some("scene-0061-sample-1")
                    && x.kind
                        == ProblemKind::MissingKeyframe {
                            channel: "CAM_FRONT".into()
                        }),
            "{p:#?}"
        );
    }

    #[test]
    fn malformed_can_bus_missing_intrinsic_and_bad_rotation() {
        let dir = tree();
        std::fs::write(
            dir.path().join("can_bus/scene-0061_pose.json"),
            "[{\"utime\": 1}",
        )
        .unwrap();
        edit(dir.path(), "calibrated_sensor", |r| {
            r[0]["camera_intrinsic"] = serde_json::json!([[1, 0], [0, 1]])
        });
        edit(dir.path(), "ego_pose", |r| {
            r[3]["rotation"] = serde_json::json!([0, 0, 0, 0])
        });
        let ego = rows(dir.path(), "ego_pose")[3]["token"]
            .as_str()
            .unwrap()
            .to_owned();
        let p = check(dir.path());
        assert!(p.contains(&Problem {
            file: "v1.0-mini/ego_pose.json".into(),
            token: Some(ego),
            kind: ProblemKind::BadRotation { norm: 0.0 }
        }));
        assert!(
            p.iter()
                .any(|x| x.file == Path::new("can_bus/scene-0061_pose.json")
                    && matches!(x.kind, ProblemKind::InvalidCanBus { .. })),
            "{p:#?}"
        );
        assert!(p.contains(&Problem {
            file: "v1.0-mini/calibrated_sensor.json".into(),
            token: Some("cs-scene-0061-CAM_FRONT".into()),
            kind: ProblemKind::MissingIntrinsic
        }));
        assert_eq!(p.len(), 3, "{p:#?}");
    }
}
