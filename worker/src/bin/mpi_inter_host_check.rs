//! Checks `MpiInterHost` under `mpirun` (run by `worker/tests/mpi_inter_host.rs`): every MPI
//! process plays local rank `rank % L` of host `rank / L` (`L` = `MOMAD_LOCAL_SIZE`, default 1),
//! the world is split by local rank into per-local-rank communicators ordered by host, and
//! several steps of chunks — lengths 1, 7, 1000 and 100 003, values whose sum depends on the
//! order of the additions — are reduced over the hosts. Each result must equal, bit for bit, the
//! host-order sum that every process computes for itself; then an all-gather of two values per
//! host must return every host's values in host order. Prints one line per process
//! (`rank R host H local L ok HASH`) and exits non-zero on any difference.

use std::process::ExitCode;

use momad_worker::collective::{InterHost, MpiInterHost, SimulatedHosts, host_order_sum};
use mpi::topology::Color;
use mpi::traits::Communicator;

/// The chunk local rank `local` of host `host` contributes at `step`.
fn chunk(step: u64, host: usize, local: usize, len: usize) -> Vec<f32> {
    (0..len)
        .map(|i| {
            let sign = if (host + i) % 2 == 0 { 1.0 } else { -1.0 };
            sign * 1.0e7 + (host * 131 + local * 17 + i * 7 + step as usize) as f32 * 0.37
        })
        .collect()
}

fn main() -> ExitCode {
    let (universe, me) = match SimulatedHosts::init() {
        Ok(x) => x,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let world = universe.world();
    let SimulatedHosts {
        rank,
        host,
        local,
        hosts,
        local_size,
    } = me;
    let Some(comm) = world.split_by_color(Color::with_value(local as i32)) else {
        eprintln!("rank {rank}: split by local rank failed");
        return ExitCode::FAILURE;
    };
    let mut inter = MpiInterHost::new(comm, rank);
    if inter.host() != host || inter.hosts() != hosts {
        eprintln!(
            "rank {rank}: the split communicator puts it at host {} of {}, expected {host} of {hosts}",
            inter.host(),
            inter.hosts()
        );
        return ExitCode::FAILURE;
    }
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for (step, len) in [(0u64, 1usize), (1, 7), (2, 1000), (3, 100_003)] {
        let mut mine = chunk(step, host, local, len);
        if let Err(e) = inter.reduce_chunk(step, &mut mine, 0.125) {
            eprintln!("rank {rank}: {e}");
            return ExitCode::FAILURE;
        }
        let all: Vec<Vec<f32>> = (0..hosts).map(|h| chunk(step, h, local, len)).collect();
        let refs: Vec<&[f32]> = all.iter().map(Vec::as_slice).collect();
        let expect = host_order_sum(&refs, 0.125);
        if let Some(i) = (0..len).find(|&i| mine[i].to_bits() != expect[i].to_bits()) {
            eprintln!(
                "rank {rank}: step {step}, element {i}: {} but the host-order sum is {}",
                mine[i], expect[i]
            );
            return ExitCode::FAILURE;
        }
        for x in &mine {
            hash = (hash ^ u64::from(x.to_bits())).wrapping_mul(0x0100_0000_01b3);
        }
    }
    // The all-gather of the hierarchical barrier: every host's values, host-major.
    let values = [rank as u64, 1000 + host as u64];
    match inter.all_gather_u64(4, &values) {
        Ok(got) => {
            let expect: Vec<u64> = (0..hosts)
                .flat_map(|h| [(h * local_size + local) as u64, 1000 + h as u64])
                .collect();
            if got != expect {
                eprintln!("rank {rank}: all-gather gave {got:?}, expected {expect:?}");
                return ExitCode::FAILURE;
            }
        }
        Err(e) => {
            eprintln!("rank {rank}: {e}");
            return ExitCode::FAILURE;
        }
    }
    println!("rank {rank} host {host} local {local} ok {hash:016x}");
    ExitCode::SUCCESS
}
