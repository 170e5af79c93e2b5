//! A Gaussian belief on the tape and the propagation interface that the
//! unscented transform (this crate) and moment matching (crate `mm`) both
//! implement.

use ad_core::{Mat, Tape, Var};
use faer::MatRef;

use crate::error::{Result, UtError};

/// A Gaussian belief `x ~ N(mean, cov)` whose moments are tape variables:
/// `mean` a `1 x D` row, `cov` a `D x D` symmetric matrix. Valid until the
/// tape is cleared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Belief {
    /// The mean, `1 x D`.
    pub mean: Var,
    /// The covariance, `D x D`.
    pub cov: Var,
}

impl Belief {
    /// A belief from two variables, checking their shapes.
    pub fn new(tape: &Tape, mean: Var, cov: Var) -> Result<Self> {
        let b = Self { mean, cov };
        b.dim(tape)?;
        Ok(b)
    }

    /// A belief of constants (no gradient), copied from values.
    pub fn constant(tape: &mut Tape, mean: MatRef<'_, f64>, cov: MatRef<'_, f64>) -> Result<Self> {
        let mean = tape.constant_ref(mean);
        let cov = tape.constant_ref(cov);
        Self::new(tape, mean, cov)
    }

    /// A belief of parameters (gradients flow to them), copied from values.
    pub fn param(tape: &mut Tape, mean: MatRef<'_, f64>, cov: MatRef<'_, f64>) -> Result<Self> {
        let mean = tape.param_ref(mean);
        let cov = tape.param_ref(cov);
        Self::new(tape, mean, cov)
    }

    /// The state dimension `D`; an error unless the mean is `1 x D` and the
    /// covariance `D x D`.
    pub fn dim(&self, tape: &Tape) -> Result<usize> {
        gaussian_dim(tape, self.mean, self.cov, ("belief mean", "belief covariance"))
    }

    /// Copies of the current values `(mean, cov)`.
    pub fn values(&self, tape: &Tape) -> Result<(Mat<f64>, Mat<f64>)> {
        Ok((tape.value(self.mean)?.to_owned(), tape.value(self.cov)?.to_owned()))
    }
}

/// One step of uncertainty propagation on a tape: the belief over `x_t` in,
/// the Gaussian approximation of `x_{t+1}` out.
///
/// Implemented by [`UtPropagator`](crate::UtPropagator) here and by the
/// moment-matching propagator of crate `mm`, so that a rollout
/// ([`rollout`](fn@crate::rollout)) and the `pilco` crate can switch between
/// them by configuration. An implementation records its computation on
/// `tape` (so gradients flow back to the input belief and to whatever
/// parameters it holds as tape variables), must return an exactly symmetric
/// covariance, and reports failures as [`UtError`] (errors of its own can be
/// wrapped with [`UtError::external`]). It should not check positive
/// semi-definiteness itself: the rollout does that on the values and names
/// the step.
pub trait Propagate {
    /// Propagates `belief` one step.
    fn propagate(&self, tape: &mut Tape, belief: &Belief) -> Result<Belief>;
}

/// A closure `Fn(&mut Tape, &Belief) -> Result<Belief>` as a [`Propagate`]
/// (for tests, wrappers and quick experiments).
#[derive(Debug, Clone, Copy)]
pub struct PropagateFn<F>(pub F);

impl<F> Propagate for PropagateFn<F>
where
    F: Fn(&mut Tape, &Belief) -> Result<Belief>,
{
    fn propagate(&self, tape: &mut Tape, belief: &Belief) -> Result<Belief> {
        (self.0)(tape, belief)
    }
}

impl<P: Propagate + ?Sized> Propagate for &P {
    fn propagate(&self, tape: &mut Tape, belief: &Belief) -> Result<Belief> {
        (**self).propagate(tape, belief)
    }
}

impl<P: Propagate + ?Sized> Propagate for Box<P> {
    fn propagate(&self, tape: &mut Tape, belief: &Belief) -> Result<Belief> {
        (**self).propagate(tape, belief)
    }
}

/// `N` of a Gaussian given as a `1 x N` mean and an `N x N` covariance, or
/// the shape error naming (by `what`: mean, covariance) the one that is
/// wrong.
pub(crate) fn gaussian_dim(tape: &Tape, mean: Var, cov: Var, what: (&'static str, &'static str)) -> Result<usize> {
    let (r, n) = tape.shape(mean)?;
    if r != 1 {
        return Err(UtError::Shape {
            what: what.0,
            expected: "a 1 x N row".into(),
            got: (r, n),
        });
    }
    let cs = tape.shape(cov)?;
    if cs != (n, n) {
        return Err(UtError::Shape {
            what: what.1,
            expected: format!("{n} x {n}"),
            got: cs,
        });
    }
    Ok(n)
}
