//! Checks the hierarchical all-reduce end to end under `mpirun` (run by
//! `worker/tests/mpi_inter_host.rs`): every MPI process plays local rank `rank % L` of host
//! `rank / L` (`L` = `MOMAD_LOCAL_SIZE`, default 1), joins its host's own iceoryx2 job (one
//! shared-memory job per simulated host) with an `MpiInterHost` on the communicator of its
//! local rank, and runs several all-reduces of 100 003 floats whose sums depend on the order of
//! the additions, then an all-gather, a barrier and a divergence check over every host. Each
//! all-reduce must equal, bit for bit on every process, `(Σ_h (Σ_l x[h·L + l])) · scale` added
//! left to right (the local ranks of a host first, then the hosts in order). Prints one line per
//! process (`rank R host H local L ok HASH`) and exits non-zero on any difference.
//!
//! With `MOMAD_AGENTS=1` every MPI process is instead the agent of one host, as in the
//! multi-host process model: MPI runs with `MPI_THREAD_MULTIPLE`, the agent runs `L` bridge
//! threads (each `serve_bridge` with an MPI leg on its own duplicate of the world) and `L`
//! worker threads that are not MPI users: they reach the other hosts only through their bridge
//! (`BridgeInterHost`). The same checks hold, and one line is printed per worker.

use std::process::ExitCode;
use std::time::Duration;

use momad_worker::collective::{
    BridgeInterHost, ChunkLayout, Collective, CollectiveError, IceoryxCollective, JobSpec,
    MpiInterHost, SimulatedHosts, agreed_job_stem, cleanup_job, serve_bridge,
};
use mpi::topology::Color;
use mpi::traits::{Communicator, CommunicatorCollectives};

const N: usize = 100_003;
const SCALE: f32 = 0.125;

/// What global rank `g` contributes at element `i` of `step`: rank 0 large, the others small,
/// so the association of the additions shows in the result.
fn input(g: usize, step: u64, i: usize) -> f32 {
    if g == 0 {
        1.0e8 + (i % 3) as f32 * 8.0
    } else {
        ((i * 7 + g * 13 + step as usize) % 101) as f32 * 0.37 - 3.3
    }
}

/// The expected result at element `i`: local ranks summed per host, then hosts in order.
fn expected(hosts: usize, local_size: usize, step: u64, i: usize) -> f32 {
    let host_sum = |h: usize| {
        (1..local_size).fold(input(h * local_size, step, i), |acc, l| {
            acc + input(h * local_size + l, step, i)
        })
    };
    (1..hosts).fold(host_sum(0), |acc, h| acc + host_sum(h)) * SCALE
}

fn run(
    coll: &mut IceoryxCollective,
    hosts: usize,
    local_size: usize,
    global: usize,
) -> Result<u64, String> {
    if (coll.rank(), coll.world_size()) != (global, hosts * local_size) {
        return Err(format!(
            "rank {global}: the collective says rank {} of {}",
            coll.rank(),
            coll.world_size()
        ));
    }
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for step in 0..3u64 {
        let buf = coll.send_buffer().map_err(|e| e.to_string())?;
        for (i, x) in buf.iter_mut().enumerate() {
            *x = input(global, step, i);
        }
        let reduced = coll
            .all_reduce(step, SCALE)
            .map_err(|e| e.to_string())?
            .to_vec();
        for (i, x) in reduced.iter().enumerate() {
            let want = expected(hosts, local_size, step, i);
            if x.to_bits() != want.to_bits() {
                return Err(format!(
                    "step {step}, element {i}: {x} but the per-host, host-order sum is {want}"
                ));
            }
            hash = (hash ^ u64::from(x.to_bits())).wrapping_mul(0x0100_0000_01b3);
        }
    }
    let gathered = coll
        .all_gather_u64(3, 100 + global as u64)
        .map_err(|e| e.to_string())?;
    let want: Vec<u64> = (0..hosts * local_size).map(|g| 100 + g as u64).collect();
    if gathered != want {
        return Err(format!("all-gather gave {gathered:?}, expected {want:?}"));
    }
    coll.barrier(4).map_err(|e| e.to_string())?;
    let last = hosts * local_size - 1;
    match coll.verify_identical_u64(5, u64::from(global == last)) {
        Err(CollectiveError::Diverged { differing, .. }) if differing == vec![last] => {}
        other => return Err(format!("divergence of rank {last} not reported: {other:?}")),
    }
    Ok(hash)
}

/// The spec of a job of this check: long timeouts (the ranks share two cores).
fn check_spec(job: &str, rank: usize, world: usize, n: usize) -> JobSpec {
    JobSpec {
        timeout: Duration::from_secs(60),
        connect_timeout: Duration::from_secs(60),
        ..JobSpec::new(job, rank, world, n)
    }
}

/// One agent per MPI process: `local_size` bridge threads and as many worker threads.
fn agent_main(local_size: usize) -> ExitCode {
    let Some((universe, threading)) = mpi::initialize_with_threading(mpi::Threading::Multiple)
    else {
        eprintln!("MPI is already initialised");
        return ExitCode::FAILURE;
    };
    let world = universe.world();
    let (host, hosts) = (world.rank() as usize, world.size() as usize);
    if threading != mpi::Threading::Multiple {
        eprintln!("host {host}: MPI provides {threading:?}, the agents need Multiple");
        return ExitCode::FAILURE;
    }
    let stem = agreed_job_stem(&world, "ma");
    let job = format!("{stem}-h{host}");
    let layout = ChunkLayout::new(N, local_size);
    // The bridge job of each local rank: its worker and its bridge join it.
    let pairs: Vec<JobSpec> = (0..local_size)
        .map(|l| check_spec(&format!("{stem}-x{host}{l}"), 0, 2, layout.chunk(l).len()))
        .collect();
    let mut bridges = Vec::new();
    for (l, pair) in pairs.iter().cloned().enumerate() {
        // Duplicated here, in the same order on every agent (a collective call).
        let Some(mut leg) = MpiInterHost::for_threads(world.duplicate(), host * local_size + l)
        else {
            eprintln!("host {host}: MPI_THREAD_MULTIPLE is not in effect");
            return ExitCode::FAILURE;
        };
        bridges.push(std::thread::spawn(move || {
            serve_bridge(&pair, &mut *leg).map_err(|e| e.to_string())
        }));
    }
    let workers: Vec<_> = pairs
        .iter()
        .cloned()
        .enumerate()
        .map(|(l, pair)| {
            let job = job.clone();
            std::thread::spawn(move || {
                let global = host * local_size + l;
                BridgeInterHost::connect(&pair, host, hosts)
                    .and_then(|leg| {
                        IceoryxCollective::connect_across_hosts(
                            check_spec(&job, l, local_size, N),
                            Box::new(leg),
                        )
                    })
                    .map_err(|e| e.to_string())
                    .and_then(|mut coll| run(&mut coll, hosts, local_size, global))
            })
        })
        .collect();
    let mut status = ExitCode::SUCCESS;
    for (l, w) in workers.into_iter().enumerate() {
        let global = host * local_size + l;
        match w.join() {
            Ok(Ok(hash)) => println!("rank {global} host {host} local {l} ok {hash:016x}"),
            Ok(Err(e)) => {
                eprintln!("rank {global} (host {host}, local rank {l}): {e}");
                status = ExitCode::FAILURE;
            }
            Err(_) => {
                eprintln!("rank {global}: worker thread panicked");
                status = ExitCode::FAILURE;
            }
        }
    }
    for (l, b) in bridges.into_iter().enumerate() {
        match b.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                eprintln!("host {host}, bridge {l}: {e}");
                status = ExitCode::FAILURE;
            }
            Err(_) => {
                eprintln!("host {host}, bridge {l}: panicked");
                status = ExitCode::FAILURE;
            }
        }
    }
    world.barrier();
    let _ = cleanup_job(&job);
    for pair in &pairs {
        let _ = cleanup_job(&pair.job_id);
    }
    status
}

fn main() -> ExitCode {
    if std::env::var("MOMAD_AGENTS").as_deref() == Ok("1") {
        return agent_main(SimulatedHosts::local_size_from_env().max(1));
    }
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
    // One job id per simulated host (one shm job each).
    let job = format!("{}-h{host}", agreed_job_stem(&world, "mh"));
    let Some(comm) = world.split_by_color(Color::with_value(local as i32)) else {
        eprintln!("rank {rank}: split by local rank failed");
        return ExitCode::FAILURE;
    };
    let spec = check_spec(&job, local, local_size, N);
    let result =
        IceoryxCollective::connect_across_hosts(spec, Box::new(MpiInterHost::new(comm, rank)))
            .map_err(|e| e.to_string())
            .and_then(|mut coll| run(&mut coll, hosts, local_size, rank));
    // Every process has dropped its collective before local rank 0 removes the host's files.
    world.barrier();
    if local == 0
        && let Err(e) = cleanup_job(&job)
    {
        eprintln!("rank {rank}: cleanup of {job}: {e}");
    }
    match result {
        Ok(hash) => {
            println!("rank {rank} host {host} local {local} ok {hash:016x}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rank {rank} (host {host}, local rank {local}): {e}");
            ExitCode::FAILURE
        }
    }
}
