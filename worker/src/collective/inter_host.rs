//! [`InterHost`]: the leg between hosts of a hierarchical all-reduce (`docs/multi_host.md`).
//!
//! Inside a host, local rank `l` reduces chunk `l` of the host's buffers over shared memory;
//! between hosts, the chunk `l` of every host is summed **in host order** and scaled, so that the
//! result is bit-identical on every host and in every rerun. [`SingleHost`] is the one-host case;
//! the MPI implementation (feature `mpi`) is `MpiInterHost`. An
//! [`IceoryxCollective`](super::IceoryxCollective) joined with
//! [`connect_across_hosts`](super::IceoryxCollective::connect_across_hosts) runs its leg between
//! the shared-memory reduce-scatter and the all-gather.
//!
//! The layout both use ([`HostPieces`]): a chunk of `n` floats is cut into `H` pieces of
//! `ceil(n / H)` floats (the last padded with zeros); host `j` finishes piece `j` (the sum of the
//! `H` hosts' piece `j`, added in host order, times the scale), and every host then gathers all
//! finished pieces. That is a reduce-scatter plus an all-gather: each host sends
//! `2 (H − 1) / H` of its chunk, the bytes of a ring all-reduce.

use super::error::CollectiveError;
use super::reduce_kernel::reduce_into_slice;

/// The sum over hosts of one local rank's chunk.
pub trait InterHost {
    /// This host's index, `0..hosts()`.
    fn host(&self) -> usize;

    /// Number of hosts.
    fn hosts(&self) -> usize;

    /// Replaces `chunk` (this host's partial sum of the chunk) by
    /// `(chunk_0 + chunk_1 + … + chunk_{H−1}) · scale`, added in host order; the result is the same
    /// bits on every host. Every host must call it with the same `step` and chunk length.
    ///
    /// # Errors
    /// [`CollectiveError::StepMismatch`] when the hosts are in different steps,
    /// [`CollectiveError::Transport`] when the chunk lengths differ.
    fn reduce_chunk(
        &mut self,
        step: u64,
        chunk: &mut [f32],
        scale: f32,
    ) -> Result<(), CollectiveError>;

    /// Gathers `values` (this host's values, one per local rank) from every host; returns them
    /// host-major (`H · values.len()` values, identical on every host). Every host must call it
    /// with the same `step` and number of values.
    ///
    /// # Errors
    /// As [`reduce_chunk`](Self::reduce_chunk).
    fn all_gather_u64(&mut self, step: u64, values: &[u64]) -> Result<Vec<u64>, CollectiveError>;
}

/// One host: the chunk is already the sum; only the scale is applied.
#[derive(Debug, Clone, Copy, Default)]
pub struct SingleHost;

impl InterHost for SingleHost {
    fn host(&self) -> usize {
        0
    }

    fn hosts(&self) -> usize {
        1
    }

    fn reduce_chunk(
        &mut self,
        _step: u64,
        chunk: &mut [f32],
        scale: f32,
    ) -> Result<(), CollectiveError> {
        for x in chunk.iter_mut() {
            *x *= scale;
        }
        Ok(())
    }

    fn all_gather_u64(&mut self, _step: u64, values: &[u64]) -> Result<Vec<u64>, CollectiveError> {
        Ok(values.to_vec())
    }
}

/// How a chunk of `len` floats is cut into one piece per host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostPieces {
    /// Floats of the chunk.
    pub len: usize,
    /// Hosts H.
    pub hosts: usize,
    /// Floats per piece, `ceil(len / H)` (at least 1).
    pub piece: usize,
}

impl HostPieces {
    /// The layout of a `len`-float chunk over `hosts ≥ 1` hosts.
    pub fn new(len: usize, hosts: usize) -> Self {
        let hosts = hosts.max(1);
        Self {
            len,
            hosts,
            piece: len.div_ceil(hosts).max(1),
        }
    }

    /// Length of the padded chunk, `H · piece`.
    pub fn padded(&self) -> usize {
        self.hosts * self.piece
    }

    /// `chunk` copied into a zero-padded buffer of [`padded`](Self::padded) floats: piece `j` is
    /// what goes to host `j`.
    ///
    /// # Panics
    /// If `chunk.len() != self.len`.
    pub fn pad(&self, chunk: &[f32]) -> Vec<f32> {
        assert_eq!(
            chunk.len(),
            self.len,
            "chunk length differs from the layout"
        );
        let mut out = vec![0.0; self.padded()];
        out[..self.len].copy_from_slice(chunk);
        out
    }

    /// Finishes one piece: `received` holds the H hosts' copies of it (host-major,
    /// [`padded`](Self::padded) floats); writes their host-order sum times `scale` into `out`
    /// (`piece` floats).
    ///
    /// # Panics
    /// On lengths that do not match the layout.
    pub fn finish_piece(&self, received: &[f32], scale: f32, out: &mut [f32]) {
        assert_eq!(received.len(), self.padded(), "received length");
        let inputs: Vec<&[f32]> = received.chunks_exact(self.piece).collect();
        reduce_into_slice(out, &inputs, scale);
    }
}

/// The host-order sum of `chunks` (one per host, equal lengths) times `scale`, added left to
/// right: what [`InterHost::reduce_chunk`] returns on every host, for tests and checks.
///
/// # Panics
/// If `chunks` is empty or the lengths differ.
pub fn host_order_sum(chunks: &[&[f32]], scale: f32) -> Vec<f32> {
    let mut out = vec![0.0; chunks.first().map_or(0, |c| c.len())];
    reduce_into_slice(&mut out, chunks, scale);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The whole protocol of the MPI implementation, with the exchanges done in memory.
    fn simulate(chunks: &[Vec<f32>], scale: f32) -> Vec<Vec<f32>> {
        let hosts = chunks.len();
        let layout = HostPieces::new(chunks[0].len(), hosts);
        let padded: Vec<Vec<f32>> = chunks.iter().map(|c| layout.pad(c)).collect();
        // all-to-all: host j receives piece j of every host, host-major
        let finished: Vec<Vec<f32>> = (0..hosts)
            .map(|j| {
                let received: Vec<f32> = padded
                    .iter()
                    .flat_map(|p| p[j * layout.piece..(j + 1) * layout.piece].to_vec())
                    .collect();
                let mut out = vec![0.0; layout.piece];
                layout.finish_piece(&received, scale, &mut out);
                out
            })
            .collect();
        // all-gather: every host gets every finished piece
        let gathered: Vec<f32> = finished.concat();
        (0..hosts)
            .map(|_| gathered[..layout.len].to_vec())
            .collect()
    }

    #[test]
    fn pieces_tile_the_chunk_with_padding() {
        let l = HostPieces::new(10, 3);
        assert_eq!((l.piece, l.padded()), (4, 12));
        assert_eq!(HostPieces::new(0, 4).piece, 1);
        assert_eq!(HostPieces::new(8, 1).padded(), 8);
        let p = l.pad(&[1.0; 10]);
        assert_eq!(&p[10..], &[0.0, 0.0]);
    }

    #[test]
    fn the_protocol_equals_the_host_order_sum_bit_for_bit() {
        for (hosts, len) in [(2, 7), (3, 10), (4, 1), (5, 23)] {
            let chunks: Vec<Vec<f32>> = (0..hosts)
                .map(|h| {
                    // host 0 is large (its ulp is 8), the others small: added to it one by one
                    // they vanish, summed first they do not
                    (0..len)
                        .map(|i| {
                            if h == 0 {
                                1.0e8
                            } else {
                                3.3 + (i % 5) as f32 * 0.1
                            }
                        })
                        .collect()
                })
                .collect();
            let refs: Vec<&[f32]> = chunks.iter().map(Vec::as_slice).collect();
            let expect = host_order_sum(&refs, 0.25);
            for got in simulate(&chunks, 0.25) {
                let same = got
                    .iter()
                    .zip(&expect)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{hosts} hosts × {len}: {got:?} vs {expect:?}");
            }
            // the order matters for these values: a reversed sum differs somewhere
            let reversed: Vec<&[f32]> = refs.iter().rev().copied().collect();
            if hosts > 2 {
                assert_ne!(host_order_sum(&reversed, 0.25), expect, "{hosts} × {len}");
            }
        }
    }

    #[test]
    fn one_host_only_scales() {
        let mut c = vec![1.0, -2.0, 3.5];
        SingleHost.reduce_chunk(0, &mut c, 0.5).unwrap();
        assert_eq!(c, vec![0.5, -1.0, 1.75]);
        assert_eq!((SingleHost.host(), SingleHost.hosts()), (0, 1));
    }
}
