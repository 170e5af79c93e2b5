//! Off-tape kernel matrices: cross-covariances and the lower triangle of a
//! Gram matrix, in column-major loops over contiguous columns.

use faer::{Mat, MatMut, MatRef};

use super::{Kernel, with_profile};
use crate::util::{col, owned_if_strided};

/// `1 / l_k^2` for every lengthscale.
pub(crate) fn inverse_squares(lengthscales: &[f64]) -> Vec<f64> {
    lengthscales.iter().map(|l| 1.0 / (l * l)).collect()
}

/// `1 / l_k^2` into `out` for the lengthscales of the `1 x d` row `l`.
pub(crate) fn inverse_squares_into(out: &mut [f64], l: MatRef<'_, f64>) {
    for (k, o) in out.iter_mut().enumerate() {
        let lk = l[(0, k)];
        *o = 1.0 / (lk * lk);
    }
}

/// Scaled squared distances `t_i = sum_k s_k (a_{start + i, k} - b_k)^2`
/// into `out` (`i < out.len()`) for the row `b` (given as its `d`
/// coordinates) against the rows of the column-major `a` from `start` on.
#[inline]
pub(crate) fn scaled_sqdist_col(out: &mut [f64], a: MatRef<'_, f64>, start: usize, b_row: &[f64], inv: &[f64]) {
    out.fill(0.0);
    for k in 0..a.ncols() {
        let ak = &col(a, k)[start..];
        let (bk, sk) = (b_row[k], inv[k]);
        for (o, &x) in out.iter_mut().zip(ak.iter()) {
            let d = x - bk;
            *o += sk * d * d;
        }
    }
}

/// Row `i` of `m` into `buf`.
#[inline]
pub(crate) fn row_into(buf: &mut [f64], m: MatRef<'_, f64>, i: usize) {
    for (k, b) in buf.iter_mut().enumerate() {
        *b = m[(i, k)];
    }
}

/// `out = k(A, B)`, `out` is `n x m`.
pub(crate) fn cross_into<K: Kernel>(
    kernel: &K,
    mut out: MatMut<'_, f64>,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    inv: &[f64],
    sf2: f64,
) {
    let (n, m, d) = (a.nrows(), b.nrows(), a.ncols());
    assert!(
        out.nrows() == n && out.ncols() == m && b.ncols() == d && inv.len() == d,
        "cross_into: shapes out {:?}, a {:?}, b {:?}, {} lengthscales",
        (out.nrows(), out.ncols()),
        (n, d),
        (m, b.ncols()),
        inv.len()
    );
    let a_own = owned_if_strided(a);
    let a = a_own.as_ref().map_or(a, |m| m.as_ref());
    let mut brow = vec![0.0; d];
    let mut t = vec![0.0; n];
    for j in 0..m {
        row_into(&mut brow, b, j);
        scaled_sqdist_col(&mut t, a, 0, &brow, inv);
        with_profile!(*kernel, |k| apply_profile(k, &mut t, sf2));
        let mut oj = out.as_mut().col_mut(j);
        for i in 0..n {
            oj[i] = t[i];
        }
    }
}

/// `v <- sf2 r(v)` over a slice (a SIMD loop for the built-in profiles).
#[inline]
pub(crate) fn apply_profile<K: Kernel>(kernel: &K, v: &mut [f64], sf2: f64) {
    for x in v.iter_mut() {
        *x = sf2 * kernel.correlation(*x);
    }
}

/// The lower triangle (with the diagonal) of `k(X, X) + diag_add I` into
/// `out` (`n x n`, column-major, resized if needed). The strict upper
/// triangle is not written.
pub(crate) fn gram_lower_into<K: Kernel>(
    kernel: &K,
    out: &mut Mat<f64>,
    x: MatRef<'_, f64>,
    inv: &[f64],
    sf2: f64,
    diag_add: f64,
) {
    let n = x.nrows();
    if out.nrows() != n || out.ncols() != n {
        *out = Mat::zeros(n, n);
    }
    let x_own = owned_if_strided(x);
    let x = x_own.as_ref().map_or(x, |m| m.as_ref());
    let mut xj = vec![0.0; x.ncols()];
    let diag = sf2 * kernel.correlation(0.0) + diag_add;
    for j in 0..n {
        row_into(&mut xj, x, j);
        let oj = &mut out.col_as_slice_mut(j)[j..];
        scaled_sqdist_col(oj, x, j, &xj, inv);
        with_profile!(*kernel, |k| apply_profile(k, oj, sf2));
        oj[0] = diag;
    }
}
