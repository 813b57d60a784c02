//! [`SimulatedHosts`]: how the MPI check and benchmark binaries (`worker/src/bin/mpi_*.rs`) cut
//! the processes of one `mpirun` on one machine into simulated hosts (feature `mpi`).

use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator, Root};

/// Why the processes of an `mpirun` could not be placed on simulated hosts.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimulatedHostsError {
    /// `mpi::initialize` found MPI initialised already.
    #[error("MPI is already initialised")]
    AlreadyInitialised,
    /// The world does not divide into hosts of `MOMAD_LOCAL_SIZE` ranks.
    #[error("{processes} processes cannot be split into hosts of {local_size} (MOMAD_LOCAL_SIZE)")]
    Split {
        /// Processes in the world.
        processes: usize,
        /// Ranks per host asked for.
        local_size: usize,
    },
}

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
    /// MPI was initialised already, or the processes do not split into hosts.
    pub fn init() -> Result<(Universe, Self), SimulatedHostsError> {
        let universe = mpi::initialize().ok_or(SimulatedHostsError::AlreadyInitialised)?;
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
    /// [`SimulatedHostsError::Split`] when the world's size is not a multiple of the local size.
    pub fn of(world: &SimpleCommunicator) -> Result<Self, SimulatedHostsError> {
        let (rank, size) = (world.rank() as usize, world.size() as usize);
        let local_size = Self::local_size_from_env();
        if local_size == 0 || size % local_size != 0 {
            return Err(SimulatedHostsError::Split {
                processes: size,
                local_size,
            });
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
