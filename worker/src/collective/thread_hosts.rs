//! [`ThreadHosts`]: an in-process [`InterHost`] for tests: the "hosts" are threads of one process
//! that exchange their chunks through shared memory of the process, with the same host-order sum
//! as `MpiInterHost`, so the hierarchical all-reduce can be tested without MPI.

use std::sync::{Arc, Barrier, Mutex};

use super::error::{CollectiveError, CollectiveOp};
use super::inter_host::{InterHost, host_order_sum};

/// What one call of every host deposits: its step and its data.
#[derive(Default)]
struct Deposits {
    floats: Vec<(u64, Vec<f32>)>,
    values: Vec<(u64, Vec<u64>)>,
}

/// The exchange shared by the local rank `l` of every host.
struct Exchange {
    barrier: Barrier,
    deposits: Mutex<Deposits>,
}

/// One host's end of an [`Exchange`].
pub(crate) struct ThreadHosts {
    host: usize,
    hosts: usize,
    exchange: Arc<Exchange>,
}

impl ThreadHosts {
    /// The ends of one exchange, one per host in host order.
    pub(crate) fn group(hosts: usize) -> Vec<Self> {
        let exchange = Arc::new(Exchange {
            barrier: Barrier::new(hosts),
            deposits: Mutex::new(Deposits {
                floats: vec![(0, Vec::new()); hosts],
                values: vec![(0, Vec::new()); hosts],
            }),
        });
        (0..hosts)
            .map(|host| Self {
                host,
                hosts,
                exchange: exchange.clone(),
            })
            .collect()
    }

    /// Claims to be `host` (for tests of the range check).
    pub(crate) fn host_override(&mut self, host: usize) {
        self.host = host;
    }

    /// Deposits this host's data with `put`, waits for every host, reads everything with `take`,
    /// and waits again so that no host overwrites a deposit another is still reading.
    fn round<T>(&self, put: impl FnOnce(&mut Deposits), take: impl FnOnce(&Deposits) -> T) -> T {
        put(&mut self
            .exchange
            .deposits
            .lock()
            .unwrap_or_else(|e| e.into_inner()));
        self.exchange.barrier.wait();
        let out = take(
            &self
                .exchange
                .deposits
                .lock()
                .unwrap_or_else(|e| e.into_inner()),
        );
        self.exchange.barrier.wait();
        out
    }

    fn check_steps(
        &self,
        op: CollectiveOp,
        step: u64,
        steps: &[u64],
    ) -> Result<(), CollectiveError> {
        match steps.iter().position(|&s| s != step) {
            None => Ok(()),
            Some(h) => Err(CollectiveError::StepMismatch {
                rank: h,
                observer: self.host,
                step,
                peer_step: steps[h],
                op,
            }),
        }
    }
}

impl InterHost for ThreadHosts {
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
        let host = self.host;
        let (steps, sum) = self.round(
            |d| d.floats[host] = (step, chunk.to_vec()),
            |d| {
                let steps: Vec<u64> = d.floats.iter().map(|(s, _)| *s).collect();
                let refs: Vec<&[f32]> = d.floats.iter().map(|(_, c)| c.as_slice()).collect();
                (steps, host_order_sum(&refs, scale))
            },
        );
        self.check_steps(CollectiveOp::AllReduce, step, &steps)?;
        chunk.copy_from_slice(&sum);
        Ok(())
    }

    fn all_gather_u64(&mut self, step: u64, values: &[u64]) -> Result<Vec<u64>, CollectiveError> {
        let host = self.host;
        let (steps, gathered) = self.round(
            |d| d.values[host] = (step, values.to_vec()),
            |d| {
                let steps: Vec<u64> = d.values.iter().map(|(s, _)| *s).collect();
                (
                    steps,
                    d.values.iter().flat_map(|(_, v)| v.clone()).collect(),
                )
            },
        );
        self.check_steps(CollectiveOp::AllGather, step, &steps)?;
        Ok(gathered)
    }
}
