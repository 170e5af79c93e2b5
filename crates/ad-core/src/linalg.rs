//! Dense kernels shared by the tape ops and by downstream crates: the one
//! Cholesky jitter policy of the project (maths.md section 2), triangular solves
//! and symmetrisation.
//!
//! These work on plain faer matrices, off the tape.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::{Mat, MatMut, MatRef, Par};

use crate::error::{AdError, Result};

/// The jitter ladder tried when a Cholesky factorisation fails (maths.md section 2).
///
/// The matrix is first factorised as it is; on failure `factor * mean(diag A)`
/// is added to the diagonal for each factor of the ladder in turn. If every
/// rung fails the result is [`AdError::NotPositiveDefinite`].
#[derive(Debug, Clone, PartialEq)]
pub struct JitterPolicy {
    /// Relative jitters, tried in order after the plain factorisation.
    pub relative: Vec<f64>,
}

impl Default for JitterPolicy {
    /// `1e-8, 1e-7, 1e-6, 1e-5, 1e-4` times `mean(diag A)`, as maths.md section 2.
    fn default() -> Self {
        Self {
            relative: vec![1e-8, 1e-7, 1e-6, 1e-5, 1e-4],
        }
    }
}

impl JitterPolicy {
    /// No jitter at all: a matrix that is not numerically positive definite is
    /// an error straight away.
    pub fn strict() -> Self {
        Self { relative: Vec::new() }
    }
}

/// Reusable scratch memory for faer's low-level kernels.
#[derive(Default)]
pub struct Scratch {
    buf: Option<MemBuffer>,
    bytes: usize,
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scratch").field("bytes", &self.bytes).finish()
    }
}

impl Scratch {
    /// A stack with at least `req` bytes, growing the buffer only when needed.
    pub fn stack(&mut self, req: StackReq) -> &mut MemStack {
        let need = req.size_bytes();
        if self.buf.is_none() || need > self.bytes {
            self.buf = Some(MemBuffer::new(req));
            self.bytes = need;
        }
        match &mut self.buf {
            Some(buf) => MemStack::new(buf),
            None => unreachable!("buffer allocated above"),
        }
    }
}

/// Factorises `a` (square, symmetric; only its lower triangle is read) into
/// `out = L`, lower triangular with a zero upper triangle, following the
/// jitter policy. Returns the absolute jitter that was added (0 when none was).
///
/// `op` names the caller in the error.
pub fn cholesky_into(
    out: &mut Mat<f64>,
    a: MatRef<'_, f64>,
    policy: &JitterPolicy,
    scratch: &mut Scratch,
    par: Par,
    op: &'static str,
) -> Result<f64> {
    let jitter = cholesky_lower_into(out, a, policy, scratch, par, op)?;
    zero_upper(out.as_mut());
    Ok(jitter)
}

/// [`cholesky_into`] without zeroing the strict upper triangle of `out`,
/// which then holds whatever it held before: for callers that only pass the
/// factor to faer's triangular kernels (which read the lower triangle only).
pub(crate) fn cholesky_lower_into(
    out: &mut Mat<f64>,
    a: MatRef<'_, f64>,
    policy: &JitterPolicy,
    scratch: &mut Scratch,
    par: Par,
    op: &'static str,
) -> Result<f64> {
    let n = a.nrows();
    if a.ncols() != n {
        return Err(AdError::InvalidShape {
            op,
            shape: (a.nrows(), a.ncols()),
            expected: "a square matrix".into(),
        });
    }
    if out.nrows() != n || out.ncols() != n {
        *out = Mat::zeros(n, n);
    }
    // The first copy also checks the entries: a non-finite sum of the lower
    // triangle means a NaN or an infinity, or an overflow of the sum, which
    // the exact check then tells apart.
    if !copy_lower_sum(out, a).is_finite() && !all_finite_lower(a) {
        return Err(AdError::NonFinite {
            op,
            what: "the matrix to factorise",
        });
    }
    let mean_diag = if n == 0 {
        0.0
    } else {
        (0..n).map(|i| a[(i, i)]).sum::<f64>() / n as f64
    };
    let mut jitter = 0.0;
    let rungs = std::iter::once(0.0).chain(policy.relative.iter().copied());
    let mut first_failure = None;
    for (rung, rel) in rungs.enumerate() {
        jitter = rel * mean_diag.abs();
        if rung > 0 {
            copy_lower_sum(out, a);
        }
        for i in 0..n {
            out[(i, i)] += jitter;
        }
        let req = llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default());
        let res = llt::factor::cholesky_in_place(
            out.as_mut(),
            Default::default(),
            par,
            scratch.stack(req),
            Default::default(),
        );
        match res {
            Ok(_) => return Ok(jitter),
            Err(llt::factor::LltError::NonPositivePivot { index }) => {
                if first_failure.is_none() {
                    first_failure = Some(index);
                }
            }
        }
    }
    let index = first_failure.unwrap_or(0);
    Err(AdError::NotPositiveDefinite {
        op,
        size: n,
        index,
        pivot: failing_pivot(a, index, scratch, par),
        max_jitter: jitter,
    })
}

/// The Schur-complement pivot `a_kk - |L_{k,0:k}|^2` at index `k`, where the
/// leading `k x k` block is known to factorise. Used only to word errors.
fn failing_pivot(a: MatRef<'_, f64>, k: usize, scratch: &mut Scratch, par: Par) -> f64 {
    if k >= a.nrows() {
        return f64::NAN;
    }
    let mut lead = a.submatrix(0, 0, k, k).to_owned();
    let req = llt::factor::cholesky_in_place_scratch::<f64>(k, par, Default::default());
    if llt::factor::cholesky_in_place(
        lead.as_mut(),
        Default::default(),
        par,
        scratch.stack(req),
        Default::default(),
    )
    .is_err()
    {
        return a[(k, k)];
    }
    let mut row = Mat::<f64>::zeros(k, 1);
    for j in 0..k {
        row[(j, 0)] = a[(k, j)];
    }
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(lead.as_ref(), row.as_mut(), par);
    let s: f64 = (0..k).map(|j| row[(j, 0)] * row[(j, 0)]).sum();
    a[(k, k)] - s
}

/// Copies the lower triangle (with the diagonal) of `a` into `out` (the
/// strict upper triangle of `out` is left as it was) and returns the sum of
/// the copied entries.
fn copy_lower_sum(out: &mut Mat<f64>, a: MatRef<'_, f64>) -> f64 {
    const LANES: usize = 8;
    let mut total = 0.0;
    for j in 0..a.ncols() {
        let dst = &mut out.col_as_slice_mut(j)[j..];
        match a.col(j).try_as_col_major() {
            Some(src) => {
                let src = &src.as_slice()[j..];
                let mut acc = [0.0; LANES];
                let (dc, dr) = dst.as_chunks_mut::<LANES>();
                let (sc, sr) = src.as_chunks::<LANES>();
                for (d, s) in dc.iter_mut().zip(sc) {
                    *d = *s;
                    for l in 0..LANES {
                        acc[l] += s[l];
                    }
                }
                for (d, &s) in dr.iter_mut().zip(sr) {
                    *d = s;
                    total += s;
                }
                total += acc.iter().sum::<f64>();
            }
            None => {
                for (k, d) in dst.iter_mut().enumerate() {
                    *d = a[(j + k, j)];
                    total += *d;
                }
            }
        }
    }
    total
}

fn all_finite_lower(a: MatRef<'_, f64>) -> bool {
    (0..a.ncols()).all(|j| a.col(j).iter().skip(j).all(|x| x.is_finite()))
}

/// Whether every entry of `a` is finite.
pub fn all_finite(a: MatRef<'_, f64>) -> bool {
    (0..a.ncols()).all(|j| (0..a.nrows()).all(|i| a[(i, j)].is_finite()))
}

/// Sets the strict upper triangle to zero.
pub fn zero_upper(mut a: MatMut<'_, f64>) {
    for j in 1..a.ncols() {
        for i in 0..j.min(a.nrows()) {
            a[(i, j)] = 0.0;
        }
    }
}

/// Sets the strict lower triangle to zero.
pub fn zero_lower(mut a: MatMut<'_, f64>) {
    for j in 0..a.ncols() {
        for i in (j + 1)..a.nrows() {
            a[(i, j)] = 0.0;
        }
    }
}

/// Width of the column panels of [`mirror_panel`].
pub(crate) const PANEL: usize = 32;

/// Copies the strict lower triangle of a square matrix onto its upper
/// triangle, in panels of 32 columns: each `32 x 32` tile is read by
/// contiguous column slices into a small buffer and written out by contiguous
/// column slices, so both sides stream.
pub fn mirror_lower_to_upper(a: &mut Mat<f64>) {
    let n = a.nrows();
    for jb in (0..n).step_by(PANEL) {
        mirror_panel(a, jb, (jb + PANEL).min(n));
    }
}

/// Copies the strict lower triangle of the columns `jb..je` (at most
/// [`PANEL`] of them) of a square matrix onto the rows `jb..je` of the upper
/// triangle. Each `PANEL x PANEL` tile is read by contiguous column slices
/// into a small buffer and written out by contiguous column slices, so both
/// sides stream; a caller that has just written the panel finds it in cache.
pub(crate) fn mirror_panel(a: &mut Mat<f64>, jb: usize, je: usize) {
    const TILE: usize = PANEL;
    debug_assert!(je - jb <= TILE);
    let n = a.nrows();
    let mut buf = [0.0f64; TILE * TILE];
    // The diagonal tile.
    for j in jb..je {
        for i in (j + 1)..je {
            a[(j, i)] = a[(i, j)];
        }
    }
    for ib in (je..n).step_by(TILE) {
        let ie = (ib + TILE).min(n);
        let h = ie - ib;
        for (jj, j) in (jb..je).enumerate() {
            buf[jj * TILE..jj * TILE + h].copy_from_slice(&a.col_as_slice(j)[ib..ie]);
        }
        for (ii, i) in (ib..ie).enumerate() {
            let dst = &mut a.col_as_slice_mut(i)[jb..je];
            for (jj, d) in dst.iter_mut().enumerate() {
                *d = buf[jj * TILE + ii];
            }
        }
    }
}

/// Replaces a square `a` by `(a + a^T) / 2`.
pub fn symmetrize_in_place(mut a: MatMut<'_, f64>) {
    let n = a.nrows();
    for j in 0..n {
        for i in (j + 1)..n {
            let s = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = s;
            a[(j, i)] = s;
        }
    }
}

/// Solves `L L^T X = B` in place for a lower-triangular Cholesky factor `L`.
pub fn cholesky_solve_in_place(l: MatRef<'_, f64>, mut b: MatMut<'_, f64>, par: Par) {
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l, b.as_mut(), par);
    faer::linalg::triangular_solve::solve_upper_triangular_in_place(l.transpose(), b, par);
}

/// Writes `(L L^T)^-1` into `out` from the Cholesky factor `L`. Used where the
/// inverse itself is the quantity wanted (the gradient of a log-determinant).
pub fn cholesky_inverse_into(out: &mut Mat<f64>, l: MatRef<'_, f64>, scratch: &mut Scratch, par: Par) {
    let n = l.nrows();
    if out.nrows() != n || out.ncols() != n {
        *out = Mat::zeros(n, n);
    }
    let req = llt::inverse::inverse_scratch::<f64>(n, par);
    llt::inverse::inverse(out.as_mut(), l, par, scratch.stack(req));
    // faer writes the lower triangle only; mirror it tile by tile so both
    // the reads and the writes stay in cache.
    mirror_lower_to_upper(out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_rescues_a_singular_psd_matrix() {
        // Rank one: needs jitter.
        let a = Mat::from_fn(3, 3, |_, _| 1.0);
        let mut l = Mat::zeros(0, 0);
        let mut s = Scratch::default();
        let j = cholesky_into(&mut l, a.as_ref(), &JitterPolicy::default(), &mut s, Par::Seq, "t").unwrap();
        assert!(j > 0.0 && j <= 1e-4);
        let err = cholesky_into(&mut l, a.as_ref(), &JitterPolicy::strict(), &mut s, Par::Seq, "t");
        assert!(matches!(err, Err(AdError::NotPositiveDefinite { .. })));
    }

    #[test]
    fn indefinite_matrix_reports_its_pivot() {
        let a = faer::mat![[1.0, 2.0], [2.0, 1.0]];
        let mut l = Mat::zeros(0, 0);
        let mut s = Scratch::default();
        let err = cholesky_into(&mut l, a.as_ref(), &JitterPolicy::default(), &mut s, Par::Seq, "t").unwrap_err();
        match err {
            AdError::NotPositiveDefinite {
                index,
                pivot,
                max_jitter,
                ..
            } => {
                assert_eq!(index, 1);
                assert!((pivot + 3.0).abs() < 1e-12);
                assert!((max_jitter - 1e-4).abs() < 1e-18);
            }
            e => panic!("unexpected {e}"),
        }
    }

    #[test]
    fn faer_kernels_ignore_the_upper_triangle_of_the_factor() {
        // `cholesky_lower_into` leaves the strict upper triangle as it was;
        // the solves and the inverse from the factor must not read it.
        let n = 70;
        let b = Mat::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5);
        let a = &b * b.transpose() + Mat::<f64>::identity(n, n);
        let mut s = Scratch::default();
        let mut clean = Mat::zeros(n, n);
        cholesky_into(&mut clean, a.as_ref(), &JitterPolicy::default(), &mut s, Par::Seq, "t").unwrap();
        let mut dirty = Mat::from_fn(n, n, |_, _| f64::NAN);
        cholesky_lower_into(&mut dirty, a.as_ref(), &JitterPolicy::default(), &mut s, Par::Seq, "t").unwrap();
        let mut rhs = [
            Mat::from_fn(n, 2, |i, c| (i + c) as f64),
            Mat::from_fn(n, 2, |i, c| (i + c) as f64),
        ];
        let mut inv = [Mat::zeros(n, n), Mat::zeros(n, n)];
        for (k, l) in [&clean, &dirty].into_iter().enumerate() {
            cholesky_solve_in_place(l.as_ref(), rhs[k].as_mut(), Par::Seq);
            let req = llt::inverse::inverse_scratch::<f64>(n, Par::Seq);
            llt::inverse::inverse(inv[k].as_mut(), l.as_ref(), Par::Seq, s.stack(req));
        }
        assert_eq!(rhs[0], rhs[1]);
        for j in 0..n {
            for i in j..n {
                assert_eq!(inv[0][(i, j)], inv[1][(i, j)]);
            }
        }
    }

    #[test]
    fn mirror_copies_the_lower_triangle() {
        for n in [1, 5, 32, 33, 70] {
            let mut a = Mat::from_fn(n, n, |i, j| if i >= j { (i * n + j) as f64 } else { -1.0 });
            mirror_lower_to_upper(&mut a);
            for j in 0..n {
                for i in 0..n {
                    assert_eq!(a[(i, j)], (i.max(j) * n + i.min(j)) as f64);
                }
            }
        }
    }

    #[test]
    fn nan_is_an_error_not_a_factor() {
        let a = faer::mat![[1.0, f64::NAN], [f64::NAN, 1.0]];
        let mut l = Mat::zeros(0, 0);
        let mut s = Scratch::default();
        let err = cholesky_into(&mut l, a.as_ref(), &JitterPolicy::default(), &mut s, Par::Seq, "t");
        assert!(matches!(err, Err(AdError::NonFinite { .. })));
    }
}
