//! A matrix as it is written to files: `{ "rows", "cols", "data" }` with
//! `data` in row-major order. faer 0.24 has no serde support of its own.

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::error::{AdError, Result};

/// The serialised form of a matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatrixData {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// The entries, row by row.
    pub data: Vec<f64>,
}

impl MatrixData {
    /// Copies a matrix.
    pub fn from_mat(m: MatRef<'_, f64>) -> Self {
        let mut data = Vec::with_capacity(m.nrows() * m.ncols());
        for i in 0..m.nrows() {
            for j in 0..m.ncols() {
                data.push(m[(i, j)]);
            }
        }
        Self {
            rows: m.nrows(),
            cols: m.ncols(),
            data,
        }
    }

    /// Rebuilds the matrix; an error if `data` does not hold `rows * cols`
    /// entries (a corrupt file).
    pub fn to_mat(&self) -> Result<Mat<f64>> {
        if self.data.len() != self.rows * self.cols {
            return Err(AdError::LengthMismatch {
                what: "matrix data in file",
                expected: self.rows * self.cols,
                got: self.data.len(),
            });
        }
        Ok(Mat::from_fn(self.rows, self.cols, |i, j| self.data[i * self.cols + j]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_corrupt_length() {
        let m = faer::mat![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
        let d = MatrixData::from_mat(m.as_ref());
        assert_eq!(d.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(d.to_mat().unwrap(), m);
        let bad = MatrixData {
            rows: 2,
            cols: 2,
            data: vec![1.0],
        };
        assert!(bad.to_mat().is_err());
    }
}
