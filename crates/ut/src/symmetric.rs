//! Randomised symmetric points ([`crate::PointSet::RandomSymmetric`]): a
//! sample of `N(0, I)` made antithetic and whitened, so that every draw
//! carries a Gaussian's first two moments exactly while its directions and
//! radii stay random.
//!
//! From `K` draws `z_1..z_K` of `N(0, I_N)` (the rows of `Z`, `K >= N`):
//!
//! ```text
//! M = Z^T Z / K,   W = M^(-1/2) (symmetric),   nodes = [Z W; -Z W]   (2K x N)
//! ```
//!
//! With equal weights `1 / (2K)` the nodes have mean 0 (they come in
//! pairs `+-`, so every odd moment vanishes too) and second moment
//! `W M W = I`. The symmetric root (not a Cholesky factor) keeps the
//! rule's distribution invariant under rotations: `Z Q` gives the nodes
//! `Z W Q`.

use ad_core::Mat;
use faer::{MatRef, Side};

use crate::error::{Result, UtError};

/// How small the sample's second moment may get in any direction,
/// relative to its largest: below `1e-10` the draw is degenerate (fewer
/// independent draws than dimensions) and the whitening would amplify
/// rounding.
const SMALLEST_RELATIVE_EIGENVALUE: f64 = 1e-10;

/// The `2K x N` antithetic, whitened nodes of the draws in the rows of
/// `gaussian` (`K x N`, `K >= N`, module docs). Errors (naming `stage`):
/// no dimension, fewer draws than dimensions, non-finite draws, or a
/// degenerate draw.
pub fn symmetric_nodes(gaussian: MatRef<'_, f64>, stage: &'static str) -> Result<Mat<f64>> {
    let (k, n) = (gaussian.nrows(), gaussian.ncols());
    if n == 0 || k < n {
        return Err(UtError::Shape {
            what: "draws of the random symmetric points",
            expected: format!("at least as many rows (draws) as columns (dimensions), and one column ({stage} stage)"),
            got: (k, n),
        });
    }
    if !ad_core::linalg::all_finite(gaussian) {
        return Err(UtError::InvalidConfig {
            name: "random symmetric points",
            reason: format!("{stage} stage: the draws of N(0, I) are not all finite"),
        });
    }
    let moment = gaussian.transpose() * gaussian * faer::Scale(1.0 / k as f64);
    let evd = moment
        .self_adjoint_eigen(Side::Lower)
        .map_err(|e| UtError::InvalidConfig {
            name: "random symmetric points",
            reason: format!("{stage} stage: the eigensolver failed on the draws' second moment ({e:?})"),
        })?;
    let values: Vec<f64> = (0..n).map(|i| evd.S()[i]).collect();
    let largest = values.iter().copied().fold(0.0, f64::max);
    let smallest = values.iter().copied().fold(f64::INFINITY, f64::min);
    if !(smallest > SMALLEST_RELATIVE_EIGENVALUE * largest) {
        return Err(UtError::InvalidConfig {
            name: "random symmetric points",
            reason: format!(
                "{stage} stage: the {k} draws span fewer than {n} dimensions (second moment's eigenvalues \
                 {smallest:e} to {largest:e})"
            ),
        });
    }
    let v = evd.U();
    let inv_root = Mat::from_fn(n, n, |i, j| {
        (0..n).map(|l| v[(i, l)] * v[(j, l)] / values[l].sqrt()).sum::<f64>()
    });
    let white = gaussian * &inv_root;
    Ok(Mat::from_fn(2 * k, n, |r, j| {
        if r < k { white[(r, j)] } else { -white[(r - k, j)] }
    }))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A fixed, well-spread sample (a hash of the index, centred).
    pub(crate) fn draws(k: usize, n: usize) -> Mat<f64> {
        Mat::from_fn(k, n, |i, j| {
            let h = ((i * n + j) as f64 * 12.9898 + 1.0).sin() * 43_758.545_3;
            2.0 * (h - h.floor()) - 1.0
        })
    }

    #[test]
    fn nodes_have_mean_zero_and_identity_second_moment() {
        for (k, n) in [(2, 2), (4, 2), (7, 3), (5, 1)] {
            let nodes = symmetric_nodes(draws(k, n).as_ref(), "model").unwrap();
            assert_eq!((nodes.nrows(), nodes.ncols()), (2 * k, n));
            let w = 1.0 / (2 * k) as f64;
            for a in 0..n {
                let mean: f64 = (0..2 * k).map(|r| w * nodes[(r, a)]).sum();
                assert!(mean.abs() < 1e-15, "{k} x {n}: mean[{a}] = {mean}");
                for b in 0..n {
                    let m: f64 = (0..2 * k).map(|r| w * nodes[(r, a)] * nodes[(r, b)]).sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((m - want).abs() < 1e-13, "{k} x {n}: moment[{a}][{b}] = {m}");
                }
            }
        }
    }

    #[test]
    fn nodes_turn_with_their_draws() {
        // Z Q gives the nodes of Z, turned by Q: the rule has no preferred direction.
        let z = draws(5, 2);
        let (c, s) = (0.7f64.cos(), 0.7f64.sin());
        let q = Mat::from_fn(2, 2, |i, j| [[c, -s], [s, c]][i][j]);
        let turned = symmetric_nodes((&z * &q).as_ref(), "model").unwrap();
        let then_turned = symmetric_nodes(z.as_ref(), "model").unwrap() * &q;
        for r in 0..10 {
            for j in 0..2 {
                assert!((turned[(r, j)] - then_turned[(r, j)]).abs() < 1e-13);
            }
        }
    }

    #[test]
    fn bad_draws_are_named() {
        let err = symmetric_nodes(draws(1, 2).as_ref(), "model").unwrap_err();
        assert!(err.to_string().contains("at least as many rows"), "{err}");
        let flat = Mat::from_fn(3, 2, |i, _| i as f64 + 1.0);
        let err = symmetric_nodes(flat.as_ref(), "model").unwrap_err();
        assert!(err.to_string().contains("span fewer than 2 dimensions"), "{err}");
        let mut bad = draws(3, 2);
        bad[(1, 1)] = f64::NAN;
        let err = symmetric_nodes(bad.as_ref(), "model").unwrap_err();
        assert!(err.to_string().contains("not all finite"), "{err}");
    }
}
