//! Shared helpers of the multi-process collective tests.
//!
//! A test spawns its ranks as real OS processes by re-executing its own test binary with
//! `--ignored --exact rank_entry`; the environment selects the role a child plays. Children
//! report by appending lines to an output file; the parent waits under a watchdog and reads them.
//! No assertion here is about wall-clock time: watchdogs only end hangs.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::fs::{self, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use momad_worker::collective::{
    Collective, CollectiveError, IceoryxCollective, JobSpec, cleanup_job_in,
};

const ROLE: &str = "MOMAD_CT_ROLE";
const JOB: &str = "MOMAD_CT_JOB";
const RANK: &str = "MOMAD_CT_RANK";
const WORLD: &str = "MOMAD_CT_WORLD";
const OUT: &str = "MOMAD_CT_OUT";
const PARAMS: &str = "MOMAD_CT_PARAMS";

/// The name of the ignored test that each collective test binary routes to [`rank_main`].
pub const ENTRY: &str = "rank_entry";

/// A unique job id for this test process (`tag` of at most 5 characters keeps it short enough
/// for iceoryx2's socket paths, with room for the `-s<i>` suffix of the `exact` role).
pub fn unique_job(tag: &str) -> String {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    assert!(tag.len() <= 5, "job tag {tag:?} is too long");
    format!(
        "t{tag}{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A scratch directory for one test's output files.
pub fn scratch_dir(job: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("momad-{job}"));
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// The job's files in `/dev/shm`, read from the directory listing.
pub fn shm_files(job: &str) -> Vec<String> {
    let prefix = format!("iox2_{job}_");
    let mut names: Vec<String> = fs::read_dir("/dev/shm")
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    names.sort();
    names
}

/// One spawned rank process.
pub struct RankProc {
    pub rank: usize,
    pub child: Child,
    pub out: PathBuf,
    pub stderr: PathBuf,
}

impl RankProc {
    /// The lines the child wrote so far.
    pub fn lines(&self) -> Vec<String> {
        fs::read_to_string(&self.out)
            .unwrap_or_default()
            .lines()
            .map(str::to_string)
            .collect()
    }

    fn describe(&self) -> String {
        let stderr = fs::read_to_string(&self.stderr).unwrap_or_default();
        let tail: Vec<&str> = stderr.lines().rev().take(15).collect();
        format!(
            "rank {} output: {:?}\nstderr tail:\n{}",
            self.rank,
            self.lines(),
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        )
    }
}

/// The result of one finished rank process.
#[derive(Debug)]
pub struct Outcome {
    pub rank: usize,
    pub status: ExitStatus,
    pub lines: Vec<String>,
}

impl Outcome {
    /// The first line starting with `prefix`, without the prefix.
    pub fn line(&self, prefix: &str) -> Option<String> {
        self.lines
            .iter()
            .find_map(|l| l.strip_prefix(prefix).map(str::to_string))
    }
}

/// Spawns rank `rank` of `job` playing `role`; `params` are `key=value` pairs for the role.
pub fn spawn_rank(
    role: &str,
    job: &str,
    rank: usize,
    world: usize,
    params: &[(&str, String)],
    dir: &Path,
) -> RankProc {
    let out = dir.join(format!("{job}-r{rank}.out"));
    let stderr = dir.join(format!("{job}-r{rank}.stderr"));
    fs::write(&out, "").unwrap();
    let params: Vec<String> = params.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            ENTRY,
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ROLE, role)
        .env(JOB, job)
        .env(RANK, rank.to_string())
        .env(WORLD, world.to_string())
        .env(OUT, &out)
        .env(PARAMS, params.join(";"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(fs::File::create(&stderr).unwrap())
        .spawn()
        .unwrap();
    RankProc {
        rank,
        child,
        out,
        stderr,
    }
}

/// Kills every process still running (SIGKILL works on stopped processes too).
pub fn kill_all(procs: &mut [RankProc]) {
    for p in procs.iter_mut() {
        if let Ok(None) = p.child.try_wait() {
            p.child.kill().ok();
            p.child.wait().ok();
        }
    }
}

/// Waits until every process has written a line starting with `prefix`; kills all and panics
/// when the watchdog expires or a process exits first.
pub fn wait_for_line(procs: &mut [RankProc], prefix: &str, watchdog: Duration) {
    let deadline = Instant::now() + watchdog;
    loop {
        let mut all = true;
        for p in procs.iter_mut() {
            if p.lines().iter().any(|l| l.starts_with(prefix)) {
                continue;
            }
            all = false;
            if let Ok(Some(status)) = p.child.try_wait() {
                let (rank, msg) = (p.rank, p.describe());
                kill_all(procs);
                panic!("rank {rank} exited with {status} before writing {prefix:?}\n{msg}");
            }
        }
        if all {
            return;
        }
        if Instant::now() >= deadline {
            let msg: Vec<String> = procs.iter().map(RankProc::describe).collect();
            kill_all(procs);
            panic!(
                "watchdog: not every rank wrote {prefix:?} within {watchdog:?}\n{}",
                msg.join("\n")
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits for the given processes to exit; kills all and panics when the watchdog expires.
pub fn wait_exit(procs: &mut [RankProc], watchdog: Duration) -> Vec<Outcome> {
    let deadline = Instant::now() + watchdog;
    let mut statuses: Vec<Option<ExitStatus>> = vec![None; procs.len()];
    while statuses.iter().any(Option::is_none) {
        for (i, p) in procs.iter_mut().enumerate() {
            if statuses[i].is_none() {
                statuses[i] = p.child.try_wait().unwrap();
            }
        }
        if Instant::now() >= deadline {
            let msg: Vec<String> = procs.iter().map(RankProc::describe).collect();
            kill_all(procs);
            panic!(
                "watchdog: ranks did not exit within {watchdog:?}\n{}",
                msg.join("\n")
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    procs
        .iter()
        .zip(statuses)
        .map(|(p, s)| Outcome {
            rank: p.rank,
            status: s.unwrap(),
            lines: p.lines(),
        })
        .collect()
}

/// Asserts that every outcome exited successfully, printing its output otherwise.
pub fn assert_all_ok(procs: &[RankProc], outcomes: &[Outcome]) {
    for (p, o) in procs.iter().zip(outcomes) {
        assert!(
            o.status.success() && o.line("done").is_some(),
            "rank {} failed ({})\n{}",
            o.rank,
            o.status,
            p.describe()
        );
    }
}

/// Short name of an error variant, written by children and matched by parents.
pub fn kind(err: &CollectiveError) -> &'static str {
    match err {
        CollectiveError::InvalidSpec { .. } => "InvalidSpec",
        CollectiveError::InvalidJobId { .. } => "InvalidJobId",
        CollectiveError::Setup { .. } => "Setup",
        CollectiveError::JobInUse { .. } => "JobInUse",
        CollectiveError::ShapeMismatch { .. } => "ShapeMismatch",
        CollectiveError::RendezvousTimeout { .. } => "RendezvousTimeout",
        CollectiveError::PeerDead { .. } => "PeerDead",
        CollectiveError::PeerLeft { .. } => "PeerLeft",
        CollectiveError::Timeout { .. } => "Timeout",
        CollectiveError::StepMismatch { .. } => "StepMismatch",
        CollectiveError::OpMismatch { .. } => "OpMismatch",
        CollectiveError::LengthMismatch { .. } => "LengthMismatch",
        CollectiveError::Transport { .. } => "Transport",
        CollectiveError::NoSendBuffer { .. } => "NoSendBuffer",
        CollectiveError::Unusable { .. } => "Unusable",
        CollectiveError::Diverged { .. } => "Diverged",
        CollectiveError::OutOfRange { .. } => "OutOfRange",
        CollectiveError::JobStillRunning { .. } => "JobStillRunning",
        CollectiveError::Cleanup { .. } => "Cleanup",
    }
}

/// The ranks an error names (the dead/silent peers), as written by children.
pub fn culprits(err: &CollectiveError) -> Vec<usize> {
    match err {
        CollectiveError::PeerDead { rank, .. } | CollectiveError::PeerLeft { rank, .. } => {
            vec![*rank]
        }
        CollectiveError::Timeout { ranks, .. } => ranks.clone(),
        _ => Vec::new(),
    }
}

// ---------------------------------------------------------------------------------------------
// Child side.

/// Deterministic test data: the input of `rank` at `step`, element `i`.
/// Even steps carry integers in -1000..=1000 (sums are exact), odd steps arbitrary finite floats
/// spanning 40 binary orders of magnitude (sums round, so the order of addition shows).
pub fn input(seed: u64, rank: usize, step: u64, i: usize) -> f32 {
    let mut h = seed
        ^ (rank as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ step.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= (i as u64).wrapping_mul(0x94D0_49BB_1331_11EB);
    h = splitmix(h);
    if step.is_multiple_of(2) {
        ((h % 2001) as i64 - 1000) as f32
    } else {
        let sign = ((h >> 63) as u32) << 31;
        let exponent = (127 - 20 + ((h >> 23) % 41) as u32) << 23;
        let mantissa = (h as u32) & 0x7F_FFFF;
        f32::from_bits(sign | exponent | mantissa)
    }
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// FNV-1a over the bits of a float slice.
pub fn hash_bits(values: impl Iterator<Item = f32>) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

struct Child_ {
    job: String,
    rank: usize,
    world: usize,
    out: PathBuf,
    params: BTreeMap<String, String>,
}

impl Child_ {
    fn from_env() -> Option<Self> {
        let role_env = |k: &str| std::env::var(k).ok();
        role_env(ROLE)?;
        let params = role_env(PARAMS)
            .unwrap_or_default()
            .split(';')
            .filter(|kv| !kv.is_empty())
            .filter_map(|kv| {
                kv.split_once('=')
                    .map(|(k, v)| (k.to_string(), v.to_string()))
            })
            .collect();
        Some(Self {
            job: role_env(JOB)?,
            rank: role_env(RANK)?.parse().ok()?,
            world: role_env(WORLD)?.parse().ok()?,
            out: role_env(OUT)?.into(),
            params,
        })
    }

    fn param<T: std::str::FromStr>(&self, key: &str, default: T) -> T {
        self.params
            .get(key)
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    }

    fn write(&self, line: &str) {
        let mut f = OpenOptions::new()
            .append(true)
            .create(true)
            .open(&self.out)
            .unwrap();
        writeln!(f, "{line}").unwrap();
        f.sync_data().ok();
    }

    fn spec(&self, job: &str, n_floats: usize) -> JobSpec {
        let mut spec = JobSpec::new(job, self.rank, self.world, n_floats);
        spec.timeout = Duration::from_millis(self.param("timeout_ms", 20_000));
        spec.connect_timeout = Duration::from_millis(self.param("connect_timeout_ms", 30_000));
        if let Some(dir) = self.params.get("runtime_dir") {
            spec.runtime_dir = dir.into();
        }
        spec
    }

    fn report_error(&self, err: &CollectiveError, since_last_ok: Duration) {
        let culprits: Vec<String> = culprits(err).iter().map(usize::to_string).collect();
        self.write(&format!("error {} {}", kind(err), culprits.join(",")));
        self.write(&format!("message {err}"));
        self.write(&format!("detected_after_ms {}", since_last_ok.as_millis()));
    }
}

/// Runs the role selected by the environment; returns at once when run without one.
pub fn rank_main() {
    let Some(child) = Child_::from_env() else {
        return;
    };
    let role = std::env::var(ROLE).unwrap_or_default();
    let result = match role.as_str() {
        "exact" => role_exact(&child),
        "loop" => role_loop(&child),
        "join" => role_join(&child),
        other => Err(format!("unknown role {other}")),
    };
    match result {
        Ok(()) => child.write("done"),
        Err(msg) => {
            child.write(&format!("fail {msg}"));
            panic!("rank {} failed: {msg}", child.rank);
        }
    }
}

/// For every size in `sizes` (its own job `<job>-s<i>`), runs `steps` all-reduces and checks
/// each result: integer steps against the exact sum, float steps bit for bit against the
/// rank-order f32 sum times the scale. Writes `hash <size> <step> <hex>` per result.
fn role_exact(child: &Child_) -> Result<(), String> {
    let sizes: Vec<usize> = child
        .params
        .get("sizes")
        .ok_or("no sizes")?
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    let steps: u64 = child.param("steps", 4);
    let seed: u64 = child.param("seed", 1);
    for (size_index, &n) in sizes.iter().enumerate() {
        let job = format!("{}-s{size_index}", child.job);
        let mut coll =
            IceoryxCollective::connect(child.spec(&job, n)).map_err(|e| e.to_string())?;
        let mut expected = vec![0.0f32; n];
        let mut got = vec![0.0f32; n];
        for step in 0..steps {
            let scale = if step.is_multiple_of(2) {
                1.0
            } else {
                1.0 / child.world as f32
            };
            let buf = coll.send_buffer().map_err(|e| e.to_string())?;
            if buf.len() != n {
                return Err(format!(
                    "send buffer has {} floats, expected {n}",
                    buf.len()
                ));
            }
            for (i, x) in buf.iter_mut().enumerate() {
                *x = input(seed, child.rank, step, i);
            }
            let reduced = coll.all_reduce(step, scale).map_err(|e| e.to_string())?;
            reduced.copy_to(&mut got).map_err(|e| e.to_string())?;
            let hash = hash_bits(reduced.chunks().flat_map(|(_, c)| c.iter().copied()));
            drop(reduced);
            for (i, e) in expected.iter_mut().enumerate() {
                if step.is_multiple_of(2) {
                    let exact: f64 = (0..child.world)
                        .map(|r| input(seed, r, step, i) as f64)
                        .sum();
                    *e = exact as f32;
                    if (*e as f64) != exact {
                        return Err(format!("test data not exact at {i}"));
                    }
                } else {
                    let mut acc = input(seed, 0, step, i);
                    for r in 1..child.world {
                        acc += input(seed, r, step, i);
                    }
                    *e = acc * scale;
                }
            }
            if let Some(i) = (0..n).find(|&i| got[i].to_bits() != expected[i].to_bits()) {
                return Err(format!(
                    "n={n} step {step}: float {i} is {} but the rank-order sum is {}",
                    got[i], expected[i]
                ));
            }
            child.write(&format!("hash {size_index} {step} {hash:016x}"));
            coll.verify_identical_u64(step, hash)
                .map_err(|e| e.to_string())?;
        }
        coll.barrier(steps).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// All-reduces in a loop until a peer fails or the parent creates the `stop` file (agreed on by
/// an all-gather every step, so every rank stops at the same step). Writes `ready` after 5 steps
/// and, on an error, its kind, culprits and message.
fn role_loop(child: &Child_) -> Result<(), String> {
    let n: usize = child.param("floats", 4099);
    let stop = child.params.get("stop").map(PathBuf::from);
    let mut coll =
        IceoryxCollective::connect(child.spec(&child.job, n)).map_err(|e| e.to_string())?;
    let mut last_ok = Instant::now();
    for step in 0u64.. {
        match loop_step(&mut coll, child, step, stop.as_deref()) {
            Ok(Ok(false)) => {}
            Ok(Ok(true)) => {
                child.write(&format!("stopped {step}"));
                return Ok(());
            }
            Ok(Err(wrong)) => return Err(wrong),
            Err(err) => {
                child.report_error(&err, last_ok.elapsed());
                return Ok(());
            }
        }
        last_ok = Instant::now();
        if step == 5 {
            child.write("ready");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

/// One step of [`role_loop`]: `Ok(Ok(stop?))`, `Ok(Err(wrong sum))` or a collective error.
fn loop_step(
    coll: &mut IceoryxCollective,
    child: &Child_,
    step: u64,
    stop: Option<&Path>,
) -> Result<Result<bool, String>, CollectiveError> {
    for (i, x) in coll.send_buffer()?.iter_mut().enumerate() {
        *x = (child.rank + i % 3) as f32;
    }
    let world = child.world;
    let reduced = coll.all_reduce(step, 1.0)?;
    let wrong = reduced
        .to_vec()
        .iter()
        .enumerate()
        .position(|(i, v)| *v != (world * (world - 1) / 2 + world * (i % 3)) as f32);
    drop(reduced);
    if let Some(i) = wrong {
        return Ok(Err(format!("wrong sum at float {i} of step {step}")));
    }
    let stop_here = stop.is_some_and(Path::exists) as u64;
    Ok(Ok(coll.all_gather_u64(step, stop_here)?.contains(&1)))
}

/// Tries to join the job and reports what happened (used for the colliding-job test).
fn role_join(child: &Child_) -> Result<(), String> {
    let n: usize = child.param("floats", 4099);
    let start = Instant::now();
    match IceoryxCollective::connect(child.spec(&child.job, n)) {
        Ok(_) => child.write("joined"),
        Err(err) => child.report_error(&err, start.elapsed()),
    }
    Ok(())
}

/// Removes the job's resources from the default or a custom runtime directory.
pub fn cleanup(runtime_dir: &Path, job: &str) {
    cleanup_job_in(runtime_dir, job).unwrap();
}
