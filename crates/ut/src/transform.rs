//! The unscented transform of a Gaussian through any function on the tape
//! (maths.md section 4).
//!
//! For `z ~ N(mu, P)` and `y = g(z)`, with `y_i = g(chi_i)`:
//!
//! ```text
//! m_y  = sum_i Wm_i y_i
//! S_y  = sum_i Wc_i (y_i - m_y)(y_i - m_y)^T          (symmetrised)
//! C_zy = sum_i Wc_i (chi_i - mu)(y_i - m_y)^T          (cov(z, y), N x M)
//! ```
//!
//! `g` is a closure over the whole sigma-point matrix (`(2N + 1) x N` in,
//! `(2N + 1) x M` out), so one transform adds a fixed handful of nodes:
//! Cholesky, sigma points, whatever `g` records, mean, covariance and
//! cross-covariance. Everything is differentiable with respect to `mu`, `P`
//! and any parameter the closure uses.

use ad_core::{Tape, Var};

use crate::error::{Result, UtError};
use crate::sigma::{SigmaPoints, UtParams};

/// The result of [`unscented_transform`].
#[derive(Debug, Clone)]
pub struct Transformed {
    /// `m_y`, `1 x M`.
    pub mean: Var,
    /// `S_y`, `M x M`, exactly symmetric.
    pub cov: Var,
    /// `C_zy = cov(z, y)`, `N x M`.
    pub cross_cov: Var,
    /// The transformed points `g(chi)`, `(2N + 1) x M`.
    pub outputs: Var,
    /// The sigma points they came from.
    pub sigma: SigmaPoints,
}

/// Checks that a closure returned one row per sigma point.
pub(crate) fn check_outputs(tape: &Tape, y: Var, count: usize, what: &'static str) -> Result<usize> {
    let (r, c) = tape.shape(y)?;
    if r != count {
        return Err(UtError::Shape {
            what,
            expected: format!("{count} rows, one per sigma point"),
            got: (r, c),
        });
    }
    Ok(c)
}

/// The unscented transform of `N(mean, cov)` (`mean` a `1 x N` row, `cov`
/// `N x N` symmetric) through `g`, a function of the sigma-point matrix.
///
/// ```
/// use ad_core::Tape;
/// use ut::{unscented_transform, UtParams};
///
/// let mut tape = Tape::new();
/// let mu = tape.param(faer::mat![[1.0, 0.5]]);
/// let p = tape.param(faer::mat![[0.1, 0.0], [0.0, 0.05]]);
/// let out = unscented_transform(&mut tape, mu, p, &UtParams::default(), |t, x| Ok(t.exp(x)?))?;
/// let m = tape.value(out.mean)?;
/// assert!((m[(0, 0)] - (1.0f64 + 0.05).exp()).abs() < 2e-3);
/// # Ok::<(), ut::UtError>(())
/// ```
pub fn unscented_transform<F>(tape: &mut Tape, mean: Var, cov: Var, params: &UtParams, g: F) -> Result<Transformed>
where
    F: FnOnce(&mut Tape, Var) -> Result<Var>,
{
    let sigma = SigmaPoints::new(tape, mean, cov, params, "transform")?;
    let outputs = g(tape, sigma.points)?;
    check_outputs(tape, outputs, sigma.count(), "output of the transformed function")?;
    let m = sigma.weighted_mean(tape, outputs)?;
    let s = sigma.covariance(tape, outputs, m)?;
    let c = sigma.cross_covariance(tape, outputs, m)?;
    Ok(Transformed {
        mean: m,
        cov: s,
        cross_cov: c,
        outputs,
        sigma,
    })
}
