//! Dataset commands on good and broken trees.

use crate::util::*;

#[test]
fn check_lists_every_problem_naming_file_and_token() {
    let src = small_data();
    let dir = tmp_dir("data-broken");
    let copy = std::process::Command::new("cp")
        .arg("-r")
        .arg(&src)
        .arg(dir.join("tree"))
        .status()
        .unwrap();
    assert!(copy.success());
    let tree = dir.join("tree");
    let out = run(&["data", "check", tree.to_str().unwrap()]);
    assert_success(&out, "check of a good tree");
    // Corrupt one JPEG and truncate one table.
    let cams = tree.join("samples/CAM_FRONT");
    let jpg = std::fs::read_dir(&cams)
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path();
    std::fs::write(&jpg, b"\xff\xd8garbage").unwrap();
    let ann = tree.join("v1.0-mini/instance.json");
    let text = std::fs::read_to_string(&ann).unwrap();
    std::fs::write(&ann, &text[..text.len() / 2]).unwrap();
    let out = run(&["data", "check", tree.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        report.contains(jpg.file_name().unwrap().to_str().unwrap()),
        "{report}"
    );
    assert!(report.contains("instance.json"), "{report}");
    // Training on the broken tree fails with a message naming the file.
    let run_dir = tmp_dir("data-broken-train");
    let out = run(&[
        "train",
        "--config",
        "configs/synth-tiny/stage1.toml",
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--set",
        &format!("data.root={}", tree.display()),
        "--set",
        "train.steps=1",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("instance.json"), "{}", stderr(&out));
}

#[test]
fn pack_and_train_from_shards() {
    let _g = heavy();
    let src = small_data();
    let dir = tmp_dir("data-shards");
    let shards = dir.join("shards");
    let out = run(&[
        "data",
        "pack",
        src.to_str().unwrap(),
        "--out",
        shards.to_str().unwrap(),
    ]);
    assert_success(&out, "pack");
    let tree_run = tmp_dir("data-shards-tree-run");
    let shard_run = dir.join("run");
    assert_success(
        &train(&tree_run, &["--set", "train.steps=2"]),
        "train from tree",
    );
    assert_success(
        &train(
            &shard_run,
            &[
                "--set",
                "train.steps=2",
                "--set",
                &format!("data.root={}", shards.display()),
                "--set",
                "data.source=shards",
            ],
        ),
        "train from shards",
    );
    assert_eq!(
        final_weights(&tree_run),
        final_weights(&shard_run),
        "shards yield identical training"
    );
}
