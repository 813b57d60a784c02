//! `[data]`: the user-facing dataset section of an experiment config (TOML), owned by the
//! dataloader because it builds what the section describes.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::image_pipeline::AugConfig;

/// Where training and evaluation read frames from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// A nuScenes v1.0 tree (`data.root` is the dataroot).
    Tree,
    /// A folder of MCAP scene shards written by `momad data pack` (`data.root` is that folder).
    Shards,
}

/// `[data.synth]`: generate the built-in synthetic world into `data.root` when it is missing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthSettings {
    /// Generate the dataset when `data.root` does not exist yet.
    pub generate_if_missing: bool,
    /// Number of scenes.
    pub scenes: usize,
    /// Keyframes per scene (2 Hz).
    pub frames_per_scene: usize,
    /// Generator seed.
    pub seed: u64,
    /// Camera image width (pixels).
    pub image_width: u32,
    /// Camera image height (pixels).
    pub image_height: u32,
    /// Number of map locations (2–4).
    pub locations: usize,
}

impl Default for SynthSettings {
    fn default() -> Self {
        Self {
            generate_if_missing: true,
            scenes: 16,
            frames_per_scene: 40,
            seed: 0,
            image_width: 320,
            image_height: 180,
            locations: 2,
        }
    }
}

/// `[data]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    /// Dataroot (tree) or shard folder, relative to the working directory.
    pub root: PathBuf,
    /// What `root` holds.
    pub source: SourceKind,
    /// nuScenes version folder (`v1.0-mini`, `v1.0-trainval`, `v1.0-test`).
    pub version: String,
    /// Training split (official name or a key of `<version>/splits.json`); `name[:n]` takes its
    /// first `n` scenes.
    pub train_split: String,
    /// Validation split.
    pub val_split: String,
    /// Sequence groups per scene for the streaming sampler (2 = scene halves, as SparseDrive).
    pub sequences_per_scene: usize,
    /// Turning-split threshold ε in metres (see docs/frames.md).
    pub turning_threshold_m: f64,
    /// GT boxes farther than this from the lidar (BEV, m) are not training targets.
    pub max_box_distance_m: f64,
    /// Batches the background loader may prepare ahead of the step.
    pub prefetch: usize,
    /// Training image augmentation (constant within a sequence group).
    pub aug: AugConfig,
    /// Synthetic-world generation.
    pub synth: SynthSettings,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            root: PathBuf::from("target/data/synth"),
            source: SourceKind::Tree,
            version: "v1.0-mini".into(),
            train_split: "synth_train".into(),
            val_split: "synth_val".into(),
            sequences_per_scene: 2,
            turning_threshold_m: 2.5,
            max_box_distance_m: 55.0,
            prefetch: 4,
            aug: AugConfig::default(),
            synth: SynthSettings::default(),
        }
    }
}

/// A config value outside its allowed range (the one value error of every config section).
pub use momad_config_error::ConfigValueError;

impl DataConfig {
    /// Checks value ranges.
    ///
    /// # Errors
    /// The first out-of-range value, naming its full key.
    pub fn validate(&self) -> Result<(), ConfigValueError> {
        let versions = ["v1.0-mini", "v1.0-trainval", "v1.0-test"];
        if !versions.contains(&self.version.as_str()) {
            return Err(ConfigValueError::new(
                "data.version",
                "must be one of v1.0-mini, v1.0-trainval, v1.0-test",
                &self.version,
            ));
        }
        if self.sequences_per_scene == 0 {
            return Err(ConfigValueError::new(
                "data.sequences_per_scene",
                "must be >= 1",
                0,
            ));
        }
        if !(self.turning_threshold_m > 0.0) {
            return Err(ConfigValueError::new(
                "data.turning_threshold_m",
                "must be > 0 (metres)",
                self.turning_threshold_m,
            ));
        }
        if !(self.max_box_distance_m > 0.0) {
            return Err(ConfigValueError::new(
                "data.max_box_distance_m",
                "must be > 0",
                self.max_box_distance_m,
            ));
        }
        if self.prefetch == 0 {
            return Err(ConfigValueError::new("data.prefetch", "must be >= 1", 0));
        }
        let a = &self.aug;
        for (key, v, hi) in [
            ("data.aug.resize_jitter", a.resize_jitter, 0.5),
            ("data.aug.flip_prob", a.flip_prob, 1.0),
            ("data.aug.contrast", a.contrast, 1.0),
            ("data.aug.saturation", a.saturation, 1.0),
        ] {
            if !(0.0..=hi).contains(&v) {
                return Err(ConfigValueError::new(
                    key,
                    &format!("must be in [0, {hi}]"),
                    v,
                ));
            }
        }
        if !(0.0..=45.0).contains(&a.rotate_deg) {
            return Err(ConfigValueError::new(
                "data.aug.rotate_deg",
                "must be in [0, 45]",
                a.rotate_deg,
            ));
        }
        let s = &self.synth;
        if s.scenes == 0 {
            return Err(ConfigValueError::new(
                "data.synth.scenes",
                "must be >= 1",
                0,
            ));
        }
        if s.frames_per_scene < 2 {
            return Err(ConfigValueError::new(
                "data.synth.frames_per_scene",
                "must be >= 2",
                s.frames_per_scene,
            ));
        }
        if !(2..=4).contains(&s.locations) {
            return Err(ConfigValueError::new(
                "data.synth.locations",
                "must be in 2..=4",
                s.locations,
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_name_the_key() {
        DataConfig::default().validate().unwrap();
        let mut c = DataConfig::default();
        c.prefetch = 0;
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "data.prefetch must be >= 1, got 0"
        );
        let mut c = DataConfig::default();
        c.version = "v2".into();
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .starts_with("data.version must be one of")
        );
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let e = toml::from_str::<DataConfig>("prefech = 3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("prefech"), "{e}");
    }
}
