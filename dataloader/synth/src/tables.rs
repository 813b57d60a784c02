//! The 13 nuScenes v1.0 tables as written by the generator: typed records with the on-disk field
//! names (no derived fields), collected in memory and written as JSON arrays.

use serde::Serialize;

/// `attribute.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Attribute {
    /// Token.
    pub token: String,
    /// Name (`vehicle.moving`, …).
    pub name: String,
    /// Description.
    pub description: String,
}

/// `visibility.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Visibility {
    /// Token (`"1"` … `"4"`).
    pub token: String,
    /// Level (`v0-40`, …).
    pub level: String,
    /// Description.
    pub description: String,
}

/// `category.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Category {
    /// Token.
    pub token: String,
    /// Name.
    pub name: String,
    /// Description.
    pub description: String,
}

/// `sensor.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Sensor {
    /// Token.
    pub token: String,
    /// Channel.
    pub channel: String,
    /// `camera` or `lidar`.
    pub modality: String,
}

/// `calibrated_sensor.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct CalibratedSensor {
    /// Token.
    pub token: String,
    /// Sensor.
    pub sensor_token: String,
    /// Translation in the ego frame (m).
    pub translation: [f64; 3],
    /// Sensor → ego rotation `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// 3×3 intrinsics (`[]` for the lidar).
    pub camera_intrinsic: Vec<[f64; 3]>,
}

/// `ego_pose.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct EgoPose {
    /// Token (the sample_data token).
    pub token: String,
    /// µs.
    pub timestamp: i64,
    /// Ego → global rotation `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Ego origin in the global frame (z = 0).
    pub translation: [f64; 3],
}

/// `log.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Log {
    /// Token.
    pub token: String,
    /// Log file name.
    pub logfile: String,
    /// Vehicle name.
    pub vehicle: String,
    /// Capture date `YYYY-MM-DD`.
    pub date_captured: String,
    /// Location.
    pub location: String,
}

/// `map.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Map {
    /// Category (`semantic_prior`).
    pub category: String,
    /// Token (= the PNG's hash name).
    pub token: String,
    /// Path of the PNG.
    pub filename: String,
    /// Logs recorded on this map.
    pub log_tokens: Vec<String>,
}

/// `scene.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Scene {
    /// Token.
    pub token: String,
    /// Log.
    pub log_token: String,
    /// Number of samples.
    pub nbr_samples: usize,
    /// First sample.
    pub first_sample_token: String,
    /// Last sample.
    pub last_sample_token: String,
    /// `scene-NNNN`.
    pub name: String,
    /// Description.
    pub description: String,
}

/// `sample.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Token.
    pub token: String,
    /// µs (= the LIDAR_TOP keyframe).
    pub timestamp: i64,
    /// Previous sample or `""`.
    pub prev: String,
    /// Next sample or `""`.
    pub next: String,
    /// Scene.
    pub scene_token: String,
}

/// `sample_data.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct SampleData {
    /// Token.
    pub token: String,
    /// Sample (keyframes: their own; sweeps: the next one).
    pub sample_token: String,
    /// Ego pose.
    pub ego_pose_token: String,
    /// Calibrated sensor.
    pub calibrated_sensor_token: String,
    /// µs.
    pub timestamp: i64,
    /// `jpg` or `pcd`.
    pub fileformat: String,
    /// Keyframe flag.
    pub is_key_frame: bool,
    /// Image height (0 for the lidar).
    pub height: u32,
    /// Image width (0 for the lidar).
    pub width: u32,
    /// Path relative to the dataroot.
    pub filename: String,
    /// Previous record of the channel or `""`.
    pub prev: String,
    /// Next record of the channel or `""`.
    pub next: String,
}

/// `sample_annotation.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct SampleAnnotation {
    /// Token.
    pub token: String,
    /// Sample.
    pub sample_token: String,
    /// Instance.
    pub instance_token: String,
    /// Visibility (`"1"` … `"4"`).
    pub visibility_token: String,
    /// 0 or 1 attribute tokens.
    pub attribute_tokens: Vec<String>,
    /// Box centre (global, m).
    pub translation: [f64; 3],
    /// `[w, l, h]` (m).
    pub size: [f64; 3],
    /// Box → global `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Previous annotation of the instance or `""`.
    pub prev: String,
    /// Next annotation of the instance or `""`.
    pub next: String,
    /// Lidar points inside the box.
    pub num_lidar_pts: u32,
    /// Radar points inside the box (no radar: 0).
    pub num_radar_pts: u32,
}

/// `instance.json` row.
#[derive(Debug, Clone, Serialize)]
pub struct Instance {
    /// Token.
    pub token: String,
    /// Category.
    pub category_token: String,
    /// Number of annotations.
    pub nbr_annotations: usize,
    /// First annotation.
    pub first_annotation_token: String,
    /// Last annotation.
    pub last_annotation_token: String,
}

/// A table file: stem (`sample`, …) and JSON bytes.
pub type TableFile = (&'static str, Vec<u8>);

/// A table that failed to serialise: its stem and the error.
pub type TableError = (&'static str, serde_json::Error);

/// All tables of a dataset.
#[derive(Debug, Clone, Default)]
pub struct Tables {
    /// attribute.json.
    pub attribute: Vec<Attribute>,
    /// calibrated_sensor.json.
    pub calibrated_sensor: Vec<CalibratedSensor>,
    /// category.json.
    pub category: Vec<Category>,
    /// ego_pose.json.
    pub ego_pose: Vec<EgoPose>,
    /// instance.json.
    pub instance: Vec<Instance>,
    /// log.json.
    pub log: Vec<Log>,
    /// map.json.
    pub map: Vec<Map>,
    /// sample.json.
    pub sample: Vec<Sample>,
    /// sample_annotation.json.
    pub sample_annotation: Vec<SampleAnnotation>,
    /// sample_data.json.
    pub sample_data: Vec<SampleData>,
    /// scene.json.
    pub scene: Vec<Scene>,
    /// sensor.json.
    pub sensor: Vec<Sensor>,
    /// visibility.json.
    pub visibility: Vec<Visibility>,
}

impl Tables {
    /// Every table as `(file stem, JSON bytes)`, in file-name order.
    pub fn to_json(&self) -> Result<Vec<TableFile>, TableError> {
        fn enc<T: Serialize>(name: &'static str, rows: &[T]) -> Result<TableFile, TableError> {
            let mut out = Vec::new();
            let fmt = serde_json::ser::PrettyFormatter::with_indent(b" ");
            let mut ser = serde_json::Serializer::with_formatter(&mut out, fmt);
            rows.serialize(&mut ser).map_err(|e| (name, e))?;
            out.push(b'\n');
            Ok((name, out))
        }
        Ok(vec![
            enc("attribute", &self.attribute)?,
            enc("calibrated_sensor", &self.calibrated_sensor)?,
            enc("category", &self.category)?,
            enc("ego_pose", &self.ego_pose)?,
            enc("instance", &self.instance)?,
            enc("log", &self.log)?,
            enc("map", &self.map)?,
            enc("sample", &self.sample)?,
            enc("sample_annotation", &self.sample_annotation)?,
            enc("sample_data", &self.sample_data)?,
            enc("scene", &self.scene)?,
            enc("sensor", &self.sensor)?,
            enc("visibility", &self.visibility)?,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_thirteen_tables_with_nuscenes_field_names() {
        let mut t = Tables::default();
        t.sample.push(Sample {
            token: "a".into(),
            timestamp: 5,
            prev: String::new(),
            next: "b".into(),
            scene_token: "s".into(),
        });
        let files = t.to_json().expect("json");
        assert_eq!(files.len(), 13);
        let (_, bytes) = files.iter().find(|(n, _)| *n == "sample").expect("sample");
        let v: serde_json::Value = serde_json::from_slice(bytes).expect("parse");
        let row = &v[0];
        assert_eq!(row["timestamp"], 5);
        assert_eq!(row["prev"], "");
        assert!(
            row.get("data").is_none() && row.get("anns").is_none(),
            "derived fields must not be written"
        );
    }
}
