//! Bad configs and arguments fail with exit code 2 and a message naming the key.

use crate::util::*;

#[test]
fn unknown_key_in_set_names_it_with_a_suggestion() {
    let out = run(&[
        "train",
        "--config",
        "configs/synth-tiny/stage1.toml",
        "--set",
        "train.stpes=3",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(
        err.contains("unknown key `train.stpes`; did you mean `train.steps`?"),
        "{err}"
    );
}

#[test]
fn unknown_key_in_a_file_names_file_and_line() {
    let dir = tmp_dir("cfg-unknown");
    let p = dir.join("bad.toml");
    std::fs::write(
        &p,
        format!(
            "extends = \"{}\"\n[model]\nembed_dim = 64\n",
            root().join("configs/synth-tiny/stage1.toml").display()
        ),
    )
    .unwrap();
    let out = run(&["train", "--config", p.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr(&out);
    assert!(err.contains("bad.toml:3"), "{err}");
    assert!(
        err.contains("unknown key `model.embed_dim`; did you mean `model.embed_dims`?"),
        "{err}"
    );
}

#[test]
fn bad_value_and_missing_file() {
    let out = run(&[
        "train",
        "--config",
        "configs/synth-tiny/stage1.toml",
        "--set",
        "train.world_size=0",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("train.world_size must be in 1..=64, got 0"),
        "{}",
        stderr(&out)
    );
    let out = run(&["train", "--config", "configs/nope.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("cannot read config configs/nope.toml"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn existing_run_dir_is_not_overwritten() {
    let _g = heavy();
    let dir = tmp_dir("cfg-existing");
    assert_success(&train(&dir, &["--set", "train.steps=1"]), "first run");
    let before = final_weights(&dir);
    let out = train(&dir, &["--set", "train.steps=1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("already holds a run"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        final_weights(&dir),
        before,
        "nothing already written is lost"
    );
}

/// A backend this build lacks is refused before anything runs: exit 2, the key and the cargo
/// feature named, no run directory written.
#[cfg(not(feature = "wgpu"))]
#[test]
fn device_not_compiled_in_names_the_feature_before_any_worker_starts() {
    let dir = tmp_dir("cfg-device");
    let run_dir = dir.join("run");
    let out = run(&[
        "train",
        "--config",
        "configs/synth-tiny/stage1.toml",
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--set",
        "train.device=wgpu",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("train.device") && err.contains("`wgpu` cargo feature"),
        "{err}"
    );
    assert!(!run_dir.exists(), "a run directory was written");
    let out = run(&["bench", "model", "--device", "flex,wgpu"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("`wgpu` cargo feature"),
        "{}",
        stderr(&out)
    );
    let out = run(&[
        "train",
        "--config",
        "configs/synth-tiny/stage1.toml",
        "--set",
        "train.device=gpu",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("train.device"), "{}", stderr(&out));
}
