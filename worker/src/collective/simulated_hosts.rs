//! [`SimulatedHosts`]: how the MPI check and benchmark binaries (`worker/src/bin/mpi_*.rs`) cut
//! the processes of one `mpirun` on one machine into simulated hosts (feature `mpi`).

use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator, Root};

/// The place of this MPI process among `hosts` simulated hosts of `local_size` ranks each:
/// process `r` is local rank `r % L` of host `r / L`, with `L` from `MOMAD_LOCAL_SIZE`
/// (default 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimulatedHosts {
    /// This process's rank in the world.
    pub rank: usize,
    /// Its host.
    pub host: usize,
    /// Its local rank.
    pub local: usize,
    /// Number of hosts.
    pub hosts: usize,
    /// Ranks per host.
    pub local_size: usize,
}

impl SimulatedHosts {
    /// Initialises MPI (single-threaded) and places this process.
    ///
    /// # Errors
    /// A message when MPI was initialised already or the processes do not split into hosts.
    pub fn init() -> Result<(Universe, Self), String> {
        let universe = mpi::initialize().ok_or("MPI is already initialised")?;
        let me = Self::of(&universe.world())?;
        Ok((universe, me))
    }

    /// The ranks per host from `MOMAD_LOCAL_SIZE` (1 when unset or unreadable).
    pub fn local_size_from_env() -> usize {
        std::env::var("MOMAD_LOCAL_SIZE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1)
    }

    /// The layout of `world` with [`local_size_from_env`](Self::local_size_from_env) ranks per
    /// host.
    ///
    /// # Errors
    /// A message when the world's size is not a multiple of the local size.
    pub fn of(world: &SimpleCommunicator) -> Result<Self, String> {
        let (rank, size) = (world.rank() as usize, world.size() as usize);
        let local_size = Self::local_size_from_env();
        if local_size == 0 || size % local_size != 0 {
            return Err(format!(
                "{size} processes cannot be split into hosts of {local_size}"
            ));
        }
        Ok(Self {
            rank,
            host: rank / local_size,
            local: rank % local_size,
            hosts: size / local_size,
            local_size,
        })
    }
}

/// A job-id stem every process of `world` agrees on: `prefix` and world rank 0's pid (a
/// collective call). Each simulated host appends its own suffix.
pub fn agreed_job_stem(world: &SimpleCommunicator, prefix: &str) -> String {
    let mut base = u64::from(std::process::id());
    world.process_at_rank(0).broadcast_into(&mut base);
    format!("{prefix}{base}")
}
