//! The one error type of the collective: [`CollectiveError`], and [`CollectiveOp`], the
//! operation a rank was in when it failed.

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use super::job_spec::SpecError;

/// The collective operation that was running when an error occurred.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CollectiveOp {
    /// The all-reduce of the step's buffer.
    AllReduce,
    /// A barrier.
    Barrier,
    /// The exchange of one `u64` per rank.
    AllGather,
}

impl fmt::Display for CollectiveOp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            CollectiveOp::AllReduce => "all-reduce",
            CollectiveOp::Barrier => "barrier",
            CollectiveOp::AllGather => "all-gather",
        })
    }
}

/// Formats a rank list as `1`, `1 and 2` or `0, 1 and 3`.
fn rank_list(list: &[usize]) -> String {
    match list {
        [] => "none".to_string(),
        [one] => one.to_string(),
        [init @ .., last] => {
            let head: Vec<String> = init.iter().map(usize::to_string).collect();
            format!("{} and {last}", head.join(", "))
        }
    }
}

/// Everything that can go wrong in a collective: setting up the job's shared memory, waiting for
/// peers, moving data, cleaning up.
///
/// In the variants, `rank` is the rank the error is about (the dead, silent or misbehaving peer, or
/// this process for local failures) and `observer` the rank that noticed it. After any error from
/// [`Collective::all_reduce`](super::Collective::all_reduce),
/// [`barrier`](super::Collective::barrier) or [`all_gather_u64`](super::Collective::all_gather_u64)
/// the collective is unusable (the ranks no longer agree on where they are in the protocol):
/// drop it, let the coordinator stop the job and restart all ranks from the last checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CollectiveError {
    /// The [`JobSpec`](super::JobSpec) cannot describe a job: a job id with characters other than
    /// ASCII letters, digits and `-`, a rank outside `0..world_size`, an empty buffer, a zero
    /// timeout. Retrying does not help; fix the caller.
    #[error("rank {rank} has an invalid collective job spec: {reason}")]
    InvalidSpec {
        /// The rank whose spec is invalid.
        rank: usize,
        /// What is wrong, naming the field and the value.
        reason: SpecError,
    },

    /// [`cleanup_job`](super::cleanup_job) was given a job id (or runtime directory) that no
    /// job can have. Retrying does not help; pass the id the job was started with.
    #[error("cannot clean up job {job_id:?}: {reason}")]
    InvalidJobId {
        /// The job id as given.
        job_id: String,
        /// What is wrong with it.
        reason: SpecError,
    },

    /// iceoryx2 refused to create or open one of this rank's resources (node, service, port),
    /// for instance because `/dev/shm` is full or not writable, or a memory limit (`ulimit -v`)
    /// stops the mapping of the shared-memory segments. Retrying helps only once the cause
    /// named in `detail` is fixed.
    #[error("rank {rank} of job {job_id} could not {action}: {detail}")]
    Setup {
        /// This rank.
        rank: usize,
        /// The job id.
        job_id: String,
        /// What it tried to do, e.g. "create publisher on service momad/job7/grad/0".
        action: String,
        /// The iceoryx2 error.
        detail: String,
    },

    /// One of the job's services already has all the ports or nodes it allows, so another
    /// process holds this rank's place: almost always a second job started with the same job id
    /// while the first is still running. Retrying does not help; use a different job id or stop
    /// the other job.
    #[error(
        "rank {rank} cannot join job {job_id}: service {service} is already in use by other \
         processes ({detail}); is another job with the same id still running?"
    )]
    JobInUse {
        /// This rank.
        rank: usize,
        /// The job id.
        job_id: String,
        /// The iceoryx2 service name that is full.
        service: String,
        /// The iceoryx2 error.
        detail: String,
    },

    /// Another rank created the job's services with a different `world_size` or `n_floats`
    /// (the ranks were started with different configs). Retrying does not help; start every
    /// rank from the same resolved config.
    #[error(
        "rank {rank} of job {job_id} does not match the other ranks: service {service} was \
         created with a different world_size or buffer length (this rank has world_size \
         {world_size} and n_floats {n_floats})"
    )]
    ShapeMismatch {
        /// This rank.
        rank: usize,
        /// The job id.
        job_id: String,
        /// The iceoryx2 service whose attributes differ.
        service: String,
        /// This rank's world size.
        world_size: usize,
        /// This rank's buffer length in floats.
        n_floats: usize,
    },

    /// Some ranks did not create their ports within the connect timeout: they were not started,
    /// crashed during start-up, or are still loading. Retrying with a longer
    /// [`JobSpec::connect_timeout`](super::JobSpec::connect_timeout) helps only in the last case.
    #[error(
        "rank {observer} of job {job_id} gave up after {waited:?} waiting for rank(s) {} to \
         connect",
        rank_list(missing)
    )]
    RendezvousTimeout {
        /// The rank that waited.
        observer: usize,
        /// The job id.
        job_id: String,
        /// The ranks that never showed up, ascending.
        missing: Vec<usize>,
        /// How long it waited.
        waited: Duration,
    },

    /// A peer's process died (killed, crashed, aborted): iceoryx2 reports its node as dead.
    /// Retrying does not help; restart the job from the last checkpoint.
    #[error("rank {rank} died (its iceoryx2 node is dead) during the {op} of step {step}")]
    PeerDead {
        /// The dead rank.
        rank: usize,
        /// The rank that noticed.
        observer: usize,
        /// The step of the operation.
        step: u64,
        /// The operation.
        op: CollectiveOp,
    },

    /// A peer's iceoryx2 node disappeared: it left the job (dropped its collective and exited,
    /// maybe after an error of its own), or it died and its resources were already cleaned up.
    /// Retrying does not help; look at that rank's own error and restart the job.
    #[error(
        "rank {rank} left the job (its iceoryx2 node no longer exists) during the {op} of step \
         {step}"
    )]
    PeerLeft {
        /// The rank that is gone.
        rank: usize,
        /// The rank that noticed.
        observer: usize,
        /// The step of the operation.
        step: u64,
        /// The operation.
        op: CollectiveOp,
    },

    /// Peers are alive but sent nothing within [`JobSpec::timeout`](super::JobSpec::timeout):
    /// they are stopped (SIGSTOP, a debugger), hung, stuck in a much slower step, or skipped
    /// this collective. Retrying in place does not help; restart the job, or raise the timeout
    /// if steps are legitimately that uneven.
    #[error(
        "rank {observer} waited {waited:?} for rank(s) {} during the {op} of step {step}; they are \
         alive but sent nothing (stopped, hung, or slower than the timeout)",
        rank_list(ranks)
    )]
    Timeout {
        /// The ranks that were waited for, ascending.
        ranks: Vec<usize>,
        /// The rank that waited.
        observer: usize,
        /// The step of the operation.
        step: u64,
        /// The operation.
        op: CollectiveOp,
        /// How long it waited.
        waited: Duration,
    },

    /// A peer sent data for a different step: the ranks disagree on the step number, usually
    /// because one rank skipped or repeated a collective. Retrying does not help; it is a bug
    /// in the training loop.
    #[error(
        "rank {rank} sent data for step {peer_step} while rank {observer} was in the {op} of step \
         {step}; the ranks are out of step (one skipped or repeated a collective)"
    )]
    StepMismatch {
        /// The peer that sent the unexpected step.
        rank: usize,
        /// The rank that noticed.
        observer: usize,
        /// The step the observer is in.
        step: u64,
        /// The step the peer sent.
        peer_step: u64,
        /// The operation.
        op: CollectiveOp,
    },

    /// A peer is in a different operation than this rank at the same point of the protocol
    /// (e.g. a barrier while this rank runs an all-gather). Retrying does not help; the ranks run
    /// different code paths, a bug in the training loop.
    #[error(
        "rank {rank} is in the {peer_op} of step {peer_step} while rank {observer} is in the {op} \
         of step {step}; the ranks run different collectives"
    )]
    OpMismatch {
        /// The peer.
        rank: usize,
        /// The rank that noticed.
        observer: usize,
        /// The step the observer is in.
        step: u64,
        /// The observer's operation.
        op: CollectiveOp,
        /// The peer's operation.
        peer_op: CollectiveOp,
        /// The peer's step.
        peer_step: u64,
    },

    /// A peer sent a payload of the wrong length. The job's services pin the buffer length, so
    /// this means corrupted shared memory or mixed momad versions. Retrying does not help.
    #[error(
        "rank {rank} sent {got} floats where rank {observer} expected {expected} in the {op} of \
         step {step}"
    )]
    LengthMismatch {
        /// The peer that sent the payload.
        rank: usize,
        /// The rank that noticed.
        observer: usize,
        /// The step of the operation.
        step: u64,
        /// The operation.
        op: CollectiveOp,
        /// The expected number of floats.
        expected: usize,
        /// The number received.
        got: usize,
    },

    /// iceoryx2 failed to loan, send, receive or notify: shared memory exhausted, or a send
    /// that could not be delivered within the timeout (the back-pressure handler gave up on a
    /// peer that stopped reading). Retrying in place does not help; restart the job.
    #[error("rank {rank} could not {action} during the {op} of step {step}: {detail}")]
    Transport {
        /// This rank.
        rank: usize,
        /// The step of the operation.
        step: u64,
        /// The operation.
        op: CollectiveOp,
        /// What it tried, e.g. "send its gradient buffer".
        action: &'static str,
        /// The iceoryx2 error.
        detail: String,
    },

    /// `all_reduce` was called without a loaned send buffer. Call
    /// [`Collective::send_buffer`](super::Collective::send_buffer) and write the step's data
    /// into it first. Retrying that way works.
    #[error(
        "rank {rank} called all_reduce for step {step} without a send buffer; call send_buffer() \
         and write the data into it first"
    )]
    NoSendBuffer {
        /// This rank.
        rank: usize,
        /// The step.
        step: u64,
    },

    /// An earlier collective on this rank failed, so the ranks no longer agree on the protocol
    /// state. Retrying does not help; drop the collective and restart the job.
    #[error(
        "rank {rank} cannot run the {op} of step {step}: an earlier collective failed ({cause})"
    )]
    Unusable {
        /// This rank.
        rank: usize,
        /// The step that was attempted.
        step: u64,
        /// The operation that was attempted.
        op: CollectiveOp,
        /// The message of the first error.
        cause: String,
    },

    /// The ranks exchanged a value that must be identical on every rank (e.g. a parameter hash)
    /// and it is not: the replicas have diverged. Retrying does not help; restart from the last
    /// checkpoint and look for non-determinism.
    #[error(
        "ranks disagree at step {step}: rank(s) {} hold a value different from rank 0's \
         (values in rank order: {values:?})",
        rank_list(differing)
    )]
    Diverged {
        /// The step of the check.
        step: u64,
        /// The ranks whose value differs from rank 0's, ascending.
        differing: Vec<usize>,
        /// Every rank's value, in rank order.
        values: Vec<u64>,
    },

    /// A read of the reduced buffer asked for floats outside it. A bug in the caller.
    #[error(
        "floats {start}..{end} are outside the reduced buffer of step {step}, which has {len} floats"
    )]
    OutOfRange {
        /// The step of the reduced buffer.
        step: u64,
        /// The buffer length.
        len: usize,
        /// First requested index.
        start: usize,
        /// One past the last requested index.
        end: usize,
    },

    /// [`cleanup_job`](super::cleanup_job) found processes of the job still alive. Stop (or kill)
    /// them first, then retry.
    #[error("job {job_id} still has live processes ({}); stop them before cleaning up", alive.join(", "))]
    JobStillRunning {
        /// The job id.
        job_id: String,
        /// Names of the live iceoryx2 nodes (`<job>-r<rank>`).
        alive: Vec<String>,
    },

    /// A file or directory of the job could not be removed or listed. Retrying helps only once
    /// the cause (permissions, a busy mount) is fixed.
    #[error("could not clean up {} of job {job_id}: {source}", path.display())]
    Cleanup {
        /// The job id.
        job_id: String,
        /// The path that failed.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peer_dead_reads_as_a_sentence_naming_rank_and_step() {
        let err = CollectiveError::PeerDead {
            rank: 1,
            observer: 0,
            step: 17,
            op: CollectiveOp::AllReduce,
        };
        assert_eq!(
            err.to_string(),
            "rank 1 died (its iceoryx2 node is dead) during the all-reduce of step 17"
        );
    }

    #[test]
    fn timeout_lists_every_rank_waited_for() {
        let err = CollectiveError::Timeout {
            ranks: vec![1, 2, 4],
            observer: 0,
            step: 3,
            op: CollectiveOp::Barrier,
            waited: Duration::from_millis(1500),
        };
        let msg = err.to_string();
        assert!(
            msg.starts_with(
                "rank 0 waited 1.5s for rank(s) 1, 2 and 4 during the barrier of step 3"
            ),
            "{msg}"
        );
    }

    #[test]
    fn rank_lists_are_written_out() {
        assert_eq!(rank_list(&[]), "none");
        assert_eq!(rank_list(&[3]), "3");
        assert_eq!(rank_list(&[1, 2]), "1 and 2");
        assert_eq!(rank_list(&[0, 1, 3]), "0, 1 and 3");
    }
}
