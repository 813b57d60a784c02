//! Configuration of the synthetic nuScenes world.

use serde::{Deserialize, Serialize};

use super::error::SynthError;
use momad_dataloader::classes::LOCATIONS;
use momad_dataloader::config::ConfigValueError;

/// What to generate. Every field has a default ([`SynthConfig::default`]); [`SynthConfig::validate`]
/// checks the ranges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Number of scenes (≥ 1). Default 16.
    pub scenes: usize,
    /// Keyframes (samples) per scene, 2 Hz (≥ 2). Default 40 (a 19.5 s scene).
    pub frames_per_scene: usize,
    /// Dataset seed: the same config gives byte-identical output. Default 0.
    pub seed: u64,
    /// Camera image width in pixels (≥ 32). Default 320 (nuScenes 1600 × 0.2).
    pub image_width: u32,
    /// Camera image height in pixels (≥ 18). Default 180.
    pub image_height: u32,
    /// nuScenes version folder name (`v1.0-mini`, `v1.0-trainval`, …). Default `v1.0-mini`.
    pub version: String,
    /// How many of the four nuScenes locations get scenes (2..=4; scenes alternate between them).
    /// All four map expansions are always written. Default 2.
    pub locations: usize,
    /// LIDAR_TOP sweeps between two keyframes (0..=9; written to `sweeps/`). Default 0.
    pub lidar_sweeps: usize,
    /// Share of scenes in the `synth_val` split (0 ≤ f < 1). Default 0.25.
    pub val_fraction: f64,
    /// JPEG quality (1..=100). Default 88.
    pub jpeg_quality: u8,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            scenes: 16,
            frames_per_scene: 40,
            seed: 0,
            image_width: 320,
            image_height: 180,
            version: "v1.0-mini".to_string(),
            locations: 2,
            lidar_sweeps: 0,
            val_fraction: 0.25,
            jpeg_quality: 88,
        }
    }
}

impl SynthConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`SynthError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.scenes == 0 || self.scenes > 9000 {
            return invalid("scenes", "must be in 1..=9000", self.scenes);
        }
        if self.frames_per_scene < 2 || self.frames_per_scene > 400 {
            return invalid(
                "frames_per_scene",
                "must be in 2..=400",
                self.frames_per_scene,
            );
        }
        if self.image_width < 32 || self.image_width > 4096 {
            return invalid("image_width", "must be in 32..=4096", self.image_width);
        }
        if self.image_height < 18 || self.image_height > 4096 {
            return invalid("image_height", "must be in 18..=4096", self.image_height);
        }
        let v = &self.version;
        if v.is_empty() || v.contains(['/', '\\']) || v == "." || v == ".." {
            return invalid(
                "version",
                "must be a plain folder name like v1.0-mini",
                format!("{v:?}"),
            );
        }
        if !(2..=LOCATIONS.len()).contains(&self.locations) {
            return invalid("locations", "must be in 2..=4", self.locations);
        }
        if self.lidar_sweeps > 9 {
            return invalid("lidar_sweeps", "must be in 0..=9", self.lidar_sweeps);
        }
        if !(0.0..1.0).contains(&self.val_fraction) {
            return invalid("val_fraction", "must be in [0, 1)", self.val_fraction);
        }
        if self.jpeg_quality == 0 || self.jpeg_quality > 100 {
            return invalid("jpeg_quality", "must be in 1..=100", self.jpeg_quality);
        }
        Ok(())
    }
}

/// The error of an invalid setting `key`.
fn invalid(key: &str, rule: &str, value: impl ToString) -> Result<(), SynthError> {
    Err(SynthError::InvalidConfig(ConfigValueError::new(
        key, rule, value,
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        assert!(SynthConfig::default().validate().is_ok());
        let cases: [(SynthConfig, &str); 7] = [
            (
                SynthConfig {
                    scenes: 0,
                    ..Default::default()
                },
                "scenes",
            ),
            (
                SynthConfig {
                    frames_per_scene: 1,
                    ..Default::default()
                },
                "frames_per_scene",
            ),
            (
                SynthConfig {
                    image_width: 31,
                    ..Default::default()
                },
                "image_width",
            ),
            (
                SynthConfig {
                    image_height: 17,
                    ..Default::default()
                },
                "image_height",
            ),
            (
                SynthConfig {
                    locations: 1,
                    ..Default::default()
                },
                "locations",
            ),
            (
                SynthConfig {
                    locations: 5,
                    ..Default::default()
                },
                "locations",
            ),
            (
                SynthConfig {
                    val_fraction: 1.0,
                    ..Default::default()
                },
                "val_fraction",
            ),
        ];
        for (cfg, field) in cases {
            match cfg.validate() {
                Err(SynthError::InvalidConfig(e)) => assert_eq!(e.key, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let err = SynthConfig {
            version: "a/b".into(),
            ..Default::default()
        }
        .validate()
        .expect_err("bad version");
        assert!(err.to_string().contains("version"));
    }
}
