//! Foxglove message types (JSON encoding) for MCAP files that Foxglove opens as they are: scene
//! shards ([`crate::shards`]) and prediction exports. Field sets follow the official schemas
//! (`@foxglove/schemas`, every field required); the schema records we write are short JSON Schemas
//! whose `title` is the Foxglove type name, which is what Foxglove matches on.

use serde::{Deserialize, Serialize};

/// `{sec, nsec}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: u64,
    /// Nanoseconds.
    pub nsec: u32,
}

impl Time {
    /// From nuScenes microseconds.
    pub fn from_us(us: i64) -> Self {
        let us = us.max(0) as u64;
        Self {
            sec: us / 1_000_000,
            nsec: ((us % 1_000_000) * 1000) as u32,
        }
    }
}

/// `foxglove.Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
}

/// `foxglove.Quaternion` (`{x, y, z, w}`; nuScenes stores `[w, x, y, z]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
    /// w
    pub w: f64,
}

impl Quaternion {
    /// From a `glam` quaternion.
    pub fn from_glam(q: glam::DQuat) -> Self {
        Self {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }
    }
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

impl Pose {
    /// From a rigid `glam` transform.
    pub fn from_affine(a: &glam::DAffine3) -> Self {
        let (_, r, t) = a.to_scale_rotation_translation();
        Self {
            position: Vector3 {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: Quaternion::from_glam(r),
        }
    }
}

/// `foxglove.Color` (components in `[0, 1]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Color {
    /// Red.
    pub r: f64,
    /// Green.
    pub g: f64,
    /// Blue.
    pub b: f64,
    /// Alpha.
    pub a: f64,
}

/// `foxglove.FrameTransform`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// Time.
    pub timestamp: Time,
    /// Parent frame.
    pub parent_frame_id: String,
    /// Child frame.
    pub child_frame_id: String,
    /// Child origin in the parent frame.
    pub translation: Vector3,
    /// Child → parent rotation.
    pub rotation: Quaternion,
}

/// `foxglove.CompressedImage`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Time.
    pub timestamp: Time,
    /// Frame of the camera.
    pub frame_id: String,
    /// Base64 of the compressed bytes.
    pub data: String,
    /// `jpeg`.
    pub format: String,
}

/// `foxglove.PackedElementField`: one field of a [`PointCloud`] point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PackedElementField {
    /// Field name (`x`, `y`, `z`).
    pub name: String,
    /// Byte offset inside a point.
    pub offset: u32,
    /// Numeric type (7 = FLOAT32).
    #[serde(rename = "type")]
    pub field_type: u8,
}

/// `foxglove.PackedElementField` type of little-endian `f32`.
pub const FLOAT32: u8 = 7;

/// `foxglove.PointCloud` (JSON encoding: `data` is base64).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointCloud {
    /// Time.
    pub timestamp: Time,
    /// Frame of the points.
    pub frame_id: String,
    /// Origin of the points in `frame_id`.
    pub pose: Pose,
    /// Bytes per point.
    pub point_stride: u32,
    /// Fields of a point.
    pub fields: Vec<PackedElementField>,
    /// Base64 of the packed points.
    pub data: String,
}

impl PointCloud {
    /// `x, y, z` float32 points in `frame_id`, at its origin.
    pub fn xyz(timestamp: Time, frame_id: &str, points: &[[f32; 3]]) -> Self {
        use base64::Engine as _;
        let bytes: Vec<u8> = points
            .iter()
            .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        Self {
            timestamp,
            frame_id: frame_id.into(),
            pose: Pose::from_affine(&glam::DAffine3::IDENTITY),
            point_stride: 12,
            fields: ["x", "y", "z"]
                .iter()
                .enumerate()
                .map(|(i, n)| PackedElementField {
                    name: (*n).into(),
                    offset: 4 * i as u32,
                    field_type: FLOAT32,
                })
                .collect(),
            data: base64::engine::general_purpose::STANDARD.encode(bytes),
        }
    }

    /// The `x, y, z` of every point, read through the fields and stride.
    ///
    /// # Errors
    /// A message naming what is malformed (base64, fields, stride).
    pub fn to_xyz(&self) -> Result<Vec<[f32; 3]>, String> {
        use base64::Engine as _;
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(&self.data)
            .map_err(|e| format!("point data: {e}"))?;
        let stride = self.point_stride as usize;
        let offset = |name: &str| {
            self.fields
                .iter()
                .find(|f| f.name == name && f.field_type == FLOAT32)
                .map(|f| f.offset as usize)
                .filter(|o| o + 4 <= stride)
                .ok_or_else(|| format!("no float32 field `{name}` inside the {stride}-byte stride"))
        };
        let (ox, oy, oz) = (offset("x")?, offset("y")?, offset("z")?);
        if stride == 0 || !bytes.len().is_multiple_of(stride) {
            return Err(format!(
                "{} bytes is not a whole number of {stride}-byte points",
                bytes.len()
            ));
        }
        let f = |p: &[u8], o: usize| f32::from_le_bytes([p[o], p[o + 1], p[o + 2], p[o + 3]]);
        Ok(bytes
            .chunks_exact(stride)
            .map(|p| [f(p, ox), f(p, oy), f(p, oz)])
            .collect())
    }
}

/// `foxglove.CameraCalibration`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct CameraCalibration {
    /// Time.
    pub timestamp: Time,
    /// Frame of the camera.
    pub frame_id: String,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Distortion model (empty: rectified).
    pub distortion_model: String,
    /// Distortion coefficients.
    pub D: Vec<f64>,
    /// Row-major 3×3 intrinsics.
    pub K: [f64; 9],
    /// Row-major 3×3 rectification (identity).
    pub R: [f64; 9],
    /// Row-major 3×4 projection `[K | 0]`.
    pub P: [f64; 12],
}

/// `foxglove.KeyValuePair`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyValuePair {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `foxglove.CubePrimitive`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CubePrimitive {
    /// Centre pose.
    pub pose: Pose,
    /// `{x: length, y: width, z: height}`.
    pub size: Vector3,
    /// Colour.
    pub color: Color,
}

/// `foxglove.Point3`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Point3 {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
}

/// `foxglove.LinePrimitive` (type 0 = line strip, 1 = line loop, 2 = line list).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinePrimitive {
    /// Line type.
    #[serde(rename = "type")]
    pub line_type: u8,
    /// Pose of the points' frame.
    pub pose: Pose,
    /// Thickness.
    pub thickness: f64,
    /// Whether the thickness is in pixels.
    pub scale_invariant: bool,
    /// Points.
    pub points: Vec<Point3>,
    /// Colour.
    pub color: Color,
    /// Per-point colours (empty: use `color`).
    pub colors: Vec<Color>,
    /// Indices (empty: all points in order).
    pub indices: Vec<u32>,
}

/// `foxglove.SceneEntity` with the primitive lists momad uses (the others stay empty).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntity {
    /// Time.
    pub timestamp: Time,
    /// Frame.
    pub frame_id: String,
    /// Entity id.
    pub id: String,
    /// Lifetime (zero: until replaced).
    pub lifetime: Time,
    /// Whether the entity moves with its frame.
    pub frame_locked: bool,
    /// Metadata.
    pub metadata: Vec<KeyValuePair>,
    /// Arrows (unused).
    pub arrows: Vec<serde_json::Value>,
    /// Cubes.
    pub cubes: Vec<CubePrimitive>,
    /// Spheres (unused).
    pub spheres: Vec<serde_json::Value>,
    /// Cylinders (unused).
    pub cylinders: Vec<serde_json::Value>,
    /// Lines.
    pub lines: Vec<LinePrimitive>,
    /// Triangles (unused).
    pub triangles: Vec<serde_json::Value>,
    /// Texts (unused).
    pub texts: Vec<serde_json::Value>,
    /// Models (unused).
    pub models: Vec<serde_json::Value>,
}

impl SceneEntity {
    /// An empty entity.
    pub fn new(timestamp: Time, frame_id: &str, id: String) -> Self {
        Self {
            timestamp,
            frame_id: frame_id.to_string(),
            id,
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// `foxglove.SceneUpdate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneUpdate {
    /// Deletions (unused).
    pub deletions: Vec<serde_json::Value>,
    /// Entities.
    pub entities: Vec<SceneEntity>,
}

/// `foxglove.PoseInFrame`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseInFrame {
    /// Time.
    pub timestamp: Time,
    /// Frame.
    pub frame_id: String,
    /// Pose.
    pub pose: Pose,
}

/// `foxglove.PosesInFrame`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosesInFrame {
    /// Time.
    pub timestamp: Time,
    /// Frame.
    pub frame_id: String,
    /// Poses.
    pub poses: Vec<Pose>,
}

/// The JSON Schema record body for a Foxglove type name (`foxglove.CompressedImage`, …).
pub fn schema(name: &str) -> Vec<u8> {
    let extra = if name == "foxglove.CompressedImage" || name == "foxglove.PointCloud" {
        r#","properties":{"data":{"type":"string","contentEncoding":"base64"}}"#
    } else {
        ""
    };
    format!(r#"{{"title":"{name}","type":"object"{extra}}}"#).into_bytes()
}

/// `foxglove.SceneEntityDeletion`, for [`SceneUpdate::deletions`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneEntityDeletion {
    /// Entities of the topic with an earlier timestamp are deleted.
    pub timestamp: Time,
    /// 0 = the entity named `id`, 1 = every entity of the topic.
    #[serde(rename = "type")]
    pub deletion_type: u8,
    /// Entity id (ignored for type 1).
    pub id: String,
}

impl SceneEntityDeletion {
    /// Deletes every entity of the topic older than `timestamp` (the previous frame's markers).
    pub fn all(timestamp: Time) -> Self {
        Self {
            timestamp,
            deletion_type: 1,
            id: String::new(),
        }
    }

    /// As the JSON value [`SceneUpdate::deletions`] holds.
    pub fn to_value(&self) -> serde_json::Value {
        serde_json::json!({"timestamp": self.timestamp, "type": self.deletion_type, "id": self.id})
    }
}
