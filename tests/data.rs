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

/// Every file under `dir`, by relative path.
fn tree_bytes(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// glibc picks its `sin`/`exp`/`atan2` at run time from the CPU (FMA and AVX2 variants on
/// x86-64) and they differ in the last bit, so a world generated with them would depend on the
/// machine. Switching those variants off with a glibc tunable plays "another CPU": the world must
/// come out byte-identical. (Elsewhere than x86-64 glibc the tunable is ignored and this only
/// repeats the run.)
#[test]
fn synth_is_byte_identical_without_fma() {
    let dir = tmp_dir("data-portable");
    let mut trees = Vec::new();
    for (name, tunables) in [
        ("default", None),
        ("no-fma", Some("glibc.cpu.hwcaps=-AVX2,-FMA")),
    ] {
        let out_dir = dir.join(name);
        let mut cmd = std::process::Command::new(momad());
        cmd.args(["data", "synth", "--out"])
            .arg(&out_dir)
            .args(["--scenes", "2", "--frames-per-scene", "8", "--seed", "11"])
            .args(["--image-size", "160x90"]);
        match tunables {
            Some(t) => cmd.env("GLIBC_TUNABLES", t),
            None => cmd.env_remove("GLIBC_TUNABLES"),
        };
        let out = cmd.output().unwrap();
        assert_success(&out, &format!("data synth ({name})"));
        trees.push(tree_bytes(&out_dir));
    }
    let (a, b) = (&trees[0], &trees[1]);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    let differing: Vec<&String> = a.keys().filter(|k| a[*k] != b[*k]).collect();
    assert!(
        differing.is_empty(),
        "{} of {} files differ without FMA, e.g. {:?}",
        differing.len(),
        a.len(),
        &differing[..differing.len().min(5)]
    );
}
