//! [`ChunkLayout`]: how the all-reduce buffer is cut into one chunk per rank.

use std::ops::Range;

/// Chunk boundaries are multiples of this many floats (64 bytes, one cache line), so no two
/// ranks write into the same cache line and each chunk starts SIMD-aligned.
pub const CHUNK_ALIGN_FLOATS: usize = 16;

/// Splits `n_floats` into `world_size` contiguous chunks; rank `r` reduces chunk `r`.
///
/// Every chunk but the trailing ones has the same length, a multiple of
/// [`CHUNK_ALIGN_FLOATS`]; the last non-empty chunk takes the remainder, and for tiny buffers the
/// trailing chunks are empty (e.g. 5 floats over 3 ranks: `0..5`, `5..5`, `5..5`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkLayout {
    n_floats: usize,
    stride: usize,
    world_size: usize,
}

impl ChunkLayout {
    /// The layout for `n_floats` over `world_size` ranks (`world_size >= 1`).
    pub fn new(n_floats: usize, world_size: usize) -> Self {
        let world_size = world_size.max(1);
        let per_rank = n_floats.div_ceil(world_size);
        let stride = per_rank.div_ceil(CHUNK_ALIGN_FLOATS) * CHUNK_ALIGN_FLOATS;
        Self {
            n_floats,
            stride,
            world_size,
        }
    }

    /// The range of floats reduced by `rank`.
    pub fn chunk(&self, rank: usize) -> Range<usize> {
        let start = (rank * self.stride).min(self.n_floats);
        let end = ((rank + 1) * self.stride).min(self.n_floats);
        start..end
    }

    /// The longest chunk (the first one), in floats.
    pub fn max_chunk_len(&self) -> usize {
        self.chunk(0).len()
    }

    /// Number of chunks (= world size).
    pub fn len(&self) -> usize {
        self.world_size
    }

    /// Always false: a layout has at least one chunk.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Total number of floats.
    pub fn n_floats(&self) -> usize {
        self.n_floats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_tile_the_buffer_in_rank_order() {
        for n in [1, 2, 3, 5, 15, 16, 17, 31, 32, 33, 100, 1000, 4099, 65_543] {
            for world in 1..=5 {
                let layout = ChunkLayout::new(n, world);
                let mut next = 0;
                for r in 0..world {
                    let c = layout.chunk(r);
                    assert_eq!(c.start, next, "n={n} world={world} rank={r}");
                    assert!(c.start.is_multiple_of(CHUNK_ALIGN_FLOATS) || c.is_empty());
                    next = c.end;
                }
                assert_eq!(next, n, "n={n} world={world}");
                assert!(layout.max_chunk_len() >= layout.chunk(world - 1).len());
            }
        }
    }

    #[test]
    fn tiny_buffers_leave_trailing_chunks_empty() {
        let layout = ChunkLayout::new(5, 3);
        assert_eq!(layout.chunk(0), 0..5);
        assert_eq!(layout.chunk(1), 5..5);
        assert_eq!(layout.chunk(2), 5..5);
    }

    #[test]
    fn large_buffers_split_evenly() {
        let layout = ChunkLayout::new(1 << 20, 2);
        assert_eq!(layout.chunk(0), 0..(1 << 19));
        assert_eq!(layout.chunk(1), (1 << 19)..(1 << 20));
    }
}
