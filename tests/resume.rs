//! Stop and resume.

use crate::util::*;

/// 2k steps straight vs k steps, stop, resume, k steps ⇒ identical parameter bytes.
#[test]
fn stop_and_resume_is_bit_identical() {
    let _g = heavy();
    let straight = tmp_dir("resume-straight");
    let paused = tmp_dir("resume-paused");
    let steps = [
        "--set",
        "train.steps=6",
        "--set",
        "train.checkpoint_every=4",
    ];
    assert_success(&train(&straight, &steps), "straight");
    assert_success(
        &train(
            &paused,
            &[steps.as_slice(), &["--stop-after", "3"]].concat(),
        ),
        "first half",
    );
    assert!(
        paused.join("checkpoints/step-000003").exists(),
        "stopping writes a checkpoint"
    );
    assert_eq!(metrics(&paused).len(), 3);
    let out = run(&[
        "train",
        "--resume",
        paused.to_str().unwrap(),
        "--no-progress",
    ]);
    assert_success(&out, "resume");
    assert_eq!(
        final_weights(&straight),
        final_weights(&paused),
        "resumed run is bit-identical"
    );
    let a: Vec<_> = metrics(&straight)
        .iter()
        .map(|m| m["loss"].as_f64().unwrap())
        .collect();
    let b: Vec<_> = metrics(&paused)
        .iter()
        .map(|m| m["loss"].as_f64().unwrap())
        .collect();
    assert_eq!(a, b, "the metrics log continues where it stopped");
    // Resuming a finished run is a no-op that keeps the result.
    let again = run(&[
        "train",
        "--resume",
        paused.to_str().unwrap(),
        "--no-progress",
    ]);
    assert_success(&again, "resume finished");
    assert_eq!(final_weights(&straight), final_weights(&paused));
}
