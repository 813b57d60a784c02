//! [`Reduced`]: the result of an all-reduce, read in place.

use super::error::CollectiveError;

/// The reduced buffer of one step, as a list of contiguous chunks that together cover
/// `0..len()` in order. With the iceoryx2 engine each chunk lives in shared memory (rank `r`'s
/// reduced chunk `r`); nothing was copied out.
///
/// It borrows the collective: drop it before the next call on the collective (the borrow
/// checker enforces this).
#[derive(Debug)]
pub struct Reduced<'a> {
    step: u64,
    len: usize,
    chunks: Vec<(usize, &'a [f32])>,
}

impl<'a> Reduced<'a> {
    /// Builds a view from `(offset, data)` chunks that tile `0..len` in ascending order.
    ///
    /// # Panics
    /// If the chunks do not tile the buffer (an engine bug, not an input error).
    pub fn new(step: u64, chunks: Vec<(usize, &'a [f32])>) -> Self {
        let mut len = 0;
        for (offset, data) in &chunks {
            assert_eq!(*offset, len, "reduced chunks must tile the buffer in order");
            len += data.len();
        }
        Self { step, len, chunks }
    }

    /// The step this result belongs to.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Total number of floats.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for an empty buffer (never the case for a job, whose buffers have ≥ 1 float).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The non-empty chunks, in order, as `(offset of the first float, floats)`.
    pub fn chunks(&self) -> impl Iterator<Item = (usize, &'a [f32])> + '_ {
        self.chunks
            .iter()
            .copied()
            .filter(|(_, data)| !data.is_empty())
    }

    /// The float at `index`, or `None` past the end.
    pub fn get(&self, index: usize) -> Option<f32> {
        self.chunks
            .iter()
            .find(|(offset, data)| index >= *offset && index < offset + data.len())
            .map(|(offset, data)| data[index - offset])
    }

    /// Copies the whole buffer into `out`.
    ///
    /// # Errors
    /// [`CollectiveError::OutOfRange`] if `out.len() != self.len()`.
    pub fn copy_to(&self, out: &mut [f32]) -> Result<(), CollectiveError> {
        if out.len() != self.len {
            return Err(CollectiveError::OutOfRange {
                step: self.step,
                len: self.len,
                start: 0,
                end: out.len(),
            });
        }
        self.copy_range_to(0, out)
    }

    /// Copies floats `start..start + out.len()` into `out` (e.g. the tail of loss terms).
    ///
    /// # Errors
    /// [`CollectiveError::OutOfRange`] if the range does not fit the buffer.
    pub fn copy_range_to(&self, start: usize, out: &mut [f32]) -> Result<(), CollectiveError> {
        let end = start
            .checked_add(out.len())
            .filter(|end| *end <= self.len)
            .ok_or(CollectiveError::OutOfRange {
                step: self.step,
                len: self.len,
                start,
                end: start.saturating_add(out.len()),
            })?;
        for (offset, data) in self.chunks() {
            let chunk_end = offset + data.len();
            let lo = start.max(offset);
            let hi = end.min(chunk_end);
            if lo < hi {
                out[lo - start..hi - start].copy_from_slice(&data[lo - offset..hi - offset]);
            }
        }
        Ok(())
    }

    /// Copies the whole buffer into a new vector.
    pub fn to_vec(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.len);
        for (_, data) in self.chunks() {
            out.extend_from_slice(data);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        (
            (0..16).map(|i| i as f32).collect(),
            Vec::new(),
            (16..21).map(|i| i as f32).collect(),
        )
    }

    #[test]
    fn ranges_spanning_chunks_are_copied_in_order() {
        let (a, b, c) = sample();
        let reduced = Reduced::new(4, vec![(0, &a), (16, &b), (16, &c)]);
        assert_eq!(reduced.len(), 21);
        assert_eq!(reduced.chunks().count(), 2);
        let mut tail = [0.0; 7];
        reduced.copy_range_to(14, &mut tail).unwrap();
        assert_eq!(tail, [14.0, 15.0, 16.0, 17.0, 18.0, 19.0, 20.0]);
        let mut all = vec![0.0; 21];
        reduced.copy_to(&mut all).unwrap();
        assert_eq!(all, (0..21).map(|i| i as f32).collect::<Vec<_>>());
        assert_eq!(reduced.to_vec(), all);
        assert_eq!(reduced.get(20), Some(20.0));
        assert_eq!(reduced.get(21), None);
    }

    #[test]
    fn out_of_range_reads_are_errors() {
        let (a, b, c) = sample();
        let reduced = Reduced::new(9, vec![(0, &a), (16, &b), (16, &c)]);
        let err = reduced.copy_range_to(18, &mut [0.0; 4]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "floats 18..22 are outside the reduced buffer of step 9, which has 21 floats"
        );
        assert!(reduced.copy_to(&mut [0.0; 20]).is_err());
    }
}
