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

/// What one propagation step returns: the successor belief and, when the
/// propagator forms them, the moments of the action taken at the input
/// belief (a rollout charges `E[|u|^2]` on them when asked,
/// [`RolloutOptions::action_cost`](crate::RolloutOptions::action_cost)).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// The Gaussian approximation of `x_{t+1}`.
    pub next: Belief,
    /// `N(m_u, S_u)` of the action at `x_t`, or `None`.
    pub action: Option<Belief>,
}

impl Step {
    /// A step that reports no action.
    pub fn state(next: Belief) -> Self {
        Self { next, action: None }
    }
}

/// An error that can say which rollout step it happened in.
///
/// Every [`Propagate`] error type implements it, so a rollout names the
/// step whatever crate the error comes from.
pub trait AtStep {
    /// Tags the error with step `step` (errors that already name a step are
    /// left as they are).
    fn at_step(self, step: usize) -> Self;
}

impl AtStep for UtError {
    fn at_step(self, step: usize) -> Self {
        UtError::at_step(self, step)
    }
}

/// One step of uncertainty propagation on a tape: the belief over `x_t` in,
/// the Gaussian approximation of `x_{t+1}` out.
///
/// Implemented by [`UtPropagator`](crate::UtPropagator) here, by the
/// moment-matching propagator of crate `mm`, and by the planner's
/// propagators of crate `pilco`, so that one rollout
/// ([`rollout`](fn@crate::rollout), [`rollout_with`](crate::rollout_with))
/// runs every one of them. An implementation records its computation on
/// `tape` (so gradients flow back to the input belief and to whatever
/// parameters it holds as tape variables), must return an exactly symmetric
/// covariance, and reports failures in its own crate's error type, which
/// converts from [`UtError`] (the rollout's own checks) and can name the
/// step ([`AtStep`]). It should not check positive semi-definiteness of the
/// successor itself: the rollout does that on the values, names the step
/// and, when asked, repairs it.
pub trait Propagate {
    /// The error of a step.
    type Error: From<UtError> + AtStep;

    /// Propagates `belief`, the belief over `x_t`, to `x_{t+1}`; `t` counts
    /// the steps of a rollout from 1 (`x_1` comes from step 1), for
    /// propagators whose points are drawn afresh per step.
    fn step(&self, tape: &mut Tape, belief: &Belief, t: usize) -> std::result::Result<Step, Self::Error>;

    /// The successor belief alone (step 1).
    fn propagate(&self, tape: &mut Tape, belief: &Belief) -> std::result::Result<Belief, Self::Error> {
        Ok(self.step(tape, belief, 1)?.next)
    }

    /// The coordinates in which the rollout checks (and repairs) the
    /// successor's covariance: `Some(c)` checks `S_ij c_i c_j`, for a
    /// propagator that works in scaled units where the coordinates are of
    /// one magnitude; `None` (the default) checks `S` as it is.
    fn check_scaling(&self) -> Option<&[f64]> {
        None
    }
}

/// A closure `Fn(&mut Tape, &Belief) -> Result<Belief>` as a [`Propagate`]
/// (for tests, wrappers and quick experiments).
#[derive(Debug, Clone, Copy)]
pub struct PropagateFn<F>(pub F);

impl<F> Propagate for PropagateFn<F>
where
    F: Fn(&mut Tape, &Belief) -> Result<Belief>,
{
    type Error = UtError;

    fn step(&self, tape: &mut Tape, belief: &Belief, _t: usize) -> Result<Step> {
        Ok(Step::state((self.0)(tape, belief)?))
    }
}

impl<P: Propagate + ?Sized> Propagate for &P {
    type Error = P::Error;

    fn step(&self, tape: &mut Tape, belief: &Belief, t: usize) -> std::result::Result<Step, P::Error> {
        (**self).step(tape, belief, t)
    }

    fn check_scaling(&self) -> Option<&[f64]> {
        (**self).check_scaling()
    }
}

impl<P: Propagate + ?Sized> Propagate for Box<P> {
    type Error = P::Error;

    fn step(&self, tape: &mut Tape, belief: &Belief, t: usize) -> std::result::Result<Step, P::Error> {
        (**self).step(tape, belief, t)
    }

    fn check_scaling(&self) -> Option<&[f64]> {
        (**self).check_scaling()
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
