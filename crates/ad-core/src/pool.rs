//! A pool of matrix buffers recycled by shape.
//!
//! Clearing a tape hands every value and gradient back here; the next pass of
//! the same computation takes them out again, so a loop of thousands of
//! optimisation steps allocates only on its first pass.

use faer::Mat;

/// Free matrices grouped by shape. The number of distinct shapes in one
/// computation is small, so a linear scan beats hashing.
#[derive(Default, Debug)]
pub(crate) struct Pool {
    free: Vec<ShapeStack>,
}

/// The free buffers of one shape.
type ShapeStack = ((usize, usize), Vec<Mat<f64>>);

impl Pool {
    /// A matrix of the given shape with unspecified contents.
    pub(crate) fn take(&mut self, rows: usize, cols: usize) -> Mat<f64> {
        for (shape, stack) in &mut self.free {
            if *shape == (rows, cols) {
                if let Some(m) = stack.pop() {
                    return m;
                }
                break;
            }
        }
        Mat::zeros(rows, cols)
    }

    /// `value` itself or, when a free buffer of its shape is waiting, that
    /// buffer holding a copy of it (and `value` is dropped). Matrices made
    /// outside the pool (custom-op outputs, leaves passed by value) would
    /// otherwise be handed to the pool at every `clear` and never taken out,
    /// so the pool of a reused tape would grow without bound.
    pub(crate) fn adopt(&mut self, value: Mat<f64>) -> Mat<f64> {
        let (rows, cols) = (value.nrows(), value.ncols());
        for (shape, stack) in &mut self.free {
            if *shape == (rows, cols) {
                if let Some(mut m) = stack.pop() {
                    m.copy_from(&value);
                    return m;
                }
                break;
            }
        }
        value
    }

    /// A matrix of the given shape filled with zeros.
    pub(crate) fn take_zeroed(&mut self, rows: usize, cols: usize) -> Mat<f64> {
        let mut m = self.take(rows, cols);
        m.fill(0.0);
        m
    }

    /// Returns a matrix to the pool.
    pub(crate) fn give(&mut self, m: Mat<f64>) {
        let shape = (m.nrows(), m.ncols());
        if shape.0 == 0 || shape.1 == 0 {
            return;
        }
        for (s, stack) in &mut self.free {
            if *s == shape {
                stack.push(m);
                return;
            }
        }
        self.free.push((shape, vec![m]));
    }

    /// Number of buffers held (for tests and diagnostics).
    pub(crate) fn len(&self) -> usize {
        self.free.iter().map(|(_, s)| s.len()).sum()
    }
}
