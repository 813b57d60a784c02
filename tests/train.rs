//! Multi-process training: determinism, data-parallel equivalence, run directory contents.

use crate::util::*;

#[test]
fn same_seed_gives_bit_identical_parameters_and_run_dir_is_complete() {
    let _g = heavy();
    let a = tmp_dir("train-seed-a");
    let b = tmp_dir("train-seed-b");
    let args = [
        "--set",
        "train.steps=4",
        "--set",
        "train.checkpoint_every=2",
        "--set",
        "train.keep_checkpoints=1",
    ];
    assert_success(&train(&a, &args), "run a");
    assert_success(&train(&b, &args), "run b");
    assert_eq!(
        final_weights(&a),
        final_weights(&b),
        "same config + seed ⇒ bit-identical weights"
    );
    // Run directory contract: metrics.jsonl (step, loss), checkpoints/ (last K kept), config.
    let m = metrics(&a);
    assert_eq!(m.len(), 4);
    for (i, line) in m.iter().enumerate() {
        assert_eq!(line["step"].as_u64(), Some(i as u64 + 1));
        assert!(line["loss"].as_f64().unwrap().is_finite());
        assert!(line["det_loss_cls_0"].is_number() && line["allreduce_ms"].is_number());
    }
    let ckpts: Vec<_> = std::fs::read_dir(a.join("checkpoints"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(
        ckpts.len(),
        1,
        "keep_checkpoints = 1 keeps only the newest: {ckpts:?}"
    );
    assert!(a.join("checkpoints/step-000004/model.safetensors").exists());
    assert!(a.join("config.toml").exists() && a.join("plan.json").exists());
    // A different seed changes the result (the comparison above can fail).
    let c = tmp_dir("train-seed-c");
    assert_success(
        &train(&c, &[args.as_slice(), &["--set", "train.seed=1"]].concat()),
        "run c",
    );
    assert_ne!(final_weights(&a), final_weights(&c));
}

/// `world_size = 2, batch = 1` and `world_size = 1, batch = 2` train on the same frames with
/// GroupNorm, so they differ only by floating-point summation order. AdamW normalises each
/// update to about `lr` in magnitude, so a parameter whose true gradient is zero (e.g. the
/// attention key biases, to which softmax is invariant) can take lr-sized steps driven by
/// rounding noise in either run: the bound on any parameter is `2·Σ lr_t`. Everything else must
/// agree to 1e-5, and the losses to 1e-4 (relative).
#[test]
fn two_workers_match_one_worker_with_double_batch() {
    let _g = heavy();
    let a = tmp_dir("train-eq-ws2");
    let b = tmp_dir("train-eq-ws1");
    let steps = ["--set", "train.steps=4"];
    assert_success(
        &train(
            &a,
            &[
                steps.as_slice(),
                &["--world-size", "2", "--set", "train.batch=1"],
            ]
            .concat(),
        ),
        "ws2 b1",
    );
    assert_success(
        &train(
            &b,
            &[
                steps.as_slice(),
                &["--world-size", "1", "--set", "train.batch=2"],
            ]
            .concat(),
        ),
        "ws1 b2",
    );
    assert_data_parallel_equivalent(&a, &b, 4);
}
