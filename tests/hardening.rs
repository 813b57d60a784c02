//! Runtime hardening with the real binary: the coordinator as PID 1 of a PID namespace, its
//! death taking the workers and their shared memory down, stops on SIGINT / SIGTERM agreed by
//! all ranks at any moment, the step watchdog naming a hung rank, the run-directory lock, and
//! resuming past a corrupt newest checkpoint.

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::util::*;

fn spawn(args: &[String], envs: &[(&str, &str)]) -> std::process::Child {
    let mut cmd = Command::new(momad());
    cmd.args(args)
        .envs(envs.iter().copied())
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // As in an interactive shell: a suite started in the background by a non-interactive shell
    // inherits SIGINT ignored, and a signal before momad installs its handlers would be lost.
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        use std::os::unix::process::CommandExt;
        cmd.pre_exec(|| {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            libc::signal(libc::SIGTERM, libc::SIG_DFL);
            Ok(())
        });
    }
    cmd.spawn().expect("spawn momad")
}

/// Waits for a child with a watchdog: past `within` it is killed and the test fails with its
/// stderr, instead of hanging the suite.
fn wait_bounded(child: std::process::Child, within: Duration) -> (std::process::Output, Duration) {
    let t = Instant::now();
    let out = wait_with_watchdog(child, within, "(spawned)");
    (out, t.elapsed())
}

/// `momad train` (the small config plus `extra`) in a private mount namespace after the shell
/// command `mount`, then `after` (the exit status stays train's).
fn train_in_mount_namespace(
    mount: &str,
    run_dir: &Path,
    extra: &[&str],
    after: &str,
) -> std::process::Output {
    let mut cmd = format!("{mount} && '{}'", momad().display());
    for a in train_args(run_dir, extra) {
        cmd.push_str(&format!(" '{a}'"));
    }
    let after = if after.is_empty() { "true" } else { after };
    cmd.push_str(&format!("; rc=$?; {after}; exit $rc"));
    let child = Command::new("unshare")
        .args(["--mount", "sh", "-c", &cmd])
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_bounded(child, Duration::from_secs(180)).0
}

/// Host pids of live processes whose command line contains every one of `parts`.
fn pids_with_args(parts: &[&str]) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = raw
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).to_string())
            .collect();
        if parts.iter().all(|p| args.iter().any(|a| a == p)) && alive(pid) {
            out.push(pid);
        }
    }
    out
}

fn workers_of(run_dir: &Path) -> Vec<u32> {
    pids_with_args(&["worker", "--run-dir", run_dir.to_str().unwrap()])
}

fn checkpoint_steps(run_dir: &Path) -> Vec<u64> {
    let mut v: Vec<u64> = std::fs::read_dir(run_dir.join("checkpoints"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.strip_prefix("step-")?.parse().ok())
        .collect();
    v.sort();
    v
}

/// Whether a PID namespace can be created here (root, or user namespaces allowed).
fn pid_namespaces_work() -> bool {
    Command::new("unshare")
        .args(["--pid", "--fork", "--mount-proc", "true"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn coordinator_as_pid_1_trains_and_its_death_takes_the_workers() {
    let _g = heavy();
    assert!(
        pid_namespaces_work(),
        "`unshare --pid --fork --mount-proc` does not work here (needs root); CI runs as root"
    );
    let run_dir = tmp_dir("pid1-finish");
    let mut args: Vec<String> = ["--pid", "--fork", "--mount-proc"]
        .map(String::from)
        .to_vec();
    args.push(momad().display().to_string());
    args.extend(train_args(&run_dir, &["--set", "train.steps=6"]));
    let child = Command::new("unshare")
        .args(&args)
        .current_dir(root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (out, _) = wait_bounded(child, Duration::from_secs(120));
    assert_success(&out, "momad train as PID 1");
    assert_eq!(metrics(&run_dir).len(), 6);

    // kill -9 of the PID-1 coordinator: nothing of the job survives it.
    let run_dir = tmp_dir("pid1-kill");
    let mut args: Vec<String> = ["--pid", "--fork", "--mount-proc"]
        .map(String::from)
        .to_vec();
    args.push(momad().display().to_string());
    args.extend(train_args(&run_dir, &["--set", "train.steps=400"]));
    let mut child = Command::new("unshare")
        .args(&args)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    assert!(
        wait_for(Duration::from_secs(120), || metrics(&run_dir).len() >= 2),
        "training as PID 1 did not reach step 2"
    );
    let coordinator = pids_with_args(&["train", "--run-dir", run_dir.to_str().unwrap()])
        .into_iter()
        .find(|p| *p != child.id())
        .expect("the coordinator's host pid");
    let workers = workers_of(&run_dir);
    assert_eq!(workers.len(), 2, "{workers:?}");
    kill(coordinator, "KILL");
    assert!(
        wait_for(Duration::from_secs(2), || workers
            .iter()
            .all(|p| !alive(*p))),
        "workers still running 2 s after the PID-1 coordinator died"
    );
    let _ = child.wait();
}

#[test]
fn coordinator_kill_9_takes_its_workers_and_their_shared_memory_down() {
    let _g = heavy();
    let run_dir = tmp_dir("coordinator-kill9");
    let mut child = spawn(&train_args(&run_dir, &["--set", "train.steps=400"]), &[]);
    assert!(wait_for(Duration::from_secs(120), || metrics(&run_dir)
        .len()
        >= 2));
    let (job, pids) = latest_spawn(&run_dir).expect("spawn event");
    assert!(
        !shm_files(&job).is_empty(),
        "the job has no shm files to check"
    );
    kill(child.id(), "KILL");
    let _ = child.wait();
    let t = Instant::now();
    assert!(
        wait_for(Duration::from_secs(2), || pids.iter().all(|p| !alive(*p))),
        "workers still running 2 s after the coordinator died"
    );
    let gone = t.elapsed();
    assert!(
        wait_for(Duration::from_secs(10), || shm_files(&job).is_empty()
            && !iox_runtime_dir().join(&job).exists()),
        "the job's files are left 10 s after its coordinator died: {:?}",
        shm_files(&job)
    );
    eprintln!("workers gone {gone:?} after the coordinator's kill -9");
}

/// When [`stop_once`] sends its signal.
#[derive(Clone, Copy)]
enum When {
    /// This long after the launch (from before the workers are up to well into the run).
    After(Duration),
    /// As soon as `metrics.jsonl` holds this many steps (lands mid-run however fast the machine).
    AtStep(usize),
}

/// One run stopped by `signal` at `when`: it must exit within a few seconds with the signal's
/// code and a checkpoint at the last step it reported, or have finished.
fn stop_once(name: &str, signal: &str, when: When, steps: u64) -> Option<u64> {
    let run_dir = tmp_dir(name);
    let child = spawn(
        &train_args(
            &run_dir,
            &[
                "--set",
                &format!("train.steps={steps}"),
                "--set",
                "train.checkpoint_every=1000",
                "--set",
                "train.max_restarts=2",
            ],
        ),
        &[],
    );
    let pid = child.id();
    match when {
        When::After(delay) => std::thread::sleep(delay),
        When::AtStep(n) => assert!(
            wait_for(Duration::from_secs(180), || metrics(&run_dir).len() >= n),
            "{name}: step {n} not reached"
        ),
    }
    kill(pid, signal);
    let t = Instant::now();
    let (out, _) = wait_bounded(child, Duration::from_secs(60));
    let took = t.elapsed();
    let err = stderr(&out);
    let done = metrics(&run_dir).len() as u64;
    let events = events(&run_dir);
    assert!(
        !events.iter().any(|e| e["event"] == "restart"),
        "a stop was restarted: {err}"
    );
    if out.status.success() {
        assert_eq!(done, steps, "exit 0 without finishing: {err}");
        return None;
    }
    if out.status.signal().is_some() {
        // Before training began (config and data checks) a signal has its default action;
        // then nothing may have started.
        assert_eq!(done, 0, "{name}: killed by the signal mid-run: {err}");
        assert!(workers_of(&run_dir).is_empty());
        return Some(0);
    }
    let code = if signal == "INT" { 130 } else { 143 };
    assert_eq!(out.status.code(), Some(code), "{name}: {err}");
    assert!(
        err.contains(&format!("interrupted by SIG{signal}")),
        "{err}"
    );
    assert!(
        took < Duration::from_secs(20),
        "{name}: stopping took {took:?}"
    );
    let ckpts = checkpoint_steps(&run_dir);
    if done == 0 {
        assert!(ckpts.is_empty(), "{name}: {ckpts:?}");
    } else {
        assert_eq!(
            ckpts,
            vec![done],
            "{name}: the stop checkpoint is not at the last reported step\n{err}"
        );
        assert!(err.contains("checkpoint"), "{err}");
    }
    // Every rank exited at the same agreed step; nothing is left running.
    assert!(workers_of(&run_dir).is_empty());
    Some(done)
}

#[test]
fn sigint_and_sigterm_stop_every_rank_at_one_step_with_a_checkpoint() {
    let _g = heavy();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut stopped_at = Vec::new();
    for i in 0..10 {
        // From before the workers are up to well into the run.
        let delay = Duration::from_millis(if i == 0 {
            50
        } else {
            rng.random_range(200..9000)
        });
        let signal = if i % 3 == 2 { "TERM" } else { "INT" };
        stopped_at.push(stop_once(
            &format!("stop-{i}"),
            signal,
            When::After(delay),
            400,
        ));
    }
    eprintln!("stopped at steps {stopped_at:?}");
    assert!(
        stopped_at.iter().flatten().filter(|s| **s > 0).count() >= 5,
        "too few stops landed mid-run to test anything: {stopped_at:?}"
    );

    // A stop checkpoint resumes like any other: stop at some step, resume, compare with an
    // uninterrupted run. The signal goes out once step 3 is reported (a fixed delay landed
    // before the first step or after the last one on a machine of another speed).
    let steps = 12u64;
    let clean = tmp_dir("stop-clean");
    assert_success(
        &train(&clean, &["--set", &format!("train.steps={steps}")]),
        "clean run",
    );
    let mut resumed_dir = None;
    for attempt in 0..5 {
        let name = format!("stop-resume-{attempt}");
        if let Some(s) = stop_once(&name, "INT", When::AtStep(3), steps)
            && s > 0
            && s < steps
        {
            resumed_dir = Some(root().join("target/e2e").join(&name));
            break;
        }
    }
    let dir: PathBuf = resumed_dir.expect("no stop landed mid-run in 5 attempts");
    let out = run(&["train", "--resume", dir.to_str().unwrap(), "--no-progress"]);
    assert_success(&out, "resume after a stop");
    assert_eq!(
        final_weights(&dir),
        final_weights(&clean),
        "resuming from a stop checkpoint changed the parameters"
    );
}

#[test]
fn a_hung_rank_is_named_by_the_step_watchdog() {
    let _g = heavy();
    for (world, rank) in [(2usize, 1usize), (1, 0)] {
        let run_dir = tmp_dir(&format!("hang-ws{world}"));
        let t = Instant::now();
        let child = spawn(
            &train_args(
                &run_dir,
                &[
                    "--set",
                    "train.steps=400",
                    "--set",
                    &format!("train.world_size={world}"),
                    "--set",
                    "comm.step_timeout_s=4",
                ],
            ),
            &[("MOMAD_INJECT_HANG", &format!("3:{rank}"))],
        );
        let (out, _) = wait_bounded(child, Duration::from_secs(50));
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains(&format!("rank {rank} is computing in step 3"))
                && err.contains(&format!("rank-{rank}.log")),
            "{err}"
        );
        if world == 2 {
            assert!(
                !err.contains("rank 0 is"),
                "the waiting rank was blamed: {err}"
            );
        }
        assert!(
            t.elapsed() < Duration::from_secs(45),
            "the hang was noticed after {:?}",
            t.elapsed()
        );
        assert!(
            workers_of(&run_dir).is_empty(),
            "a hung worker was left running"
        );
    }
}

#[test]
fn a_second_coordinator_on_the_same_run_dir_is_refused() {
    let _g = heavy();
    let run_dir = tmp_dir("run-lock");
    let first = spawn(&train_args(&run_dir, &["--set", "train.steps=400"]), &[]);
    assert!(wait_for(Duration::from_secs(120), || metrics(&run_dir)
        .len()
        >= 1));
    let inputs = ["config.toml", "plan.json", "worker.json"]
        .map(|f| std::fs::read(run_dir.join(f)).unwrap());
    let t = Instant::now();
    let second = run(&[
        "train",
        "--resume",
        run_dir.to_str().unwrap(),
        "--no-progress",
    ]);
    let err = stderr(&second);
    assert_eq!(second.status.code(), Some(1), "{err}");
    assert!(
        err.contains("is in use by another `momad train`")
            && err.contains(&format!("pid {}", first.id())),
        "{err}"
    );
    assert!(t.elapsed() < Duration::from_secs(10), "{:?}", t.elapsed());
    let after = ["config.toml", "plan.json", "worker.json"]
        .map(|f| std::fs::read(run_dir.join(f)).unwrap());
    assert!(
        inputs == after,
        "the refused coordinator rewrote the run's inputs"
    );
    kill(first.id(), "INT");
    let (out, _) = wait_bounded(first, Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(130), "{}", stderr(&out));
    // The lock died with its holder: the run resumes.
    let out = run(&[
        "train",
        "--resume",
        run_dir.to_str().unwrap(),
        "--no-progress",
        "--stop-after",
        &(metrics(&run_dir).len() + 1).to_string(),
    ]);
    assert_success(&out, "resume after the first coordinator ended");
}

#[test]
fn a_corrupt_newest_checkpoint_is_skipped_on_resume() {
    let _g = heavy();
    let steps = [
        "--set",
        "train.steps=16",
        "--set",
        "train.checkpoint_every=4",
    ];
    let clean = tmp_dir("corrupt-clean");
    assert_success(&train(&clean, &steps), "clean run");
    let run_dir = tmp_dir("corrupt-resume");
    let mut args = steps.to_vec();
    args.extend(["--stop-after", "12"]);
    assert_success(&train(&run_dir, &args), "first part");
    assert_eq!(checkpoint_steps(&run_dir), vec![4, 8, 12]);
    let newest = run_dir.join("checkpoints/step-000012/model.safetensors");
    let len = std::fs::metadata(&newest).unwrap().len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&newest)
        .unwrap()
        .set_len(len / 2)
        .unwrap();
    let out = run(&[
        "train",
        "--resume",
        run_dir.to_str().unwrap(),
        "--no-progress",
    ]);
    assert_success(&out, "resume past a truncated checkpoint");
    let err = stderr(&out);
    assert!(
        err.contains("warning") && err.contains("step-000012/model.safetensors"),
        "no warning naming the bad file: {err}"
    );
    assert!(
        err.contains("resuming from the checkpoint of step 8"),
        "{err}"
    );
    assert_eq!(
        final_weights(&run_dir),
        final_weights(&clean),
        "the run resumed from step 8 differs from an uninterrupted one"
    );

    // With every checkpoint damaged, resuming fails and names them.
    for s in checkpoint_steps(&run_dir) {
        let f = run_dir.join(format!("checkpoints/step-{s:06}/model.safetensors"));
        std::fs::write(&f, b"not safetensors").unwrap();
    }
    let out = run(&[
        "train",
        "--resume",
        run_dir.to_str().unwrap(),
        "--no-progress",
    ]);
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(err.contains("no usable checkpoint"), "{err}");
}

#[test]
fn each_user_gets_a_private_iceoryx2_directory() {
    let _g = heavy();
    let uid = 4243u32;
    let theirs = PathBuf::from(format!("/tmp/momad-iox2-{uid}"));
    let _ = std::fs::remove_dir_all(&theirs);
    // Everything the second user runs lives in a world-readable sandbox: the checkout itself may
    // sit below a directory only root can enter (e.g. /root).
    let sandbox = PathBuf::from(format!("/tmp/momad-uid-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&sandbox);
    std::fs::create_dir_all(&sandbox).unwrap();
    let sh = |cmd: &str| {
        let st = Command::new("sh").args(["-c", cmd]).status().unwrap();
        assert!(st.success(), "{cmd}");
    };
    sh(&format!(
        "cp '{}' '{s}/momad' && cp -r '{}' '{s}/configs' && cp -r '{}' '{s}/data' && chmod -R a+rwX '{s}'",
        momad().display(),
        root().join("configs").display(),
        small_data().display(),
        s = sandbox.display()
    ));
    let as_other_user = || {
        let mut args: Vec<String> = [
            format!("--reuid={uid}"),
            format!("--regid={uid}"),
            "--clear-groups".into(),
            sandbox.join("momad").display().to_string(),
            "train".into(),
            "--config".into(),
            "configs/synth-tiny/stage1.toml".into(),
            "--run-dir".into(),
            sandbox.join("run").display().to_string(),
            "--no-progress".into(),
        ]
        .to_vec();
        for set in [
            format!("data.root={}", sandbox.join("data").display()),
            "data.synth.generate_if_missing=false".into(),
            "comm.heartbeat_timeout_s=4".into(),
            "train.steps=3".into(),
        ] {
            args.push("--set".into());
            args.push(set);
        }
        let child = Command::new("setpriv")
            .args(&args)
            .env_remove("XDG_RUNTIME_DIR")
            .current_dir(&sandbox)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_bounded(child, Duration::from_secs(120)).0
    };
    // A directory another user (root here) planted where this user's jobs live is refused.
    std::fs::create_dir_all(&theirs).unwrap();
    let out = as_other_user();
    let err = stderr(&out);
    assert!(!out.status.success());
    assert!(
        err.contains(&format!("{} belongs to uid 0", theirs.display())),
        "{err}"
    );
    std::fs::remove_dir_all(&theirs).unwrap();
    let _ = std::fs::remove_dir_all(sandbox.join("run"));
    // With its own directory free, the second user trains beside root's jobs.
    let out = as_other_user();
    assert_success(&out, "momad train as a second user");
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(&theirs).unwrap();
    assert_eq!((meta.uid(), meta.mode() & 0o777), (uid, 0o700));
    std::fs::remove_dir_all(&sandbox).unwrap();
    let _ = std::fs::remove_dir_all(&theirs);
}

#[test]
fn a_too_small_dev_shm_is_an_error_naming_the_size_and_the_fix() {
    let _g = heavy();
    let run_dir = tmp_dir("small-shm");
    let out = train_in_mount_namespace(
        "mount -t tmpfs -o size=8m tmpfs /dev/shm",
        &run_dir,
        &["--set", "train.steps=3"],
        "",
    );
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/dev/shm has ")
            && err.contains("MiB free, but this job's all-reduce segments need 58 MiB")
            && err.contains("--shm-size="),
        "{err}"
    );
    assert!(!err.contains("signal 7"), "a worker died of SIGBUS: {err}");
}

#[test]
fn a_full_disk_while_checkpointing_names_the_file_and_keeps_the_previous_checkpoint() {
    let _g = heavy();
    let outside = tmp_dir("full-disk");
    let small = outside.join("tmpfs");
    std::fs::create_dir_all(&small).unwrap();
    // One tiny checkpoint is about 20 MB (weights + two AdamW moments): the second does not fit.
    let run_dir = small.join("run");
    let copy = outside.join("copy");
    let out = train_in_mount_namespace(
        &format!("mount -t tmpfs -o size=32m tmpfs '{}'", small.display()),
        &run_dir,
        &[
            "--set",
            "train.steps=8",
            "--set",
            "train.checkpoint_every=2",
        ],
        &format!("cp -r '{}' '{}'", run_dir.display(), copy.display()),
    );
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("No space left on device") && err.contains("/checkpoints/.tmp-step-000004-"),
        "the error does not name the file: {err}"
    );
    assert_eq!(checkpoint_steps(&copy), vec![2], "{err}");
    // The previous checkpoint is complete: the run resumes from it (on a disk with room; the
    // half-written temporary folder is swept when the next checkpoint begins).
    let out = run(&[
        "train",
        "--resume",
        copy.to_str().unwrap(),
        "--no-progress",
        "--stop-after",
        "3",
    ]);
    assert_success(
        &out,
        "resume from the checkpoint written before the disk filled",
    );
    assert!(
        checkpoint_steps(&copy).contains(&3),
        "{:?}",
        checkpoint_steps(&copy)
    );
}
