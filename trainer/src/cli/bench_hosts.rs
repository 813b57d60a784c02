//! `momad bench allreduce --hosts H`: the hierarchical all-reduce across simulated hosts on this
//! machine against `MPI_Allreduce` over the same processes. Runs the benchmark binary
//! `mpi_allreduce_bench` (built with the worker's `mpi` feature, next to `momad`) under
//! `mpirun -np H·L` with OpenMPI's TCP transport on loopback, one iceoryx2 job per host.

use std::path::PathBuf;
use std::process::Command;

use anyhow::Context as _;

use super::CliError;

/// The benchmark binary's name (`worker/src/bin/mpi_allreduce_bench.rs`).
const BENCH_BINARY: &str = "mpi_allreduce_bench";

/// One line of the benchmark binary's output.
#[derive(Debug, serde::Deserialize, serde::Serialize)]
struct HostsRecord {
    bench: String,
    method: String,
    hosts: usize,
    local_size: usize,
    bytes: usize,
    median_ms: f64,
    gbps: f64,
}

/// The benchmark binary next to the running `momad`.
fn bench_binary() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the momad binary")?;
    let bin = exe.with_file_name(BENCH_BINARY);
    anyhow::ensure!(
        bin.is_file(),
        "{} not found: the multi-host benchmark is a separate binary with the worker's `mpi` \
         feature; build it with `cargo build --release -p momad-worker --features mpi --bin \
         {BENCH_BINARY}` (OpenMPI and libclang first: scripts/install-mpi.sh)",
        bin.display()
    );
    Ok(bin)
}

/// Runs the benchmark for `hosts` hosts of `local` ranks and prints its records.
///
/// # Errors
/// [`CliError::Usage`] for fewer than 2 hosts or a missing binary, [`CliError::Failed`] when
/// `mpirun` cannot start or the benchmark fails (its output is included).
pub(crate) fn run(
    hosts: usize,
    local: usize,
    mib: &[usize],
    iterations: usize,
    json: bool,
) -> Result<(), CliError> {
    if hosts < 2 || local == 0 {
        return Err(CliError::Usage(anyhow::anyhow!(
            "--hosts needs at least 2 hosts of at least 1 rank (got {hosts} × {local})"
        )));
    }
    let bin = bench_binary().map_err(CliError::Usage)?;
    let sizes: Vec<String> = mib.iter().map(ToString::to_string).collect();
    let mut cmd = Command::new("mpirun");
    if is_root() {
        cmd.arg("--allow-run-as-root");
    }
    cmd.args(["--oversubscribe", "--mca", "btl", "self,tcp"])
        .args(["-x", "MOMAD_LOCAL_SIZE"])
        .args(["-np", &(hosts * local).to_string()])
        .arg(&bin)
        .args(["--sizes-mib", &sizes.join(",")])
        .args(["--iters", &iterations.to_string()])
        .env("MOMAD_LOCAL_SIZE", local.to_string());
    eprintln!(
        "momad: {hosts} hosts × {local} ranks under mpirun (TCP on loopback), {} MiB",
        sizes.join(", ")
    );
    let out = cmd
        .output()
        .context("cannot start mpirun (install OpenMPI: scripts/install-mpi.sh)")?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        return Err(CliError::Failed(anyhow::anyhow!(
            "the benchmark failed ({}):\n{stdout}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        )));
    }
    let records: Vec<HostsRecord> = stdout
        .lines()
        .filter(|l| l.starts_with('{'))
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()
        .with_context(|| format!("unreadable benchmark output:\n{stdout}"))?;
    for pair in records.chunks(2) {
        for r in pair {
            if json {
                println!("{}", serde_json::to_string(r).map_err(anyhow::Error::from)?);
            } else {
                println!(
                    "all-reduce {} hosts × {} ranks {:>4} MiB, {:<13}: median {:>9.3} ms ({:.2} GB/s)",
                    r.hosts,
                    r.local_size,
                    r.bytes >> 20,
                    r.method,
                    r.median_ms,
                    r.gbps
                );
            }
        }
        if !json && let [h, m] = pair {
            println!(
                "  MPI_Allreduce / hierarchical: {:.2}×",
                m.median_ms / h.median_ms
            );
        }
    }
    Ok(())
}

/// Whether this process runs as root (OpenMPI refuses to without a flag).
fn is_root() -> bool {
    use std::os::unix::fs::MetadataExt as _;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}
