//! Data checks, the split into training and validation sets, mini-batches,
//! and seeds.

use faer::MatRef;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::error::{DklError, Result};

/// The first non-finite entry of `m`, as an error about `what`.
pub(crate) fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            let v = m[(i, j)];
            if !v.is_finite() {
                return Err(DklError::NonFiniteData {
                    what,
                    row: i,
                    col: j,
                    value: v,
                });
            }
        }
    }
    Ok(())
}

/// Training data: rows, columns, `outputs` target columns, finite.
pub(crate) fn validate_training(x: MatRef<'_, f64>, y: MatRef<'_, f64>, outputs: usize) -> Result<()> {
    if x.nrows() == 0 {
        return Err(DklError::NoData {
            what: "the training inputs (0 rows)",
        });
    }
    if x.ncols() == 0 {
        return Err(DklError::NoData {
            what: "the training inputs (0 columns)",
        });
    }
    if y.nrows() != x.nrows() {
        return Err(DklError::DimensionMismatch {
            what: "rows of the training targets (one per input row)",
            expected: x.nrows(),
            got: y.nrows(),
        });
    }
    if y.ncols() != outputs {
        return Err(DklError::DimensionMismatch {
            what: "columns of the training targets (one per output dimension)",
            expected: outputs,
            got: y.ncols(),
        });
    }
    check_finite("training inputs", x)?;
    check_finite("training targets", y)
}

/// Test inputs: at least one row, `dim` columns, finite.
pub(crate) fn validate_test(x: MatRef<'_, f64>, dim: usize) -> Result<()> {
    if x.nrows() == 0 {
        return Err(DklError::EmptyTestSet);
    }
    if x.ncols() != dim {
        return Err(DklError::DimensionMismatch {
            what: "columns of the test inputs (the input dimension)",
            expected: dim,
            got: x.ncols(),
        });
    }
    check_finite("test inputs", x)
}

/// Seeds of independent streams: `gp`'s derivation (SplitMix64 along a path
/// of indices), so that the two crates agree.
pub(crate) use gp::derive_seed;

/// Streams of the training seed.
pub(crate) mod stream {
    /// The validation split.
    pub(crate) const SPLIT: u64 = 1;
    /// The shuffling of the mini-batches.
    pub(crate) const SHUFFLE: u64 = 2;
}

/// Fisher-Yates shuffle.
pub(crate) fn shuffle(v: &mut [usize], rng: &mut Xoshiro256PlusPlus) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// `(training indices, validation indices)`: a seeded random split with
/// `round(fraction n)` points held out (at least one when the fraction is
/// positive, leaving at least two for training).
pub(crate) fn split(n: usize, fraction: f64, seed: u64) -> Result<(Vec<usize>, Vec<usize>)> {
    let mut idx: Vec<usize> = (0..n).collect();
    if fraction <= 0.0 {
        return Ok((idx, Vec::new()));
    }
    let n_val = ((fraction * n as f64).round() as usize).max(1);
    if n_val + 2 > n {
        return Err(DklError::InvalidConfig {
            field: "training.validation_fraction",
            reason: format!(
                "holding out {n_val} of {n} points leaves fewer than two for training; \
                 use a smaller fraction or more data"
            ),
        });
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    shuffle(&mut idx, &mut rng);
    let mut val = idx[..n_val].to_vec();
    let mut train = idx[n_val..].to_vec();
    train.sort_unstable();
    val.sort_unstable();
    Ok((train, val))
}

/// Bounds `[start, end)` of consecutive batches of `size` over `n` items; a
/// trailing batch of one item is merged into the previous batch when
/// `merge_single` (batch norm needs two samples).
pub(crate) fn batch_bounds(n: usize, size: usize, merge_single: bool) -> Vec<(usize, usize)> {
    let size = size.max(1);
    let mut b: Vec<(usize, usize)> = (0..n.div_ceil(size))
        .map(|k| (k * size, ((k + 1) * size).min(n)))
        .collect();
    if merge_single && b.len() > 1 {
        let (s, e) = b[b.len() - 1];
        if e - s == 1 {
            b.pop();
            let last = b.len() - 1;
            b[last].1 = e;
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_merge_a_trailing_single() {
        assert_eq!(batch_bounds(5, 2, true), vec![(0, 2), (2, 5)]);
        assert_eq!(batch_bounds(5, 2, false), vec![(0, 2), (2, 4), (4, 5)]);
        assert_eq!(batch_bounds(80, 64, true), vec![(0, 64), (64, 80)]);
        assert_eq!(batch_bounds(3, 64, true), vec![(0, 3)]);
    }

    #[test]
    fn split_is_seeded_and_disjoint() {
        let (t, v) = split(10, 0.3, 4).unwrap();
        assert_eq!((t.len(), v.len()), (7, 3));
        assert!(v.iter().all(|i| !t.contains(i)));
        assert_eq!(split(10, 0.3, 4).unwrap(), (t, v));
        assert!(split(3, 0.5, 0).is_err());
    }
}
