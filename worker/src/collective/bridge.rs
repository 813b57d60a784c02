//! The process boundary of the hierarchical all-reduce (`docs/multi_host.md`): a worker process
//! hands its chunk to a bridge in its host's agent process, which runs the leg between hosts
//! (an [`InterHost`], over MPI in a cluster) and hands the result back.
//!
//! Worker `l` and bridge `l` form a two-rank [`IceoryxCollective`] job of their own (worker rank
//! 0, bridge rank 1, `n_floats` = the chunk length of local rank `l`), so the exchange inherits
//! its shared-memory transport, timeouts and peer-death detection. Every call of the worker's
//! [`BridgeInterHost`] is
//! 1. a header: two all-gathers carrying the outer step and the operation with its argument
//!    (the scale's bits, or the number of values);
//! 2. for a chunk: an all-reduce in which the worker sends the chunk and the bridge `−0.0`
//!    everywhere, so the bridge receives the chunk exactly (`x + (−0.0) = x` for every `x`,
//!    `−0.0` included); the bridge runs its `InterHost` on it; a second all-reduce in which the
//!    bridge sends the result and the worker `−0.0` returns it, exactly;
//! 3. for values: one all-gather per value each way.
//!
//! So the result is bit for bit what the bridge's `InterHost` computes.
//! [`serve_bridge`] is the bridge's loop; it ends when its worker leaves the job.

use super::Collective;
use super::error::{CollectiveError, CollectiveOp};
use super::iceoryx::IceoryxCollective;
use super::inter_host::InterHost;
use super::job_spec::JobSpec;

/// The shared-memory job of host `host` in a multi-host launch whose agents agreed on `stem`.
pub fn host_job_id(stem: &str, host: usize) -> String {
    format!("{stem}h{host}")
}

/// The launch's agreed stem from the job id of host `host` ([`host_job_id`]'s inverse): what
/// every host of the launch names alike (the checkpoints' temporary folder).
pub fn launch_id(host_job: &str, host: usize) -> &str {
    host_job
        .strip_suffix(&format!("h{host}"))
        .unwrap_or(host_job)
}

/// The id of the bridge job of local rank `local` in the host job `job` (the agent and the
/// worker derive it alike).
pub fn bridge_job_id(job: &str, local: usize) -> String {
    format!("{job}x{local}")
}

/// Rank of the worker in the bridge job.
const WORKER: usize = 0;
/// Rank of the bridge in the bridge job.
const BRIDGE: usize = 1;
/// Operation codes of the header.
const OP_REDUCE: u64 = 1;
const OP_GATHER: u64 = 2;

/// A worker's end of the bridge: an [`InterHost`] whose leg runs in the agent.
pub struct BridgeInterHost {
    job: IceoryxCollective,
    host: usize,
    hosts: usize,
    /// Sequence number of the bridge job's next collective.
    seq: u64,
}

impl std::fmt::Debug for BridgeInterHost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BridgeInterHost")
            .field("job", &self.job.spec().job_id)
            .field("host", &self.host)
            .field("hosts", &self.hosts)
            .finish_non_exhaustive()
    }
}

/// The two-rank spec of a bridge job: `spec`'s job id, timeouts and runtime directory, `rank`
/// and world size 2.
fn pair_spec(spec: &JobSpec, rank: usize) -> JobSpec {
    JobSpec {
        rank,
        world_size: 2,
        ..spec.clone()
    }
}

impl BridgeInterHost {
    /// Joins the bridge job `spec.job_id` (its `n_floats` is this local rank's chunk length) as
    /// the worker of host `host` of `hosts`; blocks until the bridge has joined too.
    ///
    /// # Errors
    /// As [`IceoryxCollective::connect`].
    pub fn connect(spec: &JobSpec, host: usize, hosts: usize) -> Result<Self, CollectiveError> {
        Ok(Self {
            job: IceoryxCollective::connect(pair_spec(spec, WORKER))?,
            host,
            hosts,
            seq: 0,
        })
    }

    fn next(&mut self) -> u64 {
        self.seq += 1;
        self.seq
    }

    /// Sends the call's header: the outer step, then the operation and its argument.
    fn header(&mut self, step: u64, op: u64, arg: u64) -> Result<(), CollectiveError> {
        let s = self.next();
        self.job.all_gather_u64(s, step)?;
        let s = self.next();
        self.job
            .all_gather_u64(s, (op << 32) | (arg & 0xffff_ffff))?;
        Ok(())
    }
}

impl InterHost for BridgeInterHost {
    fn host(&self) -> usize {
        self.host
    }

    fn hosts(&self) -> usize {
        self.hosts
    }

    fn reduce_chunk(
        &mut self,
        step: u64,
        chunk: &mut [f32],
        scale: f32,
    ) -> Result<(), CollectiveError> {
        if chunk.len() != self.job.n_floats() {
            return Err(CollectiveError::Transport {
                rank: self.job.spec().rank,
                step,
                op: CollectiveOp::AllReduce,
                action: "hand its chunk to the bridge",
                detail: format!(
                    "the chunk has {} floats, the bridge job {}",
                    chunk.len(),
                    self.job.n_floats()
                ),
            });
        }
        self.header(step, OP_REDUCE, u64::from(scale.to_bits()))?;
        self.job.send_buffer()?.copy_from_slice(chunk);
        let s = self.next();
        self.job.all_reduce(s, 1.0)?;
        self.job.send_buffer()?.fill(-0.0);
        let s = self.next();
        self.job.all_reduce(s, 1.0)?.copy_to(chunk)
    }

    fn all_gather_u64(&mut self, step: u64, values: &[u64]) -> Result<Vec<u64>, CollectiveError> {
        self.header(step, OP_GATHER, values.len() as u64)?;
        for &v in values {
            let s = self.next();
            self.job.all_gather_u64(s, v)?;
        }
        let n = values.len() * self.hosts;
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let s = self.next();
            out.push(self.job.all_gather_u64(s, 0)?[BRIDGE]);
        }
        Ok(out)
    }
}

/// The bridge of one local rank: joins the bridge job `spec.job_id` as its bridge and serves
/// its worker's calls with `inter_host` until the worker leaves the job (then `Ok`).
///
/// # Errors
/// An error of the bridge job other than the worker leaving, or of `inter_host`; the worker then
/// sees the bridge leave and fails its all-reduce.
pub fn serve_bridge(spec: &JobSpec, inter_host: &mut dyn InterHost) -> Result<(), CollectiveError> {
    let mut job = IceoryxCollective::connect(pair_spec(spec, BRIDGE))?;
    let mut seq = 0u64;
    let mut next = || {
        seq += 1;
        seq
    };
    loop {
        let step = match job.all_gather_u64(next(), 0) {
            Ok(v) => v[WORKER],
            Err(CollectiveError::PeerLeft { .. } | CollectiveError::PeerDead { .. }) => {
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        let word = job.all_gather_u64(next(), 0)?[WORKER];
        let (op, arg) = (word >> 32, word & 0xffff_ffff);
        match op {
            OP_REDUCE => {
                job.send_buffer()?.fill(-0.0);
                let mut chunk = job.all_reduce(next(), 1.0)?.to_vec();
                inter_host.reduce_chunk(step, &mut chunk, f32::from_bits(arg as u32))?;
                job.send_buffer()?.copy_from_slice(&chunk);
                job.all_reduce(next(), 1.0)?;
            }
            OP_GATHER => {
                let mut values = Vec::with_capacity(arg as usize);
                for _ in 0..arg {
                    values.push(job.all_gather_u64(next(), 0)?[WORKER]);
                }
                for v in inter_host.all_gather_u64(step, &values)? {
                    job.all_gather_u64(next(), v)?;
                }
            }
            other => {
                return Err(CollectiveError::Transport {
                    rank: BRIDGE,
                    step,
                    op: CollectiveOp::AllGather,
                    action: "decode its worker's request",
                    detail: format!("unknown operation {other}"),
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::mpsc;
    use std::time::Duration;

    use super::*;
    use crate::collective::chunk_layout::ChunkLayout;
    use crate::collective::thread_hosts::ThreadHosts;

    fn spec(job: &str, rank: usize, world: usize, n: usize) -> JobSpec {
        JobSpec {
            timeout: Duration::from_secs(20),
            connect_timeout: Duration::from_secs(20),
            ..JobSpec::new(job, rank, world, n)
        }
    }

    /// Rank 0 large, the others small: the association of the additions shows; at every 143rd
    /// element all ranks send `−0.0`, whose sign the exchange must keep.
    fn input(g: usize, step: u64, i: usize) -> f32 {
        if i % 143 == 0 {
            -0.0
        } else if g == 0 {
            1.0e8 + (i % 3) as f32 * 8.0
        } else if i % 11 == 0 {
            -0.0
        } else {
            ((i * 7 + g * 13 + step as usize) % 101) as f32 * 0.37 - 3.3
        }
    }

    #[test]
    fn workers_across_the_process_boundary_get_the_per_host_host_order_sum() {
        let (hosts, local, n) = (2usize, 2usize, 1000usize);
        let base = format!("b{}", std::process::id());
        let layout = ChunkLayout::new(n, local);
        let (tx, rx) = mpsc::channel();
        let mut bridges = Vec::new();
        for l in 0..local {
            for (h, end) in ThreadHosts::group(hosts).into_iter().enumerate() {
                let pair = spec(&format!("{base}-x{h}{l}"), 0, 2, layout.chunk(l).len());
                let host_job = format!("{base}-h{h}");
                let tx = tx.clone();
                let pair2 = pair.clone();
                bridges.push(std::thread::spawn(move || {
                    let mut end = end;
                    serve_bridge(&pair2, &mut end).map_err(|e| e.to_string())
                }));
                std::thread::spawn(move || {
                    let result =
                        (|| -> Result<(usize, Vec<Vec<f32>>, Vec<u64>), CollectiveError> {
                            let leg = BridgeInterHost::connect(&pair, h, hosts)?;
                            let mut coll = IceoryxCollective::connect_across_hosts(
                                spec(&host_job, l, local, n),
                                Box::new(leg),
                            )?;
                            let g = coll.rank();
                            let mut out = Vec::new();
                            for step in 0..3u64 {
                                let buf = coll.send_buffer()?;
                                for (i, x) in buf.iter_mut().enumerate() {
                                    *x = input(g, step, i);
                                }
                                out.push(coll.all_reduce(step, 0.5)?.to_vec());
                            }
                            let gathered = coll.all_gather_u64(3, 7 * g as u64)?;
                            coll.barrier(4)?;
                            Ok((g, out, gathered))
                        })();
                    let _ = tx.send(result.map_err(|e| e.to_string()));
                });
            }
        }
        drop(tx);
        let mut results = Vec::new();
        for _ in 0..hosts * local {
            let r = rx
                .recv_timeout(Duration::from_secs(120))
                .unwrap_or_else(|e| panic!("a worker did not finish: {e}"));
            results.push(r.unwrap_or_else(|e| panic!("{e}")));
        }
        for b in bridges {
            let served = b.join().unwrap_or_else(|_| panic!("a bridge panicked"));
            assert_eq!(served, Ok(()), "a bridge ends when its worker leaves");
        }
        for h in 0..hosts {
            crate::collective::cleanup_job(&format!("{base}-h{h}"))
                .unwrap_or_else(|e| panic!("{e}"));
            for l in 0..local {
                crate::collective::cleanup_job(&format!("{base}-x{h}{l}"))
                    .unwrap_or_else(|e| panic!("{e}"));
            }
        }
        let x = |g: usize, step: u64, i: usize| input(g, step, i);
        for (g, out, gathered) in &results {
            assert_eq!(gathered, &vec![0, 7, 14, 21], "rank {g}");
            assert!(out[0][0].is_sign_negative(), "−0.0 stays −0.0");
            for (step, got) in out.iter().enumerate() {
                let step = step as u64;
                for (i, v) in got.iter().enumerate() {
                    let want =
                        ((x(0, step, i) + x(1, step, i)) + (x(2, step, i) + x(3, step, i))) * 0.5;
                    assert_eq!(
                        v.to_bits(),
                        want.to_bits(),
                        "rank {g} step {step} index {i}"
                    );
                }
            }
        }
    }
}
