//! MCAP scene shards on the synthetic world: the loader reads a tree or a shard folder and yields
//! identical samples and images, and the independent Python `mcap` reader validates every shard
//! (CRCs, summary, JSON messages against the official Foxglove schemas).
//!
//! Needs the oracle Python (`MOMAD_ORACLE_PYTHON`, else `<workspace>/target/oracle-venv/bin/python`)
//! and the Foxglove schemas (`MOMAD_FOXGLOVE_SCHEMAS`, else `<workspace>/target/foxglove-schemas`,
//! both installed by `.ci/run`); fails with a clear message when they are missing.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

use momad_testkit::oracles;
use oracles::{foxglove_schemas, oracle_python, workspace};

use momad_dataloader::assemble::{AssembleConfig, SampleAssembler};
use momad_dataloader::image_pipeline::{ImageConfig, ImagePipeline};
use momad_dataloader::nuscenes::Database;
use momad_dataloader::shards::{self, ShardSource};
use momad_dataloader::source::{FrameSource, TreeSource};
use momad_synth::{SynthConfig, generate};

#[test]
fn shards_yield_identical_samples_and_validate_with_python_mcap() {
    let tmp = tempfile::tempdir().unwrap();
    let tree = tmp.path().join("tree");
    let cfg = SynthConfig {
        scenes: 3,
        frames_per_scene: 5,
        ..SynthConfig::default()
    };
    generate(&cfg, &tree, &mut |_| {}).unwrap();
    let db = Database::load(&tree, &cfg.version).unwrap();
    let samples = SampleAssembler::new(&db, AssembleConfig::default())
        .unwrap()
        .assemble_all()
        .unwrap();
    let source = TreeSource::new(&tree, samples);
    let out = tmp.path().join("shards");
    let splits = BTreeMap::from([(
        "all".to_string(),
        source
            .samples()
            .iter()
            .map(|s| s.scene_name.clone())
            .collect(),
    )]);
    let summary = shards::pack(&source, &splits, &out, &mut |_, _| {}).unwrap();
    assert_eq!(summary.files, 3);
    assert_eq!(summary.samples, 15);

    let read = ShardSource::open(&out, None).unwrap();
    assert_eq!(
        read.samples(),
        source.samples(),
        "identical samples from tree and shards"
    );
    let pipeline = ImagePipeline::new(ImageConfig::new(176, 64));
    for i in 0..source.samples().len() {
        for c in 0..source.samples()[i].cameras.len() {
            let a = source.jpeg(i, c).unwrap();
            let b = read.jpeg(i, c).unwrap();
            assert_eq!(a, b, "sample {i} camera {c}: JPEG bytes differ");
            let p = pipeline.sample_params(i as u64, 320, 180);
            assert_eq!(
                pipeline.process(&a, &p).unwrap(),
                pipeline.process(&b, &p).unwrap()
            );
        }
    }

    let python = oracle_python();
    let schemas = foxglove_schemas();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    let mut cmd = Command::new(python);
    cmd.arg(workspace().join("tests/oracles/mcap_validate.py"))
        .arg(&schemas)
        .args(&files);
    for t in [
        "/tf",
        "/CAM_FRONT/image_rect_compressed",
        "/CAM_BACK_LEFT/camera_info",
        "/markers/annotations",
        "/pose",
        "/momad/sample",
    ] {
        cmd.arg("--expect-topic").arg(t);
    }
    let res = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        res.status.success(),
        "mcap validation failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for l in &lines {
        assert_eq!(l["compression"], serde_json::json!(["zstd"]));
        assert_eq!(l["topics"]["/momad/sample"], 5);
        assert_eq!(l["topics"]["/CAM_FRONT/image_rect_compressed"], 5);
        assert!(
            l["validated"].as_u64().unwrap() > 5 * 14,
            "Foxglove messages validated: {l}"
        );
    }
}
