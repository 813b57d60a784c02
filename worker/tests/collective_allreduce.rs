//! Multi-process all-reduce: 2 and 3 rank processes, integer and arbitrary float data, buffer
//! sizes from 1 float (fewer floats than ranks) to 1 Mi + 3 floats (not divisible by the world
//! size), several steps each; and the benchmark driver with its rank processes.

mod collective_support;

use std::time::Duration;

use collective_support::{
    assert_all_ok, rank_main, scratch_dir, shm_files, spawn_rank, unique_job, wait_exit,
};
use momad_worker::collective::bench::{
    AllReduceBenchOptions, bench_rank_main, run_allreduce_bench,
};
use momad_worker::collective::{cleanup_job, default_runtime_dir};

/// Entry point of the rank processes spawned by the tests in this file.
#[test]
#[ignore = "entry point of the rank processes that the other tests spawn"]
fn rank_entry() {
    rank_main();
}

/// Entry point of the benchmark's rank processes: the arguments after `--` are the rank argv.
#[test]
#[ignore = "entry point of the benchmark rank processes that the benchmark test spawns"]
fn bench_rank_entry() {
    let args: Vec<String> = std::env::args().collect();
    let Some(pos) = args.iter().position(|a| a == "--") else {
        return;
    };
    let code = bench_rank_main(&args[pos + 1..]);
    assert_eq!(
        code,
        std::process::ExitCode::SUCCESS,
        "the benchmark rank failed; see its report"
    );
}

const SIZES: [usize; 11] = [1, 2, 3, 5, 16, 17, 31, 1000, 4099, 65_543, (1 << 20) + 3];
const STEPS: usize = 4;

fn run_exact(world: usize, tag: &str, seed: u64) {
    let job = unique_job(tag);
    let dir = scratch_dir(&job);
    let sizes: Vec<String> = SIZES.iter().map(usize::to_string).collect();
    let params = [
        ("sizes", sizes.join(",")),
        ("steps", STEPS.to_string()),
        ("seed", seed.to_string()),
    ];
    let mut procs: Vec<_> = (0..world)
        .map(|r| spawn_rank("exact", &job, r, world, &params, &dir))
        .collect();
    let outcomes = wait_exit(&mut procs, Duration::from_secs(180));
    assert_all_ok(&procs, &outcomes);

    // Each rank checked its own results against the exact / rank-order sums; here: every rank
    // got the same bits for every size and step.
    let hashes: Vec<Vec<String>> = outcomes
        .iter()
        .map(|o| {
            o.lines
                .iter()
                .filter(|l| l.starts_with("hash "))
                .cloned()
                .collect()
        })
        .collect();
    assert_eq!(
        hashes[0].len(),
        SIZES.len() * STEPS,
        "{:?}",
        outcomes[0].lines
    );
    for (rank, h) in hashes.iter().enumerate().skip(1) {
        assert_eq!(
            h, &hashes[0],
            "rank {rank} holds different bits than rank 0"
        );
    }

    for i in 0..SIZES.len() {
        let size_job = format!("{job}-s{i}");
        cleanup_job(&size_job).unwrap();
        assert_eq!(
            shm_files(&size_job),
            Vec::<String>::new(),
            "cleanup_job must leave no /dev/shm files"
        );
        assert!(!default_runtime_dir().join(&size_job).exists());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn two_ranks_sum_exactly_and_bit_identically() {
    run_exact(2, "two", 11);
}

#[test]
fn three_ranks_sum_exactly_and_bit_identically() {
    run_exact(3, "three", 12);
}

#[test]
fn the_benchmark_spawns_ranks_and_returns_one_record_per_size() {
    let opts = AllReduceBenchOptions {
        sizes: vec![4096, (1 << 20) + 12],
        warmup: 1,
        iterations: 3,
        rank_argv_prefix: [
            "--ignored",
            "--exact",
            "bench_rank_entry",
            "--nocapture",
            "--test-threads=1",
            "--",
        ]
        .map(String::from)
        .to_vec(),
        timeout: Duration::from_secs(120),
        ..AllReduceBenchOptions::default()
    };
    let exe = std::env::current_exe().unwrap();
    let records = run_allreduce_bench(&exe, &opts).unwrap();
    assert_eq!(records.len(), 2);
    for (record, bytes) in records.iter().zip([4096u64, (1 << 20) + 12]) {
        assert_eq!(record.bench, "allreduce");
        assert_eq!(record.world_size, 2);
        assert_eq!(record.bytes, bytes);
        assert!(
            record.median_ms.is_finite() && record.median_ms > 0.0,
            "{record:?}"
        );
        assert!(
            record.memcpy_median_ms.is_finite() && record.memcpy_median_ms > 0.0,
            "{record:?}"
        );
        let gbps = bytes as f64 / (record.median_ms * 1e-3) / 1e9;
        assert!((record.gbps - gbps).abs() <= 1e-9 * gbps, "{record:?}");
        let json: serde_json::Value = serde_json::to_value(record).unwrap();
        let keys: Vec<&str> = json
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(keys.len(), 6);
        for key in [
            "bench",
            "world_size",
            "bytes",
            "median_ms",
            "memcpy_median_ms",
            "gbps",
        ] {
            assert!(keys.contains(&key), "missing {key} in {json}");
        }
    }
}
