//! Faults with the real binary, bounded in time: dead, stopped and lost processes, restarts,
//! two jobs at once, non-finite steps.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::util::*;

fn spawn_train(run_dir: &std::path::Path, extra: &[&str]) -> std::process::Child {
    Command::new(momad())
        .args(train_args(run_dir, extra))
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn momad train")
}

fn wait_steps(run_dir: &std::path::Path, n: usize) {
    assert!(
        wait_for(Duration::from_secs(120), || metrics(run_dir).len() >= n),
        "training did not reach step {n}"
    );
}

fn finish(child: std::process::Child, within: Duration) -> (std::process::Output, Duration) {
    let t = Instant::now();
    let pid = child.id();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let d2 = done.clone();
    let watchdog = std::thread::spawn(move || {
        let t = Instant::now();
        while t.elapsed() < within + Duration::from_secs(30) {
            if d2.load(std::sync::atomic::Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        kill(pid, "KILL");
    });
    let out = child.wait_with_output().unwrap();
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = watchdog.join();
    (out, t.elapsed())
}

#[test]
fn kill_9_of_a_worker_is_reported_and_everything_is_cleaned() {
    let _g = heavy();
    let run_dir = tmp_dir("fault-kill9");
    let child = spawn_train(&run_dir, &["--set", "train.steps=400"]);
    wait_steps(&run_dir, 2);
    let (job, pids) = latest_spawn(&run_dir).expect("spawn event");
    kill(pids[1], "KILL");
    let t_kill = Instant::now();
    let (out, _) = finish(child, Duration::from_secs(20));
    let waited = t_kill.elapsed();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("rank 1 died (signal 9) at step"), "{err}");
    assert!(
        waited < Duration::from_secs(15),
        "reported after {waited:?}"
    );
    assert!(
        pids.iter().all(|p| !alive(*p)),
        "worker processes left behind: {pids:?}"
    );
    assert!(
        shm_files(&job).is_empty(),
        "shared-memory files left: {:?}",
        shm_files(&job)
    );
    assert!(!iox_runtime_dir().join(&job).exists(), "runtime dir left");
}

#[test]
fn stopped_worker_is_detected_by_heartbeat() {
    let _g = heavy();
    let run_dir = tmp_dir("fault-sigstop");
    let child = spawn_train(&run_dir, &["--set", "train.steps=400"]);
    wait_steps(&run_dir, 2);
    let (job, pids) = latest_spawn(&run_dir).expect("spawn event");
    kill(pids[1], "STOP");
    let (out, took) = finish(child, Duration::from_secs(30));
    kill(pids[1], "CONT");
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(err.contains("rank 1 stopped responding"), "{err}");
    assert!(took < Duration::from_secs(30), "took {took:?}");
    assert!(
        wait_for(Duration::from_secs(5), || pids.iter().all(|p| !alive(*p))),
        "workers left behind"
    );
    assert!(shm_files(&job).is_empty());
}

#[test]
fn restart_from_checkpoint_finishes_with_undisturbed_parameters() {
    let _g = heavy();
    let clean = tmp_dir("fault-restart-clean");
    let steps = [
        "--set",
        "train.steps=8",
        "--set",
        "train.checkpoint_every=3",
        "--set",
        "train.max_restarts=1",
    ];
    assert_success(&train(&clean, &steps), "undisturbed run");
    let run_dir = tmp_dir("fault-restart");
    let child = spawn_train(&run_dir, &steps);
    assert!(
        wait_for(Duration::from_secs(120), || run_dir
            .join("checkpoints/step-000003")
            .exists()),
        "no checkpoint"
    );
    let (_, pids) = latest_spawn(&run_dir).expect("spawn event");
    kill(pids[0], "KILL");
    let (out, _) = finish(child, Duration::from_secs(120));
    assert_success(&out, "restarted run");
    assert!(
        stderr(&out).contains("restarting all workers from the checkpoint of step"),
        "{}",
        stderr(&out)
    );
    assert!(events(&run_dir).iter().any(|e| e["event"] == "restart"));
    assert_eq!(
        final_weights(&clean),
        final_weights(&run_dir),
        "same parameters as the undisturbed run"
    );
}

#[test]
fn two_jobs_at_once_do_not_interfere() {
    let _g = heavy();
    let solo = tmp_dir("fault-solo");
    assert_success(&train(&solo, &["--set", "train.steps=3"]), "solo");
    let a = tmp_dir("fault-pair-a");
    let b = tmp_dir("fault-pair-b");
    let ca = spawn_train(&a, &["--set", "train.steps=3"]);
    let cb = spawn_train(&b, &["--set", "train.steps=3"]);
    let (oa, _) = finish(ca, Duration::from_secs(180));
    let (ob, _) = finish(cb, Duration::from_secs(180));
    assert_success(&oa, "job a");
    assert_success(&ob, "job b");
    assert_eq!(final_weights(&a), final_weights(&solo));
    assert_eq!(final_weights(&b), final_weights(&solo));
}

#[test]
fn non_finite_steps_are_skipped_by_all_ranks_and_too_many_stop_the_run() {
    let _g = heavy();
    let ok = tmp_dir("fault-nan-skip");
    let mut cmd = Command::new(momad());
    cmd.args(train_args(
        &ok,
        &[
            "--set",
            "train.steps=4",
            "--set",
            "train.checkpoint_every=1",
            "--set",
            "train.keep_checkpoints=10",
        ],
    ))
    .current_dir(root())
    .env("MOMAD_INJECT_NONFINITE", "2:1");
    let out = cmd.output().unwrap();
    assert_success(&out, "one NaN step");
    // The skipped step changed nothing: weights and both optimiser groups' moments are the
    // bytes of the step before; the next step does change them.
    let ckpt = |step: u64, file: &str| {
        std::fs::read(ok.join(format!("checkpoints/step-{step:06}/{file}"))).unwrap()
    };
    for file in [
        "model.safetensors",
        "optimizer-backbone.bin",
        "optimizer-rest.bin",
    ] {
        assert!(
            ckpt(1, file) == ckpt(2, file),
            "{file} changed in the skipped step"
        );
        assert!(
            ckpt(2, file) != ckpt(3, file),
            "{file} did not change in step 3"
        );
    }
    let m = metrics(&ok);
    let skipped: Vec<bool> = m.iter().map(|l| l["skipped"].as_bool().unwrap()).collect();
    assert_eq!(
        skipped,
        vec![false, true, false, false],
        "step 2 is skipped on every rank"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("1 skipped"));

    let bad = tmp_dir("fault-nan-stop");
    let mut cmd = Command::new(momad());
    cmd.args(train_args(
        &bad,
        &[
            "--set",
            "train.steps=6",
            "--set",
            "train.max_consecutive_nonfinite=2",
        ],
    ))
    .current_dir(root())
    .env("MOMAD_INJECT_NONFINITE", "2:0,3:0");
    let out = cmd.output().unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("2 consecutive steps had a non-finite loss or gradient (last on rank(s) [0])"),
        "{err}"
    );
}
