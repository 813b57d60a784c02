//! Typed records of the 13 nuScenes v1.0 tables and the reader of one table file.
//!
//! Every table is a JSON array of flat objects (`<root>/<version>/<table>.json`). Records are
//! deserialised straight into typed `Vec`s with `serde_json::from_reader` over a `BufReader`, so the
//! 1.3 GB of the real v1.0-trainval tables never exist as a `serde_json::Value` tree. Unknown extra
//! fields are ignored; a missing required field fails with an error naming the file and the record
//! (index and token). Fields that the schema marks optional or that nothing reads (`description`,
//! `category.index`) default.
//!
//! The fields derived by the devkit at load (`sample.data`, `sample.anns`, `sample_data.channel`,
//! `sample_data.sensor_modality`, `sample_annotation.category_name`) are not on disk; they live in
//! [`super::database::Database`].

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The 13 required tables of nuScenes v1.0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TableName {
    /// `attribute.json`
    Attribute,
    /// `calibrated_sensor.json`
    CalibratedSensor,
    /// `category.json`
    Category,
    /// `ego_pose.json`
    EgoPose,
    /// `instance.json`
    Instance,
    /// `log.json`
    Log,
    /// `map.json`
    Map,
    /// `sample.json`
    Sample,
    /// `sample_annotation.json`
    SampleAnnotation,
    /// `sample_data.json`
    SampleData,
    /// `scene.json`
    Scene,
    /// `sensor.json`
    Sensor,
    /// `visibility.json`
    Visibility,
}

impl TableName {
    /// All 13 tables, in the devkit's load order.
    pub const ALL: [TableName; 13] = [
        TableName::Category,
        TableName::Attribute,
        TableName::Visibility,
        TableName::Instance,
        TableName::Sensor,
        TableName::CalibratedSensor,
        TableName::EgoPose,
        TableName::Log,
        TableName::Scene,
        TableName::Sample,
        TableName::SampleData,
        TableName::SampleAnnotation,
        TableName::Map,
    ];

    /// Table name as the devkit spells it (`sample_data`).
    pub fn name(self) -> &'static str {
        match self {
            TableName::Attribute => "attribute",
            TableName::CalibratedSensor => "calibrated_sensor",
            TableName::Category => "category",
            TableName::EgoPose => "ego_pose",
            TableName::Instance => "instance",
            TableName::Log => "log",
            TableName::Map => "map",
            TableName::Sample => "sample",
            TableName::SampleAnnotation => "sample_annotation",
            TableName::SampleData => "sample_data",
            TableName::Scene => "scene",
            TableName::Sensor => "sensor",
            TableName::Visibility => "visibility",
        }
    }

    /// File name inside the version folder (`sample_data.json`).
    pub fn file_name(self) -> String {
        format!("{}.json", self.name())
    }

    /// Path of this table under `<root>/<version>/`.
    pub fn path(self, root: &Path, version: &str) -> PathBuf {
        root.join(version).join(self.file_name())
    }
}

impl std::fmt::Display for TableName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A record of one of the 13 tables.
pub trait Record: DeserializeOwned + Send {
    /// The table the record lives in.
    const TABLE: TableName;
    /// The record's unique token.
    fn token(&self) -> &str;
}

macro_rules! record {
    ($ty:ident, $table:ident) => {
        impl Record for $ty {
            const TABLE: TableName = TableName::$table;
            fn token(&self) -> &str {
                &self.token
            }
        }
    };
}

/// `attribute`: a property of an instance that can change while its category stays the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attribute {
    /// Unique token.
    pub token: String,
    /// Attribute name (`vehicle.moving`, …).
    pub name: String,
    /// Free-text description.
    #[serde(default)]
    pub description: String,
}
record!(Attribute, Attribute);

/// `calibrated_sensor`: a sensor's extrinsics (and intrinsics for cameras) on one vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibratedSensor {
    /// Unique token.
    pub token: String,
    /// The `sensor` this calibration belongs to.
    pub sensor_token: String,
    /// Sensor origin in the ego frame (m).
    pub translation: [f64; 3],
    /// Sensor → ego rotation `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Row-major 3×3 intrinsics for cameras; empty for lidar and radar.
    pub camera_intrinsic: Vec<Vec<f64>>,
}
record!(CalibratedSensor, CalibratedSensor);

impl CalibratedSensor {
    /// The intrinsics as a 3×3 matrix, `None` unless `camera_intrinsic` is exactly 3×3.
    pub fn intrinsic(&self) -> Option<[[f64; 3]; 3]> {
        if self.camera_intrinsic.len() != 3 || self.camera_intrinsic.iter().any(|r| r.len() != 3) {
            return None;
        }
        let mut k = [[0.0; 3]; 3];
        for (r, row) in self.camera_intrinsic.iter().enumerate() {
            k[r].copy_from_slice(row);
        }
        Some(k)
    }
}

/// `category`: an object category (`vehicle.car`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Category {
    /// Unique token.
    pub token: String,
    /// Category name.
    pub name: String,
    /// Free-text description.
    #[serde(default)]
    pub description: String,
    /// lidarseg class index (optional in v1.0; mandatory once lidarseg/panoptic exist).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
}
record!(Category, Category);

/// `ego_pose`: the ego vehicle's pose in the global frame at one timestamp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoPose {
    /// Unique token.
    pub token: String,
    /// Unix time (µs).
    pub timestamp: i64,
    /// Ego → global rotation `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Ego origin in the global frame (m).
    pub translation: [f64; 3],
}
record!(EgoPose, EgoPose);

/// `instance`: one object tracked through a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    /// Unique token.
    pub token: String,
    /// The object's `category`.
    pub category_token: String,
    /// Number of annotations of the instance.
    pub nbr_annotations: u32,
    /// First annotation of the chain.
    pub first_annotation_token: String,
    /// Last annotation of the chain.
    pub last_annotation_token: String,
}
record!(Instance, Instance);

/// `log`: the drive a scene was cut from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Log {
    /// Unique token.
    pub token: String,
    /// Log file name (`n015-2018-07-24-11-22-45+0800`).
    pub logfile: String,
    /// Vehicle name (`n015`).
    pub vehicle: String,
    /// Capture date (`2018-07-24`).
    pub date_captured: String,
    /// Map location (`singapore-onenorth`, …): selects `maps/expansion/<location>.json`.
    pub location: String,
}
record!(Log, Log);

/// `map`: the semantic-prior raster of a location.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Map {
    /// Map category (`semantic_prior`).
    pub category: String,
    /// Unique token (the PNG's hash in the real data).
    pub token: String,
    /// PNG path relative to the dataroot.
    pub filename: String,
    /// Logs that use this map; every log must be listed by some map.
    pub log_tokens: Vec<String>,
}
record!(Map, Map);

/// `sample`: one annotated keyframe (2 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Unique token.
    pub token: String,
    /// Keyframe time (µs), the LIDAR_TOP keyframe's timestamp.
    pub timestamp: i64,
    /// Previous sample of the scene, `""` at the start.
    pub prev: String,
    /// Next sample of the scene, `""` at the end.
    pub next: String,
    /// The scene the sample belongs to.
    pub scene_token: String,
}
record!(Sample, Sample);

/// `sample_annotation`: one 3-D box of an instance at one sample, in the global frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleAnnotation {
    /// Unique token.
    pub token: String,
    /// The sample (keyframe) the box belongs to.
    pub sample_token: String,
    /// The instance the box belongs to.
    pub instance_token: String,
    /// Visibility bin, `""` when unknown.
    pub visibility_token: String,
    /// 0 or 1 attributes (the detection eval rejects more).
    pub attribute_tokens: Vec<String>,
    /// Box centre in the global frame (m).
    pub translation: [f64; 3],
    /// `[w, l, h]` (m).
    pub size: [f64; 3],
    /// Box → global rotation `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Previous annotation of the instance, `""` at the start.
    pub prev: String,
    /// Next annotation of the instance, `""` at the end.
    pub next: String,
    /// Lidar points inside the box in the keyframe sweep.
    pub num_lidar_pts: u32,
    /// Radar points inside the box, summed over the radars.
    pub num_radar_pts: u32,
}
record!(SampleAnnotation, SampleAnnotation);

/// `sample_data`: one sensor reading (keyframe or sweep).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleData {
    /// Unique token.
    pub token: String,
    /// For a keyframe its sample; for a sweep the *next* sample in time.
    pub sample_token: String,
    /// The ego pose at this reading's timestamp.
    pub ego_pose_token: String,
    /// The sensor calibration.
    pub calibrated_sensor_token: String,
    /// Unix time (µs).
    pub timestamp: i64,
    /// `jpg` for cameras, `pcd` for lidar and radar.
    pub fileformat: String,
    /// Whether this reading is the sample's keyframe for its channel.
    pub is_key_frame: bool,
    /// Image height (px) for cameras, 0 otherwise.
    pub height: u32,
    /// Image width (px) for cameras, 0 otherwise.
    pub width: u32,
    /// File path relative to the dataroot.
    pub filename: String,
    /// Previous reading of the same sensor in the scene, `""` at the start.
    pub prev: String,
    /// Next reading of the same sensor in the scene, `""` at the end.
    pub next: String,
}
record!(SampleData, SampleData);

/// `scene`: a 20 s sequence of one log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Unique token.
    pub token: String,
    /// The log the scene was cut from.
    pub log_token: String,
    /// Number of samples (not validated by the devkit).
    pub nbr_samples: u32,
    /// Head of the sample chain.
    pub first_sample_token: String,
    /// Tail of the sample chain.
    pub last_sample_token: String,
    /// Scene name (`scene-0061`); the official splits are lists of these.
    pub name: String,
    /// Free-text description.
    #[serde(default)]
    pub description: String,
}
record!(Scene, Scene);

/// Sensor modality.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    /// A camera.
    Camera,
    /// A lidar.
    Lidar,
    /// A radar.
    Radar,
}

/// `sensor`: one sensor channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    /// Unique token.
    pub token: String,
    /// Channel name (`CAM_FRONT`, `LIDAR_TOP`, …).
    pub channel: String,
    /// Modality.
    pub modality: Modality,
}
record!(Sensor, Sensor);

/// `visibility`: a visibility bin of an annotation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Visibility {
    /// Unique token (`"1"`..`"4"` in the real data).
    pub token: String,
    /// Level (`v0-40`, …).
    pub level: String,
    /// Free-text description.
    #[serde(default)]
    pub description: String,
}
record!(Visibility, Visibility);

/// Failure to read one table file.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The table file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not valid JSON (truncated, syntax error) or not an array.
    #[error("{path}:{line}:{column}: invalid JSON: {message}")]
    Json {
        /// The table file.
        path: PathBuf,
        /// 1-based line of the error (0 when unknown).
        line: usize,
        /// 1-based column of the error (0 when unknown).
        column: usize,
        /// serde's message.
        message: String,
    },
    /// One record does not match the schema (missing required field, wrong type).
    #[error("{path}: record {index}{}: {message}", token.as_ref().map(|t| format!(" (token {t})")).unwrap_or_default())]
    Record {
        /// The table file.
        path: PathBuf,
        /// 0-based position of the record in the array.
        index: usize,
        /// The record's token, when it has a string one.
        token: Option<String>,
        /// serde's message (names the field).
        message: String,
    },
}

impl TableError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            TableError::Io { path, .. }
            | TableError::Json { path, .. }
            | TableError::Record { path, .. } => path,
        }
    }
}

/// Why the typed fast path failed.
enum FastReadError {
    /// Well-formed JSON, but some record does not fit the schema.
    Data(serde_json::Error),
    /// Anything else (I/O, syntax, truncation).
    Other(TableError),
}

fn read_fast<T: Record>(path: &Path) -> Result<Vec<T>, FastReadError> {
    let file = File::open(path).map_err(|source| {
        FastReadError::Other(TableError::Io {
            path: path.to_path_buf(),
            source,
        })
    })?;
    serde_json::from_reader::<_, Vec<T>>(BufReader::with_capacity(1 << 20, file)).map_err(|e| {
        if e.is_io() {
            FastReadError::Other(TableError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::other(e.to_string()),
            })
        } else if e.is_data() {
            FastReadError::Data(e)
        } else {
            FastReadError::Other(json_error(path, &e))
        }
    })
}

/// Reads a whole table file into typed records, failing on the first bad record.
pub fn read_table<T: Record>(path: &Path) -> Result<Vec<T>, TableError> {
    match read_fast(path) {
        Ok(rows) => Ok(rows),
        Err(FastReadError::Other(e)) => Err(e),
        Err(FastReadError::Data(e)) => {
            // The JSON is well formed but some record does not fit the schema: locate it.
            let (_, mut errors) = read_table_lenient::<T>(path)?;
            if errors.is_empty() {
                Err(json_error(path, &e))
            } else {
                Err(errors.swap_remove(0))
            }
        }
    }
}

/// Reads a table file, keeping the records that fit the schema and returning one
/// [`TableError::Record`] per record that does not. Typed fast path first; only a file with bad
/// records is re-read record by record. Fails as a whole only when the file cannot be read or is
/// not a JSON array. Used by the tree checker, which lists every problem.
pub fn read_table_all<T: Record>(path: &Path) -> Result<(Vec<T>, Vec<TableError>), TableError> {
    match read_fast(path) {
        Ok(rows) => Ok((rows, Vec::new())),
        Err(FastReadError::Other(e)) => Err(e),
        Err(FastReadError::Data(_)) => read_table_lenient(path),
    }
}

/// Reads a table file record by record through `serde_json::Value` (slow, for files known to hold
/// bad records): the records that fit and one [`TableError::Record`] per record that does not.
pub fn read_table_lenient<T: Record>(path: &Path) -> Result<(Vec<T>, Vec<TableError>), TableError> {
    let file = File::open(path).map_err(|source| TableError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let values: Vec<serde_json::Value> =
        serde_json::from_reader(BufReader::with_capacity(1 << 20, file))
            .map_err(|e| json_error(path, &e))?;
    let mut rows = Vec::with_capacity(values.len());
    let mut errors = Vec::new();
    for (index, value) in values.into_iter().enumerate() {
        let token = value
            .get("token")
            .and_then(|t| t.as_str())
            .map(str::to_owned);
        match T::deserialize(value) {
            Ok(r) => rows.push(r),
            Err(e) => errors.push(TableError::Record {
                path: path.to_path_buf(),
                index,
                token,
                message: e.to_string(),
            }),
        }
    }
    Ok((rows, errors))
}

fn json_error(path: &Path, e: &serde_json::Error) -> TableError {
    TableError::Json {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: e.to_string(),
    }
}

/// The 13 tables of one version folder, as read from disk (no cross-table checks yet).
#[derive(Debug, Clone, Default)]
pub struct Tables {
    /// `attribute.json`
    pub attribute: Vec<Attribute>,
    /// `calibrated_sensor.json`
    pub calibrated_sensor: Vec<CalibratedSensor>,
    /// `category.json`
    pub category: Vec<Category>,
    /// `ego_pose.json`
    pub ego_pose: Vec<EgoPose>,
    /// `instance.json`
    pub instance: Vec<Instance>,
    /// `log.json`
    pub log: Vec<Log>,
    /// `map.json`
    pub map: Vec<Map>,
    /// `sample.json`
    pub sample: Vec<Sample>,
    /// `sample_annotation.json`
    pub sample_annotation: Vec<SampleAnnotation>,
    /// `sample_data.json`
    pub sample_data: Vec<SampleData>,
    /// `scene.json`
    pub scene: Vec<Scene>,
    /// `sensor.json`
    pub sensor: Vec<Sensor>,
    /// `visibility.json`
    pub visibility: Vec<Visibility>,
}

impl Tables {
    /// Reads the 13 tables of `<root>/<version>/`. The three large tables (`sample_data`,
    /// `ego_pose`, `sample_annotation`) are parsed in parallel with the rest.
    pub fn read(root: &Path, version: &str) -> Result<Tables, TableError> {
        let p = |t: TableName| t.path(root, version);
        let ((sample_data, ego_pose), (sample_annotation, small)) = rayon::join(
            || {
                rayon::join(
                    || read_table(&p(TableName::SampleData)),
                    || read_table(&p(TableName::EgoPose)),
                )
            },
            || {
                rayon::join(
                    || read_table(&p(TableName::SampleAnnotation)),
                    || -> Result<Tables, TableError> {
                        Ok(Tables {
                            attribute: read_table(&p(TableName::Attribute))?,
                            calibrated_sensor: read_table(&p(TableName::CalibratedSensor))?,
                            category: read_table(&p(TableName::Category))?,
                            instance: read_table(&p(TableName::Instance))?,
                            log: read_table(&p(TableName::Log))?,
                            map: read_table(&p(TableName::Map))?,
                            sample: read_table(&p(TableName::Sample))?,
                            scene: read_table(&p(TableName::Scene))?,
                            sensor: read_table(&p(TableName::Sensor))?,
                            visibility: read_table(&p(TableName::Visibility))?,
                            ..Tables::default()
                        })
                    },
                )
            },
        );
        // Report the small tables first: a missing small table usually means a wrong folder.
        let small = small?;
        Ok(Tables {
            sample_data: sample_data?,
            ego_pose: ego_pose?,
            sample_annotation: sample_annotation?,
            ..small
        })
    }

    /// The 13 tables as the files of a version folder, in [`TableName`] order: JSON arrays with
    /// the devkit's field names and nuScenes' field order, one-space indentation, a final
    /// newline (the layout of the real v1.0 tables).
    ///
    /// # Errors
    /// The table whose records did not encode (serde's error; not expected for these types).
    pub fn to_json(&self) -> Result<Vec<(TableName, Vec<u8>)>, (TableName, serde_json::Error)> {
        fn enc<T: Serialize>(
            name: TableName,
            rows: &[T],
        ) -> Result<(TableName, Vec<u8>), (TableName, serde_json::Error)> {
            let mut out = Vec::new();
            let fmt = serde_json::ser::PrettyFormatter::with_indent(b" ");
            let mut ser = serde_json::Serializer::with_formatter(&mut out, fmt);
            rows.serialize(&mut ser).map_err(|e| (name, e))?;
            out.push(b'\n');
            Ok((name, out))
        }
        Ok(vec![
            enc(TableName::Attribute, &self.attribute)?,
            enc(TableName::CalibratedSensor, &self.calibrated_sensor)?,
            enc(TableName::Category, &self.category)?,
            enc(TableName::EgoPose, &self.ego_pose)?,
            enc(TableName::Instance, &self.instance)?,
            enc(TableName::Log, &self.log)?,
            enc(TableName::Map, &self.map)?,
            enc(TableName::Sample, &self.sample)?,
            enc(TableName::SampleAnnotation, &self.sample_annotation)?,
            enc(TableName::SampleData, &self.sample_data)?,
            enc(TableName::Scene, &self.scene)?,
            enc(TableName::Sensor, &self.sensor)?,
            enc(TableName::Visibility, &self.visibility)?,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn ignores_unknown_fields_and_defaults_optional_ones() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "category.json",
            r#"[{"token":"c1","name":"vehicle.car","extra":[1,2]},{"token":"c2","name":"animal","description":"d","index":1}]"#,
        );
        let rows: Vec<Category> = read_table(&p).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].description, "");
        assert_eq!(rows[0].index, None);
        assert_eq!(rows[1].index, Some(1));
    }

    #[test]
    fn missing_field_names_file_index_token_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "ego_pose.json",
            r#"[{"token":"e0","translation":[0,0,0],"rotation":[1,0,0,0],"timestamp":5},
                {"token":"e1","translation":[0,0,0],"timestamp":6}]"#,
        );
        let err = read_table::<EgoPose>(&p).unwrap_err();
        match &err {
            TableError::Record {
                index,
                token,
                message,
                ..
            } => {
                assert_eq!(*index, 1);
                assert_eq!(token.as_deref(), Some("e1"));
                assert!(message.contains("rotation"), "{message}");
            }
            other => panic!("unexpected {other:?}"),
        }
        let text = err.to_string();
        assert!(
            text.contains("ego_pose.json") && text.contains("e1") && text.contains("rotation"),
            "{text}"
        );
    }

    #[test]
    fn truncated_json_names_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "sensor.json",
            "[\n{\"token\":\"s\",\"channel\":\"CAM_FRONT\",\n\"modality\":\"cam",
        );
        let err = read_table::<Sensor>(&p).unwrap_err();
        match err {
            TableError::Json { line, column, .. } => {
                assert_eq!(line, 3);
                assert!(column > 0);
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn unknown_modality_is_a_record_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "sensor.json",
            r#"[{"token":"s","channel":"X","modality":"sonar"}]"#,
        );
        let (rows, errors) = read_table_lenient::<Sensor>(&p).unwrap();
        assert!(rows.is_empty());
        assert_eq!(errors.len(), 1);
        assert!(errors[0].to_string().contains("sonar"));
    }

    #[test]
    fn read_table_all_lists_every_bad_record() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "visibility.json",
            r#"[{"token":"1","level":"v0-40"},{"token":"2"},{"token":"3","level":"v60-80"},{"level":"x"}]"#,
        );
        let (rows, errors) = read_table_all::<Visibility>(&p).unwrap();
        assert_eq!(
            rows.iter().map(|r| r.token.as_str()).collect::<Vec<_>>(),
            ["1", "3"]
        );
        let bad: Vec<(usize, Option<&str>)> = errors
            .iter()
            .map(|e| match e {
                TableError::Record { index, token, .. } => (*index, token.as_deref()),
                other => panic!("unexpected {other:?}"),
            })
            .collect();
        assert_eq!(bad, [(1, Some("2")), (3, None)]);
        let good = write(dir.path(), "ok.json", r#"[{"token":"1","level":"v0-40"}]"#);
        assert_eq!(read_table_all::<Visibility>(&good).unwrap().1.len(), 0);
    }

    #[test]
    fn to_json_writes_what_read_reads_without_derived_fields() {
        let mut t = Tables::default();
        t.sample.push(Sample {
            token: "a".into(),
            timestamp: 5,
            prev: String::new(),
            next: "b".into(),
            scene_token: "s".into(),
        });
        t.category.push(Category {
            token: "c".into(),
            name: "vehicle.car".into(),
            description: String::new(),
            index: None,
        });
        let files = t.to_json().unwrap();
        assert_eq!(files.len(), 13);
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("v")).unwrap();
        for (name, bytes) in &files {
            std::fs::write(name.path(dir.path(), "v"), bytes).unwrap();
        }
        let back = Tables::read(dir.path(), "v").unwrap();
        assert_eq!(back.sample, t.sample);
        assert_eq!(back.category, t.category);
        let sample = &files
            .iter()
            .find(|(n, _)| *n == TableName::Sample)
            .unwrap()
            .1;
        let v: serde_json::Value = serde_json::from_slice(sample).unwrap();
        assert!(v[0].get("data").is_none() && v[0].get("anns").is_none());
        let category = &files
            .iter()
            .find(|(n, _)| *n == TableName::Category)
            .unwrap()
            .1;
        assert!(!String::from_utf8_lossy(category).contains("index"));
    }

    #[test]
    fn intrinsic_requires_three_by_three() {
        let mut cs = CalibratedSensor {
            token: "c".into(),
            sensor_token: "s".into(),
            translation: [0.0; 3],
            rotation: [1.0, 0.0, 0.0, 0.0],
            camera_intrinsic: vec![],
        };
        assert_eq!(cs.intrinsic(), None);
        cs.camera_intrinsic = vec![
            vec![1.0, 0.0, 2.0],
            vec![0.0, 1.0, 3.0],
            vec![0.0, 0.0, 1.0],
        ];
        assert_eq!(cs.intrinsic().unwrap()[0][2], 2.0);
    }
}
