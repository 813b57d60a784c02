//! [`MpiInterHost`]: [`InterHost`] over MPI (feature `mpi`; OpenMPI through the `mpi` crate).
//!
//! One instance per local rank `l`, on a communicator that holds the local rank `l` of every
//! host, ordered by host. Per call: an all-gather of `(step, chunk length)` (so hosts in
//! different steps or with different layouts fail instead of summing the wrong buffers), an
//! `MPI_Alltoall` that sends piece `j` of the padded chunk to host `j`, the host-order sum of the
//! `H` pieces received ([`HostPieces::finish_piece`], the same kernel as the shared-memory
//! reduce), and an `MPI_Allgather` of the finished pieces. [`InterHost::all_gather_u64`] is the
//! same agreement followed by one `MPI_Allgather`. `MPI_Allreduce` is not used: its
//! order of additions is unspecified.
//!
//! MPI errors are fatal (the default error handler aborts the job), which is what the
//! multi-host fault model wants from the transport (`docs/multi_host.md`).

use mpi::topology::SimpleCommunicator;
use mpi::traits::{Communicator, CommunicatorCollectives};

use super::error::{CollectiveError, CollectiveOp};
use super::inter_host::{HostPieces, InterHost};

/// The sum over hosts of one local rank's chunk, over an MPI communicator.
pub struct MpiInterHost {
    comm: SimpleCommunicator,
    /// Global rank of this process, for error messages.
    rank: usize,
    /// Buffers of the exchange, kept between calls (a fresh 100 MB `Vec` per step costs its
    /// page faults every time).
    padded: Vec<f32>,
    received: Vec<f32>,
    finished: Vec<f32>,
    gathered: Vec<f32>,
}

impl std::fmt::Debug for MpiInterHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpiInterHost")
            .field("host", &self.host())
            .field("hosts", &self.hosts())
            .field("rank", &self.rank)
            .finish()
    }
}

/// An [`MpiInterHost`] that may move to another thread: the bridge threads of an agent each own
/// one (`docs/multi_host.md`). Made only by [`MpiInterHost::for_threads`], which requires MPI
/// initialised with `MPI_THREAD_MULTIPLE`.
pub struct ThreadedMpiInterHost(MpiInterHost);

// SAFETY: an MPI communicator handle may be used from any thread, by one thread at a time, when
// MPI runs with MPI_THREAD_MULTIPLE (MPI 4.1 §11.6); `for_threads` checks that level, and the
// wrapper is `!Sync`, so one thread at a time uses it.
unsafe impl Send for ThreadedMpiInterHost {}

impl std::ops::Deref for ThreadedMpiInterHost {
    type Target = MpiInterHost;
    fn deref(&self) -> &MpiInterHost {
        &self.0
    }
}

impl std::ops::DerefMut for ThreadedMpiInterHost {
    fn deref_mut(&mut self) -> &mut MpiInterHost {
        &mut self.0
    }
}

impl std::fmt::Debug for ThreadedMpiInterHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl InterHost for ThreadedMpiInterHost {
    fn host(&self) -> usize {
        self.0.host()
    }

    fn hosts(&self) -> usize {
        self.0.hosts()
    }

    fn reduce_chunk(
        &mut self,
        step: u64,
        chunk: &mut [f32],
        scale: f32,
    ) -> Result<(), CollectiveError> {
        self.0.reduce_chunk(step, chunk, scale)
    }

    fn all_gather_u64(&mut self, step: u64, values: &[u64]) -> Result<Vec<u64>, CollectiveError> {
        self.0.all_gather_u64(step, values)
    }
}

impl MpiInterHost {
    /// [`new`](Self::new) for use on another thread, or `None` unless MPI runs with
    /// `MPI_THREAD_MULTIPLE` (`mpi::initialize_with_threading(Threading::Multiple)`).
    pub fn for_threads(comm: SimpleCommunicator, rank: usize) -> Option<ThreadedMpiInterHost> {
        (mpi::environment::threading_support() == mpi::Threading::Multiple)
            .then(|| ThreadedMpiInterHost(Self::new(comm, rank)))
    }

    /// Uses `comm`, whose ranks are the hosts in host order (e.g. the world split by local
    /// rank); `rank` is this process's global rank, named in errors.
    pub fn new(comm: SimpleCommunicator, rank: usize) -> Self {
        Self {
            comm,
            rank,
            padded: Vec::new(),
            received: Vec::new(),
            finished: Vec::new(),
            gathered: Vec::new(),
        }
    }
}

impl InterHost for MpiInterHost {
    fn host(&self) -> usize {
        self.comm.rank() as usize
    }

    fn hosts(&self) -> usize {
        self.comm.size() as usize
    }

    fn reduce_chunk(
        &mut self,
        step: u64,
        chunk: &mut [f32],
        scale: f32,
    ) -> Result<(), CollectiveError> {
        let hosts = self.hosts();
        self.agree(CollectiveOp::AllReduce, step, chunk.len(), "floats")?;
        let layout = HostPieces::new(chunk.len(), hosts);
        let exact = layout.padded() == layout.len;
        self.received.resize(layout.padded(), 0.0);
        self.finished.resize(layout.piece, 0.0);
        if exact {
            // No padding: send from and gather into the chunk itself.
            self.comm.all_to_all_into(&*chunk, &mut self.received[..]);
        } else {
            self.padded.resize(layout.padded(), 0.0);
            self.padded[..layout.len].copy_from_slice(chunk);
            self.padded[layout.len..].fill(0.0);
            self.comm
                .all_to_all_into(&self.padded[..], &mut self.received[..]);
        }
        layout.finish_piece(&self.received, scale, &mut self.finished);
        if exact {
            self.comm.all_gather_into(&self.finished[..], chunk);
        } else {
            self.gathered.resize(layout.padded(), 0.0);
            self.comm
                .all_gather_into(&self.finished[..], &mut self.gathered[..]);
            chunk.copy_from_slice(&self.gathered[..layout.len]);
        }
        Ok(())
    }

    fn all_gather_u64(&mut self, step: u64, values: &[u64]) -> Result<Vec<u64>, CollectiveError> {
        self.agree(CollectiveOp::AllGather, step, values.len(), "values")?;
        let mut gathered = vec![0u64; self.hosts() * values.len()];
        self.comm.all_gather_into(values, &mut gathered[..]);
        Ok(gathered)
    }
}

impl MpiInterHost {
    /// All-gathers `(step, len)` and fails unless every host is in `step` with `len` `unit`s.
    fn agree(
        &self,
        op: CollectiveOp,
        step: u64,
        len: usize,
        unit: &str,
    ) -> Result<(), CollectiveError> {
        let mut agreed = vec![0u64; 2 * self.hosts()];
        self.comm
            .all_gather_into(&[step, len as u64][..], &mut agreed[..]);
        for (h, pair) in agreed.chunks_exact(2).enumerate() {
            if pair[0] != step {
                return Err(CollectiveError::StepMismatch {
                    rank: h,
                    observer: self.host(),
                    step,
                    peer_step: pair[0],
                    op,
                });
            }
            if pair[1] != len as u64 {
                return Err(CollectiveError::Transport {
                    rank: self.rank,
                    step,
                    op,
                    action: "agree on the message length with the other hosts",
                    detail: format!(
                        "host {h} has {} {unit}, host {} has {len}",
                        pair[1],
                        self.host(),
                    ),
                });
            }
        }
        Ok(())
    }
}
