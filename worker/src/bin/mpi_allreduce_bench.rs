//! The multi-host all-reduce benchmark behind `momad bench allreduce --hosts H`, run under
//! `mpirun -np H·L` (`L` = `MOMAD_LOCAL_SIZE`, default 1): every MPI process plays local rank
//! `rank % L` of host `rank / L` (one iceoryx2 shared-memory job per host) and, per buffer size,
//! times in the same run and over the same processes
//! - `hierarchical`: momad's all-reduce across hosts (`IceoryxCollective::connect_across_hosts`
//!   with `MpiInterHost`: shared memory inside a host, MPI between hosts, fixed sum order), and
//! - `mpi_allreduce`: `MPI_Allreduce(send, recv, …, MPI_SUM)` over all processes (distinct
//!   send and receive buffers: the `mpi` crate has no in-place form),
//!
//! alternating the two per iteration. Each iteration fills the buffer (not timed), meets in an
//! MPI barrier (not timed), and times one all-reduce; its time is the maximum over the
//! processes. Rank 0 prints one JSON object per size and method with the median over the timed
//! iterations after the warm-up ones:
//! `{"bench":"allreduce_hosts","method":"hierarchical","hosts":2,"local_size":1,"bytes":…,"median_ms":…,"gbps":…}`.
//!
//! Arguments: `--sizes-mib 64,256 --warmup 3 --iters 10`.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use momad_worker::collective::{
    Collective, IceoryxCollective, JobSpec, MpiInterHost, SimulatedHosts, agreed_job_stem,
    cleanup_job,
};
use mpi::collective::SystemOperation;
use mpi::topology::{Color, SimpleCommunicator};
use mpi::traits::{Communicator, CommunicatorCollectives};

/// Benchmark settings from the command line.
struct Args {
    sizes_mib: Vec<usize>,
    warmup: usize,
    iters: usize,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        sizes_mib: vec![64, 256],
        warmup: 3,
        iters: 10,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
        let number = |v: &str| v.parse::<usize>().map_err(|e| format!("{flag} {v:?}: {e}"));
        match flag.as_str() {
            "--sizes-mib" => {
                args.sizes_mib = value.split(',').map(number).collect::<Result<_, _>>()?;
            }
            "--warmup" => args.warmup = number(&value)?,
            "--iters" => args.iters = number(&value)?.max(1),
            other => return Err(format!("unknown argument {other}")),
        }
    }
    if args.sizes_mib.contains(&0) {
        return Err("--sizes-mib: sizes must be positive".into());
    }
    Ok(args)
}

/// The slowest process's time of one timed operation (seconds).
fn slowest(world: &SimpleCommunicator, secs: f64) -> f64 {
    let mut max = 0.0f64;
    world.all_reduce_into(&secs, &mut max, SystemOperation::max());
    max
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Times both methods at one size; returns the median seconds of (hierarchical, MPI).
fn bench_size(
    world: &SimpleCommunicator,
    coll: &mut IceoryxCollective,
    floats: usize,
    args: &Args,
) -> Result<(f64, f64), String> {
    let rank = world.rank() as usize;
    let mut plain = vec![0.0f32; floats];
    let mut summed = vec![0.0f32; floats];
    let (mut hier, mut mpi) = (Vec::new(), Vec::new());
    for iter in 0..args.warmup + args.iters {
        let buf = coll.send_buffer().map_err(|e| e.to_string())?;
        for (i, x) in buf.iter_mut().enumerate() {
            *x = ((i + rank + iter) % 17) as f32;
        }
        world.barrier();
        let t0 = Instant::now();
        let reduced = coll
            .all_reduce(iter as u64, 1.0)
            .map_err(|e| e.to_string())?;
        std::hint::black_box(reduced.len());
        drop(reduced);
        let h = slowest(world, t0.elapsed().as_secs_f64());

        for (i, x) in plain.iter_mut().enumerate() {
            *x = ((i + rank + iter) % 17) as f32;
        }
        world.barrier();
        let t0 = Instant::now();
        world.all_reduce_into(&plain[..], &mut summed[..], SystemOperation::sum());
        std::hint::black_box(summed[0]);
        let m = slowest(world, t0.elapsed().as_secs_f64());
        if iter >= args.warmup {
            hier.push(h);
            mpi.push(m);
        }
    }
    Ok((median(hier), median(mpi)))
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("mpi_allreduce_bench: {e}");
            return ExitCode::FAILURE;
        }
    };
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
    let job = format!("{}-h{host}", agreed_job_stem(&world, "mb"));
    let mut status = ExitCode::SUCCESS;
    for &mib in &args.sizes_mib {
        let floats = mib << 18;
        let size_job = format!("{job}-{mib}");
        let spec = JobSpec {
            timeout: Duration::from_secs(120),
            connect_timeout: Duration::from_secs(60),
            ..JobSpec::new(&size_job, local, local_size, floats)
        };
        // One communicator per local rank and size: the collective owns it.
        let result = match world.split_by_color(Color::with_value(local as i32)) {
            None => Err("split by local rank failed".to_string()),
            Some(c) => {
                IceoryxCollective::connect_across_hosts(spec, Box::new(MpiInterHost::new(c, rank)))
                    .map_err(|e| e.to_string())
                    .and_then(|mut coll| bench_size(&world, &mut coll, floats, &args))
            }
        };
        // Every process has dropped its collective before local rank 0 removes the files.
        world.barrier();
        if local == 0 {
            let _ = cleanup_job(&size_job);
        }
        match result {
            Ok((h, m)) if rank == 0 => {
                let bytes = floats * 4;
                for (method, secs) in [("hierarchical", h), ("mpi_allreduce", m)] {
                    println!(
                        "{{\"bench\":\"allreduce_hosts\",\"method\":\"{method}\",\"hosts\":{hosts},\"local_size\":{local_size},\"bytes\":{bytes},\"median_ms\":{:.3},\"gbps\":{:.3}}}",
                        secs * 1e3,
                        bytes as f64 / secs / 1e9
                    );
                }
            }
            Ok(_) => {}
            Err(e) => {
                eprintln!("rank {rank} (host {host}), {mib} MiB: {e}");
                status = ExitCode::FAILURE;
                break;
            }
        }
    }
    status
}
