//! The inter-host leg of the hierarchical all-reduce over real MPI: `mpirun` on this machine
//! (OpenMPI over TCP on loopback) runs `src/bin/mpi_inter_host_check.rs` as 3 hosts × 1 local
//! rank and as 2 hosts × 2 local ranks; every process must get the host-order sum bit for bit,
//! and processes of the same local rank the same bits. Needs the `mpi` feature and OpenMPI
//! (`openmpi-bin libopenmpi-dev libclang-dev` on Debian).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::Command;

/// The check binary (`src/bin/mpi_inter_host_check.rs`), built by cargo for this test.
fn check_binary() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_mpi_inter_host_check"))
}

fn run(processes: usize, local_size: usize) -> Vec<(usize, usize, String)> {
    let out = Command::new("mpirun")
        .args([
            "--allow-run-as-root",
            "--oversubscribe",
            "--mca",
            "btl",
            "self,tcp",
        ])
        .args(["-x", &format!("MOMAD_LOCAL_SIZE={local_size}")])
        .args(["-np", &processes.to_string()])
        .arg(check_binary())
        .env("MOMAD_LOCAL_SIZE", local_size.to_string())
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
    assert_eq!(lines.len(), processes, "every process reports: {stdout}");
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
