//! The anchor file written by `momad data kmeans` and read when a model is built: one JSON
//! document with four tensors (shape + row-major data):
//!
//! | field | shape | meaning |
//! |---|---|---|
//! | `det` | `[K, 11]` | box states `[x, y, z, ln l, ln w, ln h, sin, cos, vx, vy, vz]` (lidar frame) |
//! | `map` | `[K, 2M]` | polylines `[x0, y0, x1, y1, …]` (m) |
//! | `motion` | `[10, 6, 12, 2]` | per class, 6 modes of 12 cumulative future positions in the agent frame (x along the heading) |
//! | `plan` | `[3, 6, 6, 2]` | per command (right, left, straight), 6 modes of 6 cumulative ego positions (lidar frame) |

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{BOX_STATE_DIMS, ModelConfig, NUM_DET_CLASSES};
use crate::error::AnchorError;

/// Motion modes per class.
pub const MOTION_MODES: usize = 6;
/// Future steps of agent motion (6 s at 2 Hz).
pub const MOTION_STEPS: usize = 12;
/// Driving commands.
pub const PLAN_COMMANDS: usize = 3;
/// Planning modes per command.
pub const PLAN_MODES: usize = 6;
/// Future steps of the ego plan (3 s at 2 Hz).
pub const PLAN_STEPS: usize = 6;
/// Lidar-frame z of default box anchors (object centres sit about 1 m below the sensor).
pub const DEFAULT_BOX_Z: f32 = -1.0;
/// Half extent (m) of the default square grid of box anchors.
pub const DEFAULT_BOX_EXTENT: f32 = 50.0;
/// Length (m) of default polyline anchors (vertical segments along y).
pub const DEFAULT_POLYLINE_LENGTH: f32 = 8.0;

/// A tensor of an anchor file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnchorTensor {
    /// Dimensions.
    pub shape: Vec<usize>,
    /// Row-major values.
    pub data: Vec<f32>,
}

impl AnchorTensor {
    /// A tensor from its shape and data.
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        Self { shape, data }
    }

    fn check(&self, field: &'static str, rank: usize) -> Result<(), AnchorError> {
        let n: usize = self.shape.iter().product();
        if self.shape.len() != rank || n != self.data.len() {
            return Err(AnchorError::Shape {
                field,
                message: format!(
                    "shape {:?} (rank {rank} expected) does not hold {} values",
                    self.shape,
                    self.data.len()
                ),
            });
        }
        if let Some(v) = self.data.iter().find(|v| !v.is_finite()) {
            return Err(AnchorError::Shape {
                field,
                message: format!("non-finite value {v}"),
            });
        }
        Ok(())
    }
}

/// Det, map, motion and plan anchors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnchorSet {
    /// `[K, 11]` box states.
    pub det: AnchorTensor,
    /// `[K, 2M]` polylines.
    pub map: AnchorTensor,
    /// `[10, 6, 12, 2]` motion modes.
    pub motion: AnchorTensor,
    /// `[3, 6, 6, 2]` plan modes.
    pub plan: AnchorTensor,
}

/// Box state of a default anchor centred at `(x, y, z)`: log sizes 1, heading +y (sin 1, cos 0),
/// zero velocity (the reference's padding of k-means centres).
pub fn box_anchor_from_centre(x: f32, y: f32, z: f32) -> [f32; BOX_STATE_DIMS] {
    [x, y, z, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
}

/// A vertical polyline anchor of `points` points centred at `(x, y)`, `DEFAULT_POLYLINE_LENGTH`
/// long along y (the reference's map anchor shape).
pub fn polyline_anchor_from_centre(x: f32, y: f32, points: usize) -> Vec<f32> {
    (0..points)
        .flat_map(|i| {
            let t = if points > 1 {
                i as f32 / (points - 1) as f32
            } else {
                0.5
            };
            [x, y + (t - 0.5) * DEFAULT_POLYLINE_LENGTH]
        })
        .collect()
}

/// `count` grid positions covering `[−hx, hx] × [−hy, hy]` (row-major, as square as possible).
fn grid(count: usize, hx: f32, hy: f32) -> Vec<[f32; 2]> {
    let cols = (count as f64).sqrt().ceil().max(1.0) as usize;
    let rows = count.div_ceil(cols);
    let coord = |i: usize, n: usize, h: f32| {
        if n > 1 {
            -h + 2.0 * h * i as f32 / (n - 1) as f32
        } else {
            0.0
        }
    };
    (0..count)
        .map(|i| [coord(i % cols, cols, hx), coord(i / cols, rows, hy)])
        .collect()
}

impl AnchorSet {
    /// Anchors for a model without a k-means file: box anchors on a square grid within ±50 m,
    /// polyline anchors on a grid inside the map ROI, straight-line motion modes along the
    /// heading at 0–15 m/s, and plan modes turning right/left/going straight at 1–6 m/s.
    pub fn default_for(config: &ModelConfig) -> Self {
        let det: Vec<f32> = grid(
            config.det.num_anchors,
            DEFAULT_BOX_EXTENT,
            DEFAULT_BOX_EXTENT,
        )
        .into_iter()
        .flat_map(|[x, y]| box_anchor_from_centre(x, y, DEFAULT_BOX_Z))
        .collect();
        let m = config.map.num_points;
        let [rx, ry] = config.map.roi;
        let map: Vec<f32> = grid(config.map.num_anchors, (rx * 0.4) as f32, (ry * 0.4) as f32)
            .into_iter()
            .flat_map(|[x, y]| polyline_anchor_from_centre(x, y, m))
            .collect();
        let mut motion = Vec::with_capacity(NUM_DET_CLASSES * MOTION_MODES * MOTION_STEPS * 2);
        for _ in 0..NUM_DET_CLASSES {
            for mode in 0..MOTION_MODES {
                let speed = 3.0 * mode as f32;
                for step in 0..MOTION_STEPS {
                    motion.extend_from_slice(&[speed * 0.5 * (step + 1) as f32, 0.0]);
                }
            }
        }
        let mut plan = Vec::with_capacity(PLAN_COMMANDS * PLAN_MODES * PLAN_STEPS * 2);
        for lateral in [1.0f32, -1.0, 0.0] {
            for mode in 0..PLAN_MODES {
                let speed = 1.0 + mode as f32;
                for step in 0..PLAN_STEPS {
                    let t = 0.5 * (step + 1) as f32;
                    plan.extend_from_slice(&[lateral * speed * t * t / 6.0, speed * t]);
                }
            }
        }
        Self {
            det: AnchorTensor::new(vec![config.det.num_anchors, BOX_STATE_DIMS], det),
            map: AnchorTensor::new(vec![config.map.num_anchors, 2 * m], map),
            motion: AnchorTensor::new(vec![NUM_DET_CLASSES, MOTION_MODES, MOTION_STEPS, 2], motion),
            plan: AnchorTensor::new(vec![PLAN_COMMANDS, PLAN_MODES, PLAN_STEPS, 2], plan),
        }
    }

    /// Checks ranks, lengths and the fixed motion/plan shapes.
    ///
    /// # Errors
    /// [`AnchorError::Shape`] naming the field.
    pub fn validate(&self) -> Result<(), AnchorError> {
        self.det.check("det", 2)?;
        self.map.check("map", 2)?;
        self.motion.check("motion", 4)?;
        self.plan.check("plan", 4)?;
        if self.det.shape[1] != BOX_STATE_DIMS {
            return Err(AnchorError::Shape {
                field: "det",
                message: format!("rows must have 11 values, got {}", self.det.shape[1]),
            });
        }
        if !self.map.shape[1].is_multiple_of(2) || self.map.shape[1] < 4 {
            return Err(AnchorError::Shape {
                field: "map",
                message: format!(
                    "rows must hold ≥ 2 xy points, got {} values",
                    self.map.shape[1]
                ),
            });
        }
        let motion = [NUM_DET_CLASSES, MOTION_MODES, MOTION_STEPS, 2];
        if self.motion.shape != motion {
            return Err(AnchorError::Shape {
                field: "motion",
                message: format!("shape must be {motion:?}, got {:?}", self.motion.shape),
            });
        }
        let plan = [PLAN_COMMANDS, PLAN_MODES, PLAN_STEPS, 2];
        if self.plan.shape != plan {
            return Err(AnchorError::Shape {
                field: "plan",
                message: format!("shape must be {plan:?}, got {:?}", self.plan.shape),
            });
        }
        Ok(())
    }

    /// Checks that the det and map anchors fit a model config.
    ///
    /// # Errors
    /// [`AnchorError::Shape`] naming the field and both sizes.
    pub fn check_fits(&self, config: &ModelConfig) -> Result<(), AnchorError> {
        self.validate()?;
        if self.det.shape[0] != config.det.num_anchors {
            return Err(AnchorError::Shape {
                field: "det",
                message: format!(
                    "{} anchors in the file, model.det.num_anchors = {}",
                    self.det.shape[0], config.det.num_anchors
                ),
            });
        }
        if self.map.shape[0] != config.map.num_anchors
            || self.map.shape[1] != 2 * config.map.num_points
        {
            return Err(AnchorError::Shape {
                field: "map",
                message: format!(
                    "file holds [{}, {}], model.map needs [{}, {}] (num_anchors, 2·num_points)",
                    self.map.shape[0],
                    self.map.shape[1],
                    config.map.num_anchors,
                    2 * config.map.num_points
                ),
            });
        }
        Ok(())
    }

    /// Reads and validates a file.
    ///
    /// # Errors
    /// [`AnchorError::Io`], [`AnchorError::Parse`] or [`AnchorError::Shape`], naming the file or
    /// field.
    pub fn read(path: &Path) -> Result<Self, AnchorError> {
        let text = std::fs::read_to_string(path).map_err(|source| AnchorError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let set: Self = serde_json::from_str(&text).map_err(|source| AnchorError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        set.validate()?;
        Ok(set)
    }

    /// Writes the file atomically (temporary file in the same directory, then rename).
    ///
    /// # Errors
    /// [`AnchorError::Io`] naming the file; [`AnchorError::Shape`] if the set is invalid.
    pub fn write(&self, path: &Path) -> Result<(), AnchorError> {
        self.validate()?;
        let io = |source| AnchorError::Io {
            path: path.to_path_buf(),
            source,
        };
        let text = serde_json::to_string(self).map_err(|source| AnchorError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ModelConfig, Preset};

    #[test]
    fn default_set_fits_both_presets_and_round_trips() {
        for preset in [Preset::Tiny, Preset::Paper] {
            let cfg = ModelConfig::preset(preset);
            let set = AnchorSet::default_for(&cfg);
            set.check_fits(&cfg).unwrap();
            let dir = std::env::temp_dir()
                .join(format!("momad-anchors-{}-{preset:?}", std::process::id()));
            std::fs::create_dir_all(&dir).unwrap();
            let path = dir.join("anchors.json");
            set.write(&path).unwrap();
            assert_eq!(AnchorSet::read(&path).unwrap(), set);
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }

    #[test]
    fn mismatches_name_the_field() {
        let cfg = ModelConfig::default();
        let mut set = AnchorSet::default_for(&cfg);
        set.det.data.pop();
        assert!(set.validate().unwrap_err().to_string().contains("`det`"));
        let mut other = cfg.clone();
        other.map.num_points = 7;
        let e = AnchorSet::default_for(&cfg)
            .check_fits(&other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`map`") && e.contains("14"), "{e}");
        let e = AnchorSet::read(Path::new("/nonexistent/a.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/a.json"), "{e}");
    }
}
