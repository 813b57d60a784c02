//! The hierarchical all-reduce over real MPI: `mpirun` on this machine (OpenMPI over TCP on
//! loopback) runs
//! - `src/bin/mpi_inter_host_check.rs` (the inter-host leg alone) as 3 hosts × 1 local rank and
//!   as 2 hosts × 2 local ranks: every process must get the host-order sum bit for bit, and
//!   processes of the same local rank the same bits;
//! - `src/bin/mpi_hierarchical_check.rs` (the whole all-reduce: one iceoryx2 shared-memory job
//!   per simulated host, MPI between them) as 2 × 1, 3 × 1 and 2 × 2: every process must get
//!   the per-host, host-order sum bit for bit, the same bits everywhere, the all-gather in global
//!   rank order and a divergent rank named; and the same with the production process model
//!   (`MOMAD_AGENTS=1`: one MPI process per host running `MPI_THREAD_MULTIPLE` bridge threads
//!   for worker threads that reach MPI only through them) as 2 × 1 and 2 × 2.
//!
//! Needs the `mpi` feature and OpenMPI (`openmpi-bin libopenmpi-dev libclang-dev` on Debian).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

/// The check binary (`src/bin/mpi_inter_host_check.rs`), built by cargo for this test.
fn check_binary() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_mpi_inter_host_check"))
}

/// The whole-all-reduce check binary (`src/bin/mpi_hierarchical_check.rs`).
fn hierarchical_binary() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_mpi_hierarchical_check"))
}

fn run(processes: usize, local_size: usize) -> Vec<(usize, usize, String)> {
    run_binary(&check_binary(), processes, local_size)
}

/// Runs `binary` under `mpirun` as `processes / local_size` hosts; returns the
/// `(rank, local rank, hash)` every process reported.
fn run_binary(
    binary: &std::path::Path,
    processes: usize,
    local_size: usize,
) -> Vec<(usize, usize, String)> {
    run_mode(binary, processes, local_size, false)
}

/// As [`run_binary`]; with `agents`, every MPI process is the agent of one host with
/// `local_size` worker threads (`MOMAD_AGENTS=1`), so `processes` is the number of hosts and
/// `processes · local_size` workers report.
fn run_mode(
    binary: &std::path::Path,
    processes: usize,
    local_size: usize,
    agents: bool,
) -> Vec<(usize, usize, String)> {
    let agents_flag = if agents { "1" } else { "0" };
    let out = Command::new("mpirun")
        .args([
            "--allow-run-as-root",
            "--oversubscribe",
            "--mca",
            "btl",
            "self,tcp",
        ])
        .args(["-x", &format!("MOMAD_LOCAL_SIZE={local_size}")])
        .args(["-x", &format!("MOMAD_AGENTS={agents_flag}")])
        .args(["-np", &processes.to_string()])
        .arg(binary)
        .env("MOMAD_LOCAL_SIZE", local_size.to_string())
        .env("MOMAD_AGENTS", agents_flag)
        .output()
        .expect("cannot start mpirun (install openmpi-bin)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "mpirun -np {processes} (hosts of {local_size}) failed: {stdout}\n{stderr}"
    );
    let lines: Vec<(usize, usize, String)> = stdout
        .lines()
        .filter_map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            if w.len() != 8 || w[0] != "rank" || w[6] != "ok" {
                return None;
            }
            Some((w[1].parse().ok()?, w[5].parse().ok()?, w[7].to_string()))
        })
        .collect();
    let workers = if agents {
        processes * local_size
    } else {
        processes
    };
    assert_eq!(lines.len(), workers, "every worker reports: {stdout}");
    lines
}

#[test]
fn hosts_get_the_host_order_sum_bit_for_bit() {
    for (processes, local_size) in [(3, 1), (4, 2)] {
        let lines = run(processes, local_size);
        let mut by_local: BTreeMap<usize, Vec<String>> = BTreeMap::new();
        for (_, local, hash) in lines {
            by_local.entry(local).or_default().push(hash);
        }
        assert_eq!(by_local.len(), local_size);
        for (local, hashes) in by_local {
            assert!(
                hashes.windows(2).all(|w| w[0] == w[1]),
                "local rank {local}: the hosts disagree: {hashes:?}"
            );
        }
    }
}

#[test]
fn the_hierarchical_all_reduce_is_the_per_host_host_order_sum_on_every_process() {
    for (processes, local_size) in [(2, 1), (3, 1), (4, 2)] {
        let lines = run_binary(&hierarchical_binary(), processes, local_size);
        let hashes: Vec<&String> = lines.iter().map(|(_, _, h)| h).collect();
        assert!(
            hashes.windows(2).all(|w| w[0] == w[1]),
            "{processes} processes in hosts of {local_size}: the ranks disagree: {lines:?}"
        );
    }
}

#[test]
fn workers_reach_the_other_hosts_through_their_agents_bridges() {
    for (hosts, local_size) in [(2, 1), (2, 2)] {
        let lines = run_mode(&hierarchical_binary(), hosts, local_size, true);
        let hashes: Vec<&String> = lines.iter().map(|(_, _, h)| h).collect();
        assert!(
            hashes.windows(2).all(|w| w[0] == w[1]),
            "{hosts} agents × {local_size} workers: the ranks disagree: {lines:?}"
        );
    }
}
