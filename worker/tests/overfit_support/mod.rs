//! What the overfit tests share: a few frames of a freshly generated synthetic world, read back
//! through the nuScenes reader, and their camera images through the image pipeline.

use std::path::{Path, PathBuf};

use momad_dataloader::assemble::{AssembleConfig, SampleAssembler};
use momad_dataloader::image_pipeline::{ImagePipeline, ProcessedImage};
use momad_dataloader::nuscenes::database::Database;
use momad_dataloader::sample::Sample;
use momad_synth::{SynthConfig, generate};

/// A directory removed when dropped.
pub struct TempDir(pub PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The first `frames` samples of a one-scene synthetic world of `frames + extra` keyframes
/// (`extra` leaves the last used frame a future), generated with `seed` under a directory named
/// after `name`.
pub fn synthetic_frames(
    name: &str,
    frames: usize,
    extra: usize,
    seed: u64,
) -> (TempDir, Vec<Sample>) {
    let dir = TempDir(std::env::temp_dir().join(format!("momad-{name}-{}", std::process::id())));
    let _ = std::fs::remove_dir_all(&dir.0);
    let cfg = SynthConfig {
        scenes: 1,
        frames_per_scene: frames + extra,
        seed,
        ..SynthConfig::default()
    };
    generate(&cfg, &dir.0, &mut |_| {}).expect("synthetic world generates");
    let db = Database::load(&dir.0, &cfg.version).expect("the reader loads the synthetic world");
    let assembler = SampleAssembler::new(&db, AssembleConfig::default()).expect("assembler");
    let mut samples = assembler.assemble_all().expect("samples assemble");
    samples.truncate(frames);
    (dir, samples)
}

/// The six camera images of `sample` under `root`, as evaluation would prepare them.
pub fn load_images(root: &Path, sample: &Sample, pipeline: &ImagePipeline) -> Vec<ProcessedImage> {
    sample
        .cameras
        .iter()
        .map(|cam| {
            let bytes = std::fs::read(root.join(&cam.filename)).expect("camera JPEG exists");
            let params = pipeline.eval_params(cam.width, cam.height);
            pipeline.process(&bytes, &params).expect("JPEG decodes")
        })
        .collect()
}
