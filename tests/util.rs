//! Shared helpers: the binary, temporary run directories, a small synthetic dataset generated
//! once per test run, and a lock that keeps training tests from competing for the two cores.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// The `momad` binary under test.
pub fn momad() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_momad"))
}

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Serialises tests that train (they use every core and time out otherwise).
pub fn heavy() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// A fresh directory under `target/e2e/<name>`.
pub fn tmp_dir(name: &str) -> PathBuf {
    let d = root().join("target").join("e2e").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A synthetic world of `scenes × frames` keyframes under `target/e2e-data/<name>`, generated
/// unless a complete one is already there.
pub fn synth_data(name: &str, scenes: usize, frames: usize) -> PathBuf {
    let dir = root().join("target").join("e2e-data").join(name);
    if !dir.join(".momad_synth").exists() || !dir.join("v1.0-mini").join("sample.json").exists() {
        let _ = std::fs::remove_dir_all(&dir);
        let (scenes, frames) = (scenes.to_string(), frames.to_string());
        let out = run(&[
            "data",
            "synth",
            "--out",
            dir.to_str().unwrap(),
            "--scenes",
            &scenes,
            "--frames-per-scene",
            &frames,
        ]);
        assert_success(&out, "data synth");
    }
    dir
}

/// The small synthetic dataset shared by the training tests (6 scenes × 12 keyframes),
/// generated on first use.
pub fn small_data() -> PathBuf {
    static DATA: OnceLock<PathBuf> = OnceLock::new();
    DATA.get_or_init(|| synth_data("synth-small", 6, 12))
        .clone()
}

/// `--set` arguments that point a tiny synthetic config at [`small_data`], with fast supervision.
pub fn small_sets() -> Vec<String> {
    let data = small_data();
    vec![
        format!("data.root={}", data.display()),
        "data.synth.generate_if_missing=false".into(),
        "comm.heartbeat_timeout_s=4".into(),
        "comm.collective_timeout_s=60".into(),
    ]
}

/// Runs `momad args…` to completion.
pub fn run(args: &[&str]) -> Output {
    let child = Command::new(momad())
        .args(args)
        .current_dir(root())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("cannot run momad");
    wait_with_watchdog(child, RUN_LIMIT, &args.join(" "))
}

/// Longest any single `momad` command of the suite may run before it is killed and the test
/// fails with its stderr (a hang must not run into CI's limit).
pub const RUN_LIMIT: Duration = Duration::from_secs(15 * 60);

/// Waits for `child`; past `limit` it is killed and the test fails with its stderr.
pub fn wait_with_watchdog(child: std::process::Child, limit: Duration, what: &str) -> Output {
    let pid = child.id();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let d2 = done.clone();
    let watchdog = std::thread::spawn(move || {
        let t = Instant::now();
        while t.elapsed() < limit {
            if d2.load(std::sync::atomic::Ordering::Relaxed) {
                return false;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        kill(pid, "KILL");
        true
    });
    let out = child.wait_with_output().expect("wait for momad");
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let killed = watchdog.join().unwrap_or(true);
    assert!(
        !killed,
        "`momad {what}` still running after {limit:?}; killed. stderr:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `momad train` on the stage-1 tiny config, pointed at [`small_data`], in `run_dir`.
pub fn train(run_dir: &Path, extra: &[&str]) -> Output {
    let args = train_args(run_dir, extra);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    run(&refs)
}

/// The `train` arguments as a list (for spawning in the background).
pub fn train_args(run_dir: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "train".into(),
        "--config".into(),
        "configs/synth-tiny/stage1.toml".into(),
        "--run-dir".into(),
        run_dir.display().to_string(),
        "--no-progress".into(),
    ];
    for s in small_sets() {
        args.push("--set".into());
        args.push(s);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// Panics with stdout and stderr unless the command succeeded.
pub fn assert_success(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({:?})\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// Waits until `cond` holds or `timeout` passes; returns whether it held.
pub fn wait_for(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let t = Instant::now();
    while t.elapsed() < timeout {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    cond()
}

/// Lines of `metrics.jsonl` as JSON values.
pub fn metrics(run_dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run_dir.join("metrics.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Events of `events.jsonl`.
pub fn events(run_dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run_dir.join("events.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

/// Worker pids and job id of the latest launch.
pub fn latest_spawn(run_dir: &Path) -> Option<(String, Vec<u32>)> {
    let ev = events(run_dir)
        .into_iter()
        .rev()
        .find(|e| e["event"] == "spawned")?;
    let pids = ev["pids"]
        .as_array()?
        .iter()
        .filter_map(|p| p.as_u64().map(|p| p as u32))
        .collect();
    Some((ev["job"].as_str()?.to_string(), pids))
}

/// Whether a process exists (zombies count as gone).
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s
            .split(") ")
            .nth(1)
            .is_some_and(|rest| rest.starts_with('Z')),
        Err(_) => false,
    }
}

/// Sends a signal.
pub fn kill(pid: u32, sig: &str) {
    let _ = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(pid.to_string())
        .status();
}

/// The iceoryx2 runtime directory of this user's jobs.
pub fn iox_runtime_dir() -> PathBuf {
    momad_worker::collective::default_runtime_dir()
}

/// Files of a job left in `/dev/shm`.
pub fn shm_files(job: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|n| n.starts_with(&format!("iox2_{job}_")))
                .collect()
        })
        .unwrap_or_default()
}

/// The weights of the newest checkpoint of a run.
pub fn final_weights(run_dir: &Path) -> Vec<u8> {
    let ck = run_dir.join("checkpoints");
    let mut steps: Vec<PathBuf> = std::fs::read_dir(&ck)
        .unwrap_or_else(|e| panic!("{}: {e}", ck.display()))
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("step-"))
        })
        .collect();
    steps.sort();
    std::fs::read(
        steps
            .last()
            .expect("no checkpoint")
            .join("model.safetensors"),
    )
    .unwrap()
}

/// Parses a safetensors file into `name → values`.
pub fn tensors(bytes: &[u8]) -> std::collections::BTreeMap<String, Vec<f32>> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut out = std::collections::BTreeMap::new();
    for (k, v) in header.as_object().unwrap() {
        if k == "__metadata__" {
            continue;
        }
        let s = v["data_offsets"][0].as_u64().unwrap() as usize;
        let e = v["data_offsets"][1].as_u64().unwrap() as usize;
        out.insert(
            k.clone(),
            data[s..e]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        );
    }
    out
}

/// Parameters whose true gradient is zero: an attention key's bias adds the same amount to every
/// key's score for a query, which the softmax removes. Their gradient is rounding noise, so AdamW
/// moves them by up to ±lr per step in a direction the summation order decides.
pub fn zero_gradient_param(name: &str) -> bool {
    name.ends_with(".key.bias")
}

/// Asserts that runs `a` and `b` (same config and seed, `world_size = 2, batch = 1` against
/// `world_size = 1, batch = 2`) agree: every step's loss and gradient norm to 1e-4 (relative),
/// the same parameters (names and counts), every parameter within 1e-5 except the
/// [`zero_gradient_param`]s, which stay within the AdamW bound `2·Σ lr_t`.
pub fn assert_data_parallel_equivalent(a: &Path, b: &Path, steps: usize) {
    let (ma, mb) = (metrics(a), metrics(b));
    assert_eq!(ma.len(), steps);
    assert_eq!(mb.len(), steps);
    for (x, y) in ma.iter().zip(&mb) {
        for k in ["loss", "grad_norm"] {
            let (p, q) = (x[k].as_f64().unwrap(), y[k].as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-4 * p.abs().max(1.0),
                "step {}: {k} {p} vs {q}",
                x["step"]
            );
        }
    }
    let lr_sum: f64 = ma.iter().map(|m| m["lr"].as_f64().unwrap()).sum();
    let (ta, tb) = (tensors(&final_weights(a)), tensors(&final_weights(b)));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    let count =
        |t: &std::collections::BTreeMap<String, Vec<f32>>| t.values().map(Vec::len).sum::<usize>();
    assert_eq!(count(&ta), count(&tb), "parameter counts differ");
    let mut excluded = 0usize;
    for (k, va) in &ta {
        let vb = &tb[k];
        assert_eq!(va.len(), vb.len(), "{k}: sizes differ");
        let bound = if zero_gradient_param(k) {
            excluded += 1;
            2.0 * lr_sum
        } else {
            1e-5
        };
        for (i, (x, y)) in va.iter().zip(vb).enumerate() {
            let d = (x - y).abs() as f64;
            assert!(d <= bound, "{k}[{i}]: |Δ| = {d:e} exceeds {bound:e}");
        }
    }
    assert!(excluded > 0, "no zero-gradient parameter was recognised");
}

/// Asserts that runs `a` and `b` computed the same thing at every step: the loss, every loss
/// term and the global gradient norm agree to 1e-4 (relative). Meant for runs whose learning
/// rate is negligible, so that every step's gradient is taken at (float-noise-)identical
/// parameters; see the stage-2 equivalence check in `experiments.rs` for why.
pub fn assert_same_steps(a: &Path, b: &Path, steps: usize) {
    let (ma, mb) = (metrics(a), metrics(b));
    assert_eq!(ma.len(), steps);
    assert_eq!(mb.len(), steps);
    for (x, y) in ma.iter().zip(&mb) {
        let keys: Vec<&String> = x
            .as_object()
            .unwrap()
            .keys()
            .filter(|k| *k == "loss" || *k == "grad_norm" || k.contains("_loss_"))
            .collect();
        assert!(keys.len() > 10, "{keys:?}");
        for k in keys {
            let (p, q) = (x[k].as_f64().unwrap(), y[k].as_f64().unwrap());
            assert!(
                (p - q).abs() <= 1e-4 * p.abs().max(1.0),
                "step {}: {k} {p} vs {q}",
                x["step"]
            );
        }
    }
}
