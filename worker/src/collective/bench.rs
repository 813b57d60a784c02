//! The all-reduce benchmark behind `momad bench allreduce`: spawns `world_size` rank processes,
//! times [`IceoryxCollective::all_reduce`] per buffer size, and puts a single-process `memcpy` of
//! the same buffer, measured in the same run, next to it.
//!
//! # Rank processes
//! [`run_allreduce_bench`] re-executes `exe` once per rank as
//! ```text
//! <exe> <rank_argv_prefix…> --job-id <id> --rank <r> --world-size <n> --floats <f>
//!       --warmup <w> --iters <i> --timeout-ms <t> --spin-us <s> --runtime-dir <dir> --out <file>
//! ```
//! With the default prefix that is `momad __allreduce-bench-rank --job-id …`; the binary's hidden
//! subcommand passes everything after its name to [`bench_rank_main`]. The rank writes its
//! timings (or its error) as one JSON object into `--out`; it prints nothing.
//!
//! # What is timed
//! Each iteration: the rank fills its send buffer (the stand-in for the backward pass, not
//! timed), all ranks meet in a barrier (not timed), then one `all_reduce` is timed, from the call
//! until the reduced result is readable in place on this rank. An iteration's time is the
//! maximum over the ranks; the record holds the median over the timed iterations, after
//! `warmup` untimed ones (the first touches of the shared-memory pages are page faults).

use std::fs;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::Collective;
use super::error::CollectiveError;
use super::iceoryx::IceoryxCollective;
use super::job_resources::cleanup_job_in;
use super::job_spec::{DEFAULT_SPIN, JobSpec, default_runtime_dir};

/// The hidden subcommand the `momad` binary routes to [`bench_rank_main`].
pub const RANK_SUBCOMMAND: &str = "__allreduce-bench-rank";

/// Settings of [`run_allreduce_bench`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AllReduceBenchOptions {
    /// Number of rank processes (default 2).
    pub world_size: usize,
    /// Buffer sizes in bytes, each a positive multiple of 4 (default 1 MiB, 64 MiB, 256 MiB).
    pub sizes: Vec<usize>,
    /// Untimed iterations per size (default 3).
    pub warmup: usize,
    /// Timed iterations per size (default 20).
    pub iterations: usize,
    /// Arguments placed between `exe` and the rank arguments (default `[RANK_SUBCOMMAND]`).
    pub rank_argv_prefix: Vec<String>,
    /// Runtime directory of the benchmark jobs (default [`default_runtime_dir`]).
    pub runtime_dir: PathBuf,
    /// Watchdog per size: rank processes still running after this are killed (default 300 s).
    pub timeout: Duration,
    /// Busy-poll time of the ranks before they block ([`JobSpec::spin`], default
    /// [`DEFAULT_SPIN`]).
    pub spin: Duration,
}

impl Default for AllReduceBenchOptions {
    fn default() -> Self {
        Self {
            world_size: 2,
            sizes: vec![1 << 20, 64 << 20, 256 << 20],
            warmup: 3,
            iterations: 20,
            rank_argv_prefix: vec![RANK_SUBCOMMAND.to_string()],
            runtime_dir: default_runtime_dir(),
            timeout: Duration::from_secs(300),
            spin: DEFAULT_SPIN,
        }
    }
}

/// One measurement; serialises as
/// `{"bench":"allreduce","world_size":2,"bytes":67108864,"median_ms":…,"memcpy_median_ms":…,"gbps":…}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AllReduceRecord {
    /// Always `"allreduce"`.
    pub bench: String,
    /// Number of ranks.
    pub world_size: usize,
    /// Buffer size in bytes.
    pub bytes: u64,
    /// Median all-reduce time in milliseconds (slowest rank per iteration).
    pub median_ms: f64,
    /// Median time of one single-threaded `copy_from_slice` of `bytes`, same run, milliseconds.
    pub memcpy_median_ms: f64,
    /// Algorithm bandwidth `bytes / median time`, in GB/s (10^9 bytes per second).
    pub gbps: f64,
}

/// What can stop the benchmark.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// The options cannot be run. Fix them.
    #[error("invalid all-reduce benchmark options: {reason}")]
    InvalidOptions {
        /// What is wrong.
        reason: String,
    },
    /// A rank process could not be started. Check that `exe` exists and is executable.
    #[error("could not start rank {rank} from {}: {source}", exe.display())]
    Spawn {
        /// The rank.
        rank: usize,
        /// The executable.
        exe: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A rank process failed; `detail` holds its error or the tail of its stderr.
    #[error("rank {rank} of the {bytes}-byte all-reduce benchmark failed: {detail}")]
    RankFailed {
        /// The rank.
        rank: usize,
        /// The buffer size being measured.
        bytes: usize,
        /// Its error message.
        detail: String,
    },
    /// The rank processes did not finish within the watchdog timeout; they were killed.
    #[error(
        "the {bytes}-byte all-reduce benchmark did not finish within {timeout:?}; its ranks were killed"
    )]
    Watchdog {
        /// The buffer size being measured.
        bytes: usize,
        /// The watchdog timeout.
        timeout: Duration,
    },
    /// A scratch file could not be written or read.
    #[error("benchmark scratch file {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Cleaning up a benchmark job failed.
    #[error(transparent)]
    Collective(#[from] CollectiveError),
}

/// What a rank process writes into its `--out` file.
#[derive(Debug, Serialize, Deserialize)]
struct RankReport {
    rank: usize,
    times_ms: Vec<f64>,
    error: Option<String>,
}

/// Runs the benchmark: for each size, one `memcpy` measurement in this process, then
/// `world_size` rank processes spawned from `exe` (see the module docs for their argv).
///
/// # Errors
/// [`BenchError`]; rank processes are killed and the benchmark job cleaned up on every path.
pub fn run_allreduce_bench(
    exe: &Path,
    opts: &AllReduceBenchOptions,
) -> Result<Vec<AllReduceRecord>, BenchError> {
    validate(opts)?;
    let mut records = Vec::with_capacity(opts.sizes.len());
    for (index, &bytes) in opts.sizes.iter().enumerate() {
        let n_floats = bytes / 4;
        let memcpy_ms = median(&time_memcpy(n_floats, opts.warmup, opts.iterations));
        let job_id = format!("bench-{}-{index}", std::process::id());
        let times = run_ranks(exe, opts, &job_id, n_floats);
        let cleaned = cleanup_job_in(&opts.runtime_dir, &job_id);
        let per_rank = times?;
        cleaned?;
        let slowest: Vec<f64> = (0..opts.iterations)
            .map(|i| per_rank.iter().map(|t| t[i]).fold(0.0, f64::max))
            .collect();
        let median_ms = median(&slowest);
        records.push(AllReduceRecord {
            bench: "allreduce".to_string(),
            world_size: opts.world_size,
            bytes: bytes as u64,
            median_ms,
            memcpy_median_ms: memcpy_ms,
            gbps: bytes as f64 / (median_ms * 1e-3) / 1e9,
        });
    }
    Ok(records)
}

fn validate(opts: &AllReduceBenchOptions) -> Result<(), BenchError> {
    let invalid = |reason: String| Err(BenchError::InvalidOptions { reason });
    if opts.world_size == 0 {
        return invalid("world_size must be at least 1, got 0".into());
    }
    if opts.iterations == 0 {
        return invalid("iterations must be at least 1, got 0".into());
    }
    if opts.sizes.is_empty() {
        return invalid("at least one size is needed".into());
    }
    if let Some(bad) = opts.sizes.iter().find(|s| **s == 0 || **s % 4 != 0) {
        return invalid(format!(
            "sizes must be positive multiples of 4 bytes, got {bad}"
        ));
    }
    Ok(())
}

/// Kills the rank processes it holds when dropped (on error paths and watchdog expiry).
struct Ranks(Vec<Child>);

impl Drop for Ranks {
    fn drop(&mut self) {
        for child in &mut self.0 {
            if let Ok(None) = child.try_wait() {
                child.kill().ok();
                child.wait().ok();
            }
        }
    }
}

/// Spawns the ranks for one size and returns each rank's timings.
fn run_ranks(
    exe: &Path,
    opts: &AllReduceBenchOptions,
    job_id: &str,
    n_floats: usize,
) -> Result<Vec<Vec<f64>>, BenchError> {
    let bytes = n_floats * 4;
    let scratch = std::env::temp_dir().join(format!("momad-{job_id}"));
    let io_err = |path: &Path, source| BenchError::Io {
        path: path.to_path_buf(),
        source,
    };
    fs::create_dir_all(&scratch).map_err(|e| io_err(&scratch, e))?;
    let result = spawn_and_collect(exe, opts, job_id, n_floats, &scratch, bytes);
    fs::remove_dir_all(&scratch).ok();
    result
}

fn spawn_and_collect(
    exe: &Path,
    opts: &AllReduceBenchOptions,
    job_id: &str,
    n_floats: usize,
    scratch: &Path,
    bytes: usize,
) -> Result<Vec<Vec<f64>>, BenchError> {
    let io_err = |path: &Path, source| BenchError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut ranks = Ranks(Vec::with_capacity(opts.world_size));
    for rank in 0..opts.world_size {
        let stderr_path = scratch.join(format!("rank{rank}.stderr"));
        let stderr = fs::File::create(&stderr_path).map_err(|e| io_err(&stderr_path, e))?;
        let child = Command::new(exe)
            .args(&opts.rank_argv_prefix)
            .args(rank_args(
                opts,
                job_id,
                rank,
                n_floats,
                opts.timeout,
                &scratch.join(format!("rank{rank}.json")),
            ))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .map_err(|source| BenchError::Spawn {
                rank,
                exe: exe.to_path_buf(),
                source,
            })?;
        ranks.0.push(child);
    }

    let deadline = Instant::now() + opts.timeout;
    let mut statuses = vec![None; opts.world_size];
    while statuses.iter().any(Option::is_none) {
        for (rank, child) in ranks.0.iter_mut().enumerate() {
            if statuses[rank].is_none() {
                statuses[rank] = child.try_wait().map_err(|e| io_err(exe, e))?;
            }
        }
        if Instant::now() >= deadline {
            return Err(BenchError::Watchdog {
                bytes,
                timeout: opts.timeout,
            });
        }
        std::thread::sleep(Duration::from_millis(5));
    }

    let mut times = Vec::with_capacity(opts.world_size);
    for (rank, status) in statuses.into_iter().enumerate() {
        let out = scratch.join(format!("rank{rank}.json"));
        let report: Option<RankReport> = fs::read_to_string(&out)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        let failed = |detail: String| BenchError::RankFailed {
            rank,
            bytes,
            detail,
        };
        match (status, report) {
            (
                Some(s),
                Some(RankReport {
                    error: None,
                    times_ms,
                    ..
                }),
            ) if s.success() => {
                if times_ms.len() != opts.iterations {
                    return Err(failed(format!(
                        "reported {} timings, expected {}",
                        times_ms.len(),
                        opts.iterations
                    )));
                }
                times.push(times_ms);
            }
            (
                _,
                Some(RankReport {
                    error: Some(error), ..
                }),
            ) => return Err(failed(error)),
            (status, _) => {
                let stderr = fs::read_to_string(scratch.join(format!("rank{rank}.stderr")))
                    .unwrap_or_default();
                let tail: String = stderr
                    .lines()
                    .rev()
                    .take(5)
                    .collect::<Vec<_>>()
                    .into_iter()
                    .rev()
                    .collect::<Vec<_>>()
                    .join(" | ");
                return Err(failed(format!(
                    "exited with {status:?} without a report; stderr: {tail}"
                )));
            }
        }
    }
    Ok(times)
}

fn rank_args(
    opts: &AllReduceBenchOptions,
    job_id: &str,
    rank: usize,
    n_floats: usize,
    timeout: Duration,
    out: &Path,
) -> Vec<String> {
    vec![
        "--job-id".into(),
        job_id.into(),
        "--rank".into(),
        rank.to_string(),
        "--world-size".into(),
        opts.world_size.to_string(),
        "--floats".into(),
        n_floats.to_string(),
        "--warmup".into(),
        opts.warmup.to_string(),
        "--iters".into(),
        opts.iterations.to_string(),
        "--timeout-ms".into(),
        timeout.as_millis().to_string(),
        "--spin-us".into(),
        opts.spin.as_micros().to_string(),
        "--runtime-dir".into(),
        opts.runtime_dir.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ]
}

/// The arguments of one rank process, parsed.
#[derive(Debug)]
struct RankArgs {
    spec: JobSpec,
    warmup: usize,
    iterations: usize,
    out: PathBuf,
}

/// Why the arguments of a rank process are unusable.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
enum RankArgsError {
    #[error("missing {0}")]
    Missing(&'static str),
    #[error("{0} needs a value")]
    NoValue(&'static str),
    #[error("{key} must be a non-negative integer, got {text:?}")]
    NotANumber { key: &'static str, text: String },
}

fn parse_rank_args(args: &[String]) -> Result<RankArgs, RankArgsError> {
    let value = |key: &'static str| -> Result<&String, RankArgsError> {
        let pos = args
            .iter()
            .position(|a| a == key)
            .ok_or(RankArgsError::Missing(key))?;
        args.get(pos + 1).ok_or(RankArgsError::NoValue(key))
    };
    fn number(key: &'static str, text: &str) -> Result<usize, RankArgsError> {
        text.parse().map_err(|_| RankArgsError::NotANumber {
            key,
            text: text.to_string(),
        })
    }
    let job_id = value("--job-id")?.clone();
    let rank = number("--rank", value("--rank")?)?;
    let world_size = number("--world-size", value("--world-size")?)?;
    let n_floats = number("--floats", value("--floats")?)?;
    let warmup = number("--warmup", value("--warmup")?)?;
    let iterations = number("--iters", value("--iters")?)?;
    let timeout_ms = number("--timeout-ms", value("--timeout-ms")?)?;
    let spin_us = number("--spin-us", value("--spin-us")?)?;
    let runtime_dir = PathBuf::from(value("--runtime-dir")?);
    let out = PathBuf::from(value("--out")?);
    let timeout = Duration::from_millis(timeout_ms as u64);
    let spec = JobSpec {
        timeout,
        connect_timeout: timeout,
        spin: Duration::from_micros(spin_us as u64),
        runtime_dir,
        ..JobSpec::new(job_id, rank, world_size, n_floats)
    };
    Ok(RankArgs {
        spec,
        warmup,
        iterations,
        out,
    })
}

/// Entry point of one benchmark rank process (the hidden `momad __allreduce-bench-rank`
/// subcommand); `args` are the arguments after the subcommand name (see the module docs).
/// Writes its report into `--out` and returns exit code 0 on success, 1 if the benchmark
/// failed, 2 if the arguments are unusable.
pub fn bench_rank_main(args: &[String]) -> ExitCode {
    let parsed = match parse_rank_args(args) {
        Ok(parsed) => parsed,
        Err(e) => {
            eprintln!("allreduce bench rank: {e}");
            return ExitCode::from(2);
        }
    };
    let rank = parsed.spec.rank;
    let report = match bench_rank(&parsed) {
        Ok(times_ms) => RankReport {
            rank,
            times_ms,
            error: None,
        },
        Err(error) => RankReport {
            rank,
            times_ms: Vec::new(),
            error: Some(error),
        },
    };
    let ok = report.error.is_none();
    let written = serde_json::to_string(&report)
        .ok()
        .and_then(|text| fs::write(&parsed.out, text).ok());
    match (written, ok) {
        (Some(()), true) => ExitCode::SUCCESS,
        _ => ExitCode::from(1),
    }
}

/// The measurement loop of one rank; returns its timed iterations in milliseconds.
fn bench_rank(args: &RankArgs) -> Result<Vec<f64>, String> {
    let mut coll = IceoryxCollective::connect(args.spec.clone()).map_err(|e| e.to_string())?;
    let world = coll.world_size();
    let rank = coll.rank();
    let scale = 1.0 / world as f32;
    let mut times = Vec::with_capacity(args.iterations);
    for it in 0..args.warmup + args.iterations {
        let step = it as u64;
        let base = (it % 7) as f32;
        coll.send_buffer()
            .map_err(|e| e.to_string())?
            .fill(rank as f32 + 1.0 + base);
        coll.barrier(step).map_err(|e| e.to_string())?;
        let start = Instant::now();
        let reduced = coll.all_reduce(step, scale).map_err(|e| e.to_string())?;
        let elapsed = start.elapsed();
        // Integer-valued inputs: the scaled sum is exact and identical on every rank.
        let mut sum = 0.0f32;
        for r in 0..world {
            sum += r as f32 + 1.0 + base;
        }
        let expected = sum * scale;
        for (offset, chunk) in reduced.chunks() {
            for index in [0, chunk.len() / 2, chunk.len() - 1] {
                let got = black_box(chunk[index]);
                if got.to_bits() != expected.to_bits() {
                    return Err(format!(
                        "float {} of step {step} is {got}, expected {expected}",
                        offset + index
                    ));
                }
            }
        }
        if it >= args.warmup {
            times.push(elapsed.as_secs_f64() * 1e3);
        }
    }
    drop(coll);
    Ok(times)
}

/// Times `copy_from_slice` of `n_floats` floats between two pre-touched buffers.
fn time_memcpy(n_floats: usize, warmup: usize, iterations: usize) -> Vec<f64> {
    let src: Vec<f32> = (0..n_floats).map(|i| i as f32).collect();
    let mut dst = vec![0.0f32; n_floats];
    for _ in 0..warmup.max(1) {
        dst.copy_from_slice(black_box(&src));
        black_box(&mut dst);
    }
    (0..iterations)
        .map(|_| {
            let start = Instant::now();
            dst.copy_from_slice(black_box(&src));
            black_box(&mut dst);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect()
}

/// Median of a non-empty list (the mean of the two middle values for even lengths).
fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let mid = sorted.len() / 2;
    if sorted.is_empty() {
        f64::NAN
    } else if sorted.len() % 2 == 1 {
        sorted[mid]
    } else {
        (sorted[mid - 1] + sorted[mid]) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_serialise_in_the_documented_shape() {
        let record = AllReduceRecord {
            bench: "allreduce".into(),
            world_size: 2,
            bytes: 67108864,
            median_ms: 7.5,
            memcpy_median_ms: 10.0,
            gbps: 8.9,
        };
        assert_eq!(
            serde_json::to_string(&record).unwrap(),
            r#"{"bench":"allreduce","world_size":2,"bytes":67108864,"median_ms":7.5,"memcpy_median_ms":10.0,"gbps":8.9}"#
        );
    }

    #[test]
    fn rank_args_round_trip() {
        let opts = AllReduceBenchOptions::default();
        let args = rank_args(
            &opts,
            "bench-1-0",
            1,
            256,
            Duration::from_secs(5),
            Path::new("/tmp/x.json"),
        );
        let parsed = parse_rank_args(&args).unwrap();
        assert_eq!(parsed.spec.job_id, "bench-1-0");
        assert_eq!(
            (
                parsed.spec.rank,
                parsed.spec.world_size,
                parsed.spec.n_floats
            ),
            (1, 2, 256)
        );
        assert_eq!((parsed.warmup, parsed.iterations), (3, 20));
        assert_eq!(parsed.spec.timeout, Duration::from_secs(5));
        assert_eq!(parsed.spec.spin, DEFAULT_SPIN);
        assert_eq!(parsed.out, PathBuf::from("/tmp/x.json"));
        let err = parse_rank_args(&args[2..]).unwrap_err();
        assert_eq!(err, RankArgsError::Missing("--job-id"));
        assert_eq!(err.to_string(), "missing --job-id");
    }

    #[test]
    fn bad_options_are_named() {
        let opts = AllReduceBenchOptions {
            sizes: vec![1 << 20, 6],
            ..Default::default()
        };
        let err = run_allreduce_bench(Path::new("/nonexistent"), &opts).unwrap_err();
        assert!(
            err.to_string().contains("multiples of 4 bytes, got 6"),
            "{err}"
        );
    }

    #[test]
    fn median_of_odd_and_even_lists() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
