//! End-to-end use of the reader's public API on fixture trees of each version folder: check →
//! load → splits → assemble → Turning split file → inspect table.

use momad_testkit::fixture;

use momad_dataloader::assemble::{AssembleConfig, SampleAssembler};
use momad_dataloader::check::check_tree;
use momad_dataloader::classes::{Command, MapClass};
use momad_dataloader::inspect::DatasetStats;
use momad_dataloader::nuscenes::{Database, Splits};
use momad_dataloader::turning::{DEFAULT_TURNING_THRESHOLD_M, TurningSplit};

fn tree(version: &str) -> (tempfile::TempDir, fixture::TreeSpec) {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = fixture::TreeSpec::two_scenes();
    spec.version = version.to_owned();
    spec.scenes[1].yaw_rate = 0.4; // scene-0103 turns left hard enough for the Turning split
    spec.scenes[1].n_samples = 9;
    spec.write(dir.path()).unwrap();
    (dir, spec)
}

#[test]
fn every_version_folder_reads_identically() {
    for (version, official) in [
        ("v1.0-mini", vec!["mini_train", "mini_val"]),
        (
            "v1.0-trainval",
            vec!["train", "val", "train_detect", "train_track"],
        ),
        ("v1.0-test", vec!["test"]),
    ] {
        let (dir, _) = tree(version);
        let problems = check_tree(dir.path(), version);
        assert!(problems.is_empty(), "{version}: {problems:#?}");
        let db = Database::load(dir.path(), version).unwrap();
        assert_eq!(db.version(), version);
        assert_eq!(db.sample.len(), 14);
        let splits = Splits::load(dir.path(), version).unwrap();
        let mut names = official.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        names.push("synth_all".into());
        assert_eq!(splits.names(), names, "{version}");
        let samples = SampleAssembler::new(&db, AssembleConfig::default())
            .unwrap()
            .assemble_split("synth_all")
            .unwrap();
        assert_eq!(samples.len(), 14);
    }
}

#[test]
fn assemble_turning_and_inspect() {
    let (dir, _) = tree("v1.0-mini");
    let db = Database::load(dir.path(), "v1.0-mini").unwrap();
    let asm = SampleAssembler::new(&db, AssembleConfig::default()).unwrap();
    let samples = asm.assemble_all().unwrap();
    assert!(
        samples
            .windows(2)
            .all(|w| w[0].timestamp_us <= w[1].timestamp_us)
    );
    let turn = samples
        .iter()
        .find(|s| s.token == "scene-0103-sample-0")
        .unwrap();
    assert_eq!(turn.command, Command::Left);
    assert!(
        samples
            .iter()
            .filter(|s| s.scene_name == "scene-0061")
            .all(|s| s.command == Command::Straight)
    );
    assert!(
        turn.map
            .iter()
            .any(|e| e.class == MapClass::PedCrossing && e.closed)
    );

    let split = TurningSplit::compute(&samples, DEFAULT_TURNING_THRESHOLD_M);
    assert_eq!(split.scenes, vec!["scene-0103"]);
    assert_eq!(split.samples, 9);
    let out = dir.path().join("turning.json");
    split.write(&out).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(
        (
            v["threshold_m"].as_f64(),
            v["unit"].as_str(),
            v["samples"].as_u64()
        ),
        (Some(2.5), Some("m"), Some(9))
    );

    let stats = DatasetStats::compute(&db, &samples, DEFAULT_TURNING_THRESHOLD_M).unwrap();
    let text = stats.to_string();
    assert!(
        text.contains("nuScenes v1.0-mini: 2 scenes, 14 samples"),
        "{text}"
    );
    assert!((stats.turning_share() - 9.0 / 14.0).abs() < 1e-12);
    assert_eq!(stats.command_histogram.iter().sum::<usize>(), 14);
}
