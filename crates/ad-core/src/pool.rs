//! A pool of matrix buffers recycled by shape.
//!
//! Clearing a tape hands every value, saved matrix and gradient back here;
//! the next pass of the same computation takes them out again, so a loop of
//! thousands of optimisation steps allocates only on its first pass.

use faer::Mat;

/// Free matrices grouped by shape. The number of distinct shapes in one
/// computation is small, so a linear scan beats hashing.
#[derive(Default, Debug)]
pub(crate) struct Pool {
    free: Vec<ShapeStack>,
}

/// The buffers of one shape.
#[derive(Debug)]
struct ShapeStack {
    shape: (usize, usize),
    /// The free buffers.
    free: Vec<Mat<f64>>,
    /// How many buffers of this shape the pool has made. It keeps at most
    /// that many: a matrix made outside the pool (a leaf passed by value, a
    /// custom op's output) is dropped when it comes back to a full stack,
    /// so the pool of a reused tape does not grow without bound.
    made: usize,
}

impl Pool {
    /// A matrix of the given shape with unspecified contents.
    pub(crate) fn take(&mut self, rows: usize, cols: usize) -> Mat<f64> {
        let shape = (rows, cols);
        match self.free.iter_mut().find(|s| s.shape == shape) {
            Some(s) => {
                if let Some(m) = s.free.pop() {
                    return m;
                }
                s.made += 1;
            }
            None => self.free.push(ShapeStack {
                shape,
                free: Vec::new(),
                made: 1,
            }),
        }
        Mat::zeros(rows, cols)
    }

    /// A matrix of the given shape filled with zeros.
    pub(crate) fn take_zeroed(&mut self, rows: usize, cols: usize) -> Mat<f64> {
        let mut m = self.take(rows, cols);
        m.fill(0.0);
        m
    }

    /// Returns a matrix to the pool (or drops it, when the pool holds as
    /// many buffers of its shape as it ever made).
    pub(crate) fn give(&mut self, m: Mat<f64>) {
        let shape = (m.nrows(), m.ncols());
        if let Some(s) = self.free.iter_mut().find(|s| s.shape == shape)
            && s.free.len() < s.made
        {
            s.free.push(m);
        }
    }

    /// Number of buffers held (for tests and diagnostics).
    pub(crate) fn len(&self) -> usize {
        self.free.iter().map(|s| s.free.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_come_back_and_foreign_ones_do_not_accumulate() {
        let mut pool = Pool::default();
        let a = pool.take(2, 3);
        let b = pool.take(2, 3);
        pool.give(a);
        pool.give(b);
        assert_eq!(pool.len(), 2);
        // Two out again without allocating new ones; a third is new.
        let (a, b, c) = (pool.take(2, 3), pool.take(2, 3), pool.take(2, 3));
        for m in [a, b, c] {
            pool.give(m);
        }
        assert_eq!(pool.len(), 3);
        // Matrices the pool did not make: a full stack drops them, a shape
        // it never made is not kept at all.
        pool.give(Mat::zeros(2, 3));
        pool.give(Mat::zeros(4, 4));
        assert_eq!(pool.len(), 3);
    }
}
