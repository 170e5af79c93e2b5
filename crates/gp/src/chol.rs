//! The Cholesky factorisation of a kernel matrix, through the project's one
//! jitter policy.
//!
//! The plain factorisation (rung 0 of the ladder) runs in place on the lower
//! triangle the caller filled, so the common case copies nothing. When it
//! fails, the caller rebuilds the matrix into a spare buffer and the whole
//! ladder runs in [`ad_core::linalg::cholesky_into`], whose error names the
//! largest jitter tried.

use ad_core::linalg::{Scratch, cholesky_into};
use ad_core::{AdError, JitterPolicy};
use faer::linalg::cholesky::llt;
use faer::{Mat, Par};

/// Factorises the symmetric matrix whose lower triangle `a` holds; `a`
/// receives `L` in its lower triangle (the strict upper triangle is left as
/// it was after a plain success, zero after a jittered one). Returns the
/// absolute jitter added.
///
/// `rebuild` must write the lower triangle of the original matrix into the
/// buffer it is given (`n x n`).
pub(crate) fn cholesky_lower_in_place(
    a: &mut Mat<f64>,
    spare: &mut Mat<f64>,
    rebuild: impl FnOnce(&mut Mat<f64>),
    policy: &JitterPolicy,
    scratch: &mut Scratch,
    op: &'static str,
) -> Result<f64, AdError> {
    let n = a.nrows();
    let req = llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
    let plain = llt::factor::cholesky_in_place(
        a.as_mut(),
        Default::default(),
        Par::Seq,
        scratch.stack(req),
        Default::default(),
    );
    if plain.is_ok() && (0..n).all(|i| a[(i, i)].is_finite()) {
        return Ok(0.0);
    }
    if spare.nrows() != n || spare.ncols() != n {
        *spare = Mat::zeros(n, n);
    }
    rebuild(spare);
    cholesky_into(a, spare.as_ref(), policy, scratch, Par::Seq, op)
}
