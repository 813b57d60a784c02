//! The data plane: collectives between the worker processes of one job.
//!
//! [`Collective`] is the interface the training step uses; [`IceoryxCollective`] implements it
//! over iceoryx2 shared memory on one host. Between hosts, [`InterHost`] sums one local rank's
//! chunk over the hosts in host order (`MpiInterHost` with the `mpi` feature), and
//! [`IceoryxCollective::connect_across_hosts`] runs it inside the all-reduce; a worker process
//! reaches the agent that holds MPI through [`BridgeInterHost`] / [`serve_bridge`]; the agents
//! are `momad train --launcher mpi` (`docs/multi_host.md`).
//!
//! One collective per step carries everything the ranks must agree on: the worker writes its
//! flattened gradients, a tail of loss terms and a non-finite flag into the send buffer
//! ([`Collective::send_buffer`], `n_floats` long, fixed at construction), calls
//! [`Collective::all_reduce`] with `scale = 1 / global_samples`, and reads the result in place
//! through [`Reduced`]. The sum is taken in rank order, so every rank gets bit-identical results.
//!
//! This module does not own processes, signals or the optimizer: the coordinator starts the
//! ranks, calls [`cleanup_job`] after they are gone, and decides what to do with an error.

mod bridge;
mod chunk_layout;
mod error;
mod iceoryx;
mod inter_host;
mod job_resources;
mod job_spec;
#[cfg(feature = "mpi")]
mod mpi_inter_host;
mod reduce_kernel;
mod reduced;
#[cfg(feature = "mpi")]
mod simulated_hosts;
#[cfg(test)]
mod thread_hosts;

pub mod bench;

pub use bridge::{BridgeInterHost, bridge_job_id, host_job_id, launch_id, serve_bridge};
pub use chunk_layout::{CHUNK_ALIGN_FLOATS, ChunkLayout};
pub use error::{CollectiveError, CollectiveOp};
pub use iceoryx::IceoryxCollective;
pub use inter_host::{HostPieces, InterHost, SingleHost, host_order_sum};
pub use job_resources::{
    CleanupReport, STALE_JOB_GRACE, cleanup_job, cleanup_job_in, cleanup_stale_jobs, job_config,
    job_shm_files, leave_job, leave_job_in,
};
pub use job_spec::{
    DEFAULT_CONNECT_TIMEOUT, DEFAULT_LIVENESS_INTERVAL, DEFAULT_SPIN, DEFAULT_TIMEOUT, JobSpec,
    MAX_JOB_ID_LEN, MAX_RUNTIME_DIR_LEN, RuntimeDirError, SOCKET_PATH_LIMIT, SpecError,
    default_runtime_dir, ensure_private_runtime_dir,
};
#[cfg(feature = "mpi")]
pub use mpi_inter_host::{MpiInterHost, ThreadedMpiInterHost};
pub use reduce_kernel::{STREAMING_MIN_FLOATS, reduce_into, reduce_into_slice};
pub use reduced::Reduced;
#[cfg(feature = "mpi")]
pub use simulated_hosts::{SimulatedHosts, SimulatedHostsError, agreed_job_stem};

/// Collective operations among the `world_size` ranks of one job.
///
/// Every rank must call the same operations with the same `step` numbers in the same order
/// (a rank that skips one makes its peers fail with [`CollectiveError::Timeout`] or
/// [`CollectiveError::StepMismatch`]; none of them hangs). After any error the collective is
/// unusable; see [`CollectiveError`].
pub trait Collective {
    /// This process's rank, `0..world_size()`.
    fn rank(&self) -> usize;

    /// Number of ranks in the job.
    fn world_size(&self) -> usize;

    /// Length in floats of the send buffer and of every reduced result.
    fn n_floats(&self) -> usize;

    /// The rank's send buffer for the next [`all_reduce`](Self::all_reduce), `n_floats()` long.
    /// Write the step's data into it in place; repeated calls before the all-reduce return the
    /// same buffer.
    ///
    /// Its contents on first access are unspecified (typically data of an earlier step):
    /// overwrite every element.
    ///
    /// # Errors
    /// [`CollectiveError::Transport`] if no buffer can be allocated,
    /// [`CollectiveError::Unusable`] after an earlier failure.
    fn send_buffer(&mut self) -> Result<&mut [f32], CollectiveError>;

    /// Sums the send buffers of all ranks (adding in rank order, so the result is
    /// bit-identical on every rank), multiplies the sum by `scale` (e.g. `1 / global_samples`)
    /// and returns it for reading in place. Consumes the send buffer.
    ///
    /// # Errors
    /// [`CollectiveError::PeerDead`]/[`CollectiveError::PeerLeft`] when a peer is gone,
    /// [`CollectiveError::Timeout`] when a live peer sends nothing within the timeout,
    /// [`CollectiveError::NoSendBuffer`] without a prior [`send_buffer`](Self::send_buffer),
    /// and the other variants documented on [`CollectiveError`].
    fn all_reduce(&mut self, step: u64, scale: f32) -> Result<Reduced<'_>, CollectiveError>;

    /// Returns once every rank has called `barrier(step)`.
    ///
    /// # Errors
    /// As [`all_reduce`](Self::all_reduce).
    fn barrier(&mut self, step: u64) -> Result<(), CollectiveError>;

    /// Exchanges one `u64` per rank; returns all of them in rank order, identical on every rank.
    ///
    /// # Errors
    /// As [`all_reduce`](Self::all_reduce).
    fn all_gather_u64(&mut self, step: u64, value: u64) -> Result<Vec<u64>, CollectiveError>;

    /// Checks that every rank holds the same `value` (e.g. a hash of its parameters).
    ///
    /// # Errors
    /// [`CollectiveError::Diverged`] naming the ranks whose value differs from rank 0's, or any
    /// error of [`all_gather_u64`](Self::all_gather_u64).
    fn verify_identical_u64(&mut self, step: u64, value: u64) -> Result<(), CollectiveError> {
        let values = self.all_gather_u64(step, value)?;
        let differing: Vec<usize> = values
            .iter()
            .enumerate()
            .filter(|(_, v)| **v != values[0])
            .map(|(r, _)| r)
            .collect();
        if differing.is_empty() {
            Ok(())
        } else {
            Err(CollectiveError::Diverged {
                step,
                differing,
                values,
            })
        }
    }
}
