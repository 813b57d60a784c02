//! [`MpiInterHost`]: [`InterHost`] over MPI (feature `mpi`; OpenMPI through the `mpi` crate).
//!
//! One instance per local rank `l`, on a communicator that holds the local rank `l` of every
//! host, ordered by host. Per call: an all-gather of `(step, chunk length)` (so hosts in
//! different steps or with different layouts fail instead of summing the wrong buffers), an
//! `MPI_Alltoall` that sends piece `j` of the padded chunk to host `j`, the host-order sum of the
//! `H` pieces received ([`HostPieces::finish_piece`], the same kernel as the shared-memory
//! reduce), and an `MPI_Allgather` of the finished pieces. `MPI_Allreduce` is not used: its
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

impl MpiInterHost {
    /// Uses `comm`, whose ranks are the hosts in host order (e.g. the world split by local
    /// rank); `rank` is this process's global rank, named in errors.
    pub fn new(comm: SimpleCommunicator, rank: usize) -> Self {
        Self { comm, rank }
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
        let mut agreed = vec![0u64; 2 * hosts];
        self.comm
            .all_gather_into(&[step, chunk.len() as u64][..], &mut agreed[..]);
        for (h, pair) in agreed.chunks_exact(2).enumerate() {
            if pair[0] != step {
                return Err(CollectiveError::StepMismatch {
                    rank: h,
                    observer: self.host(),
                    step,
                    peer_step: pair[0],
                    op: CollectiveOp::AllReduce,
                });
            }
            if pair[1] != chunk.len() as u64 {
                return Err(CollectiveError::Transport {
                    rank: self.rank,
                    step,
                    op: CollectiveOp::AllReduce,
                    action: "agree on the chunk length with the other hosts",
                    detail: format!(
                        "host {h} has {} floats, host {} has {}",
                        pair[1],
                        self.host(),
                        chunk.len()
                    ),
                });
            }
        }
        let layout = HostPieces::new(chunk.len(), hosts);
        let padded = layout.pad(chunk);
        let mut received = vec![0.0f32; layout.padded()];
        self.comm.all_to_all_into(&padded[..], &mut received[..]);
        let mut mine = vec![0.0f32; layout.piece];
        layout.finish_piece(&received, scale, &mut mine);
        let mut gathered = vec![0.0f32; layout.padded()];
        self.comm.all_gather_into(&mine[..], &mut gathered[..]);
        chunk.copy_from_slice(&gathered[..layout.len]);
        Ok(())
    }
}
