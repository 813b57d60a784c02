//! The Turning split (`docs/frames.md` "Turning split"): a sample is turning when the cumulative
//! lateral (lidar x) ego-future position changes by at least `threshold_m` metres between step 0
//! (0.5 s) and step 5 (3 s), `|X[5] − X[0]| ≥ ε`; scenes with any turning sample form the split.
//!
//! Positions past the scene end are held (offset 0), as in the converter, so a sample near the end
//! compares its last valid position; a sample with no future has `X = 0` and is never turning.
//! The threshold is `data.turning_threshold_m` (default [`DEFAULT_TURNING_THRESHOLD_M`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::sample::{Sample, Trajectory};

/// Default `data.turning_threshold_m` (m): the paper's "ε = 25" read as decimetres.
pub const DEFAULT_TURNING_THRESHOLD_M: f64 = 2.5;
/// First step of the comparison (0.5 s).
pub const TURNING_FROM_STEP: usize = 0;
/// Last step of the comparison (3 s).
pub const TURNING_TO_STEP: usize = 5;

/// `|X[5] − X[0]|` of an ego future (m).
pub fn lateral_change(future: &Trajectory) -> f64 {
    let p = future.positions();
    match (p.get(TURNING_FROM_STEP), p.get(TURNING_TO_STEP)) {
        (Some(a), Some(b)) => (b[0] as f64 - a[0] as f64).abs(),
        _ => 0.0,
    }
}

/// Whether a sample is turning at `threshold_m`.
pub fn is_turning(sample: &Sample, threshold_m: f64) -> bool {
    lateral_change(&sample.ego_future) >= threshold_m
}

/// Names of the scenes with at least one turning sample, sorted.
pub fn turning_scenes(samples: &[Sample], threshold_m: f64) -> Vec<String> {
    TurningSplit::compute(samples, threshold_m).scenes
}

/// The Turning split of a sample set, as written by `momad data turning DIR`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TurningSplit {
    /// ε (m).
    pub threshold_m: f64,
    /// Always `"m"`.
    pub unit: String,
    /// Scene names, sorted.
    pub scenes: Vec<String>,
    /// Scene tokens, in the order of `scenes`.
    pub scene_tokens: Vec<String>,
    /// Samples in those scenes (the split's size).
    pub samples: usize,
    /// Samples that are turning themselves.
    pub turning_samples: usize,
    /// Samples considered.
    pub total_samples: usize,
}

/// Failure to write the scene list.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct TurningWriteError {
    /// The output file.
    pub path: PathBuf,
    /// The underlying error.
    pub source: std::io::Error,
}

impl TurningSplit {
    /// Applies the rule to `samples` (any order).
    pub fn compute(samples: &[Sample], threshold_m: f64) -> Self {
        let mut per_scene: BTreeMap<&str, (&str, usize, bool)> = BTreeMap::new();
        let mut turning_samples = 0;
        for s in samples {
            let t = is_turning(s, threshold_m);
            turning_samples += usize::from(t);
            let e = per_scene.entry(s.scene_name.as_str()).or_insert((
                s.scene_token.as_str(),
                0,
                false,
            ));
            e.1 += 1;
            e.2 |= t;
        }
        let chosen: Vec<(&str, &(&str, usize, bool))> = per_scene
            .iter()
            .filter(|(_, v)| v.2)
            .map(|(k, v)| (*k, v))
            .collect();
        Self {
            threshold_m,
            unit: "m".into(),
            scenes: chosen.iter().map(|(n, _)| (*n).to_owned()).collect(),
            scene_tokens: chosen.iter().map(|(_, v)| v.0.to_owned()).collect(),
            samples: chosen.iter().map(|(_, v)| v.1).sum(),
            turning_samples,
            total_samples: samples.len(),
        }
    }

    /// Writes the split as pretty JSON (atomically: a temporary file renamed into place).
    pub fn write(&self, path: &Path) -> Result<(), TurningWriteError> {
        let err = |source| TurningWriteError {
            path: path.to_path_buf(),
            source,
        };
        let text = serde_json::to_string_pretty(self).map_err(|e| err(std::io::Error::other(e)))?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text + "\n").map_err(err)?;
        std::fs::rename(&tmp, path).map_err(err)
    }

    /// Reads a split written by [`TurningSplit::write`].
    pub fn read(path: &Path) -> Result<Self, TurningWriteError> {
        let err = |source| TurningWriteError {
            path: path.to_path_buf(),
            source,
        };
        let text = std::fs::read_to_string(path).map_err(err)?;
        serde_json::from_str(&text)
            .map_err(|e| err(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::assemble::{AssembleConfig, SampleAssembler};
    use crate::nuscenes::Database;
    use crate::portable_math::PortableMath;
    use momad_testkit::fixture::{SceneSpec, TreeSpec};

    fn samples(scenes: Vec<SceneSpec>) -> Vec<Sample> {
        let dir = tempfile::tempdir().unwrap();
        TreeSpec {
            scenes,
            ..TreeSpec::one_scene(SceneSpec::new("x", "boston-seaport", 1, 0.0, 0.0))
        }
        .write(dir.path())
        .unwrap();
        let db = Database::load(dir.path(), "v1.0-mini").unwrap();
        SampleAssembler::new(
            &db,
            AssembleConfig {
                map_vectors: false,
                ..AssembleConfig::default()
            },
        )
        .unwrap()
        .assemble_all()
        .unwrap()
    }

    #[test]
    fn lateral_change_uses_steps_zero_and_five() {
        let mut t = Trajectory::empty(12);
        t.offsets[0] = [0.5, 1.0];
        t.offsets[3] = [1.0, 1.0];
        t.offsets[5] = [2.0, 1.0];
        t.offsets[6] = [100.0, 0.0];
        assert!((lateral_change(&t) - 3.0).abs() < 1e-9);
    }

    #[test]
    fn curved_scene_is_turning_straight_is_not() {
        let mut curve = SceneSpec::new("scene-0002", "boston-seaport", 10, 5.0, 0.25);
        curve.t0_us += 100_000_000;
        let straight = SceneSpec::new("scene-0001", "boston-seaport", 10, 5.0, 0.0);
        let s = samples(vec![straight, curve]);
        // by hand: the lidar origin (0.943 m ahead of the ego origin) on a circle of radius
        // r = v/ω is r(1 − cos ωt) + 0.943 sin ωt to the left, i.e. at lidar x = −that.
        let x = |t: f64| -(20.0 * (1.0 - (0.25 * t).pcos()) + 0.943 * (0.25 * t).psin());
        let first_curve = s.iter().find(|x| x.token == "scene-0002-sample-0").unwrap();
        let got = lateral_change(&first_curve.ego_future);
        assert!((got - (x(3.0) - x(0.5)).abs()).abs() < 1e-4, "{got}");
        let split = TurningSplit::compute(&s, 2.5);
        assert_eq!(split.scenes, vec!["scene-0002"]);
        assert_eq!(split.scene_tokens, vec!["scene-0002-scene"]);
        assert_eq!(split.samples, 10);
        assert_eq!(split.total_samples, 20);
        assert!(
            split.turning_samples >= 1 && split.turning_samples < 10,
            "the last samples have no 3 s future"
        );
        assert!(
            turning_scenes(&s, 6.0).is_empty(),
            "a larger ε keeps nothing"
        );

        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("turning.json");
        split.write(&p).unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(v["threshold_m"], 2.5);
        assert_eq!(v["unit"], "m");
        assert_eq!(v["scenes"][0], "scene-0002");
        assert_eq!(TurningSplit::read(&p).unwrap(), split);
    }
}
