//! Minimisers over a flat parameter vector.
//!
//! Both take an objective closure `f(x, grad) -> value` that writes the
//! gradient into `grad` and returns the value, so one forward and backward
//! pass on the tape serves both. Errors of the objective pass through
//! unchanged (any error type that can hold an [`AdError`](crate::AdError)).
//!
//! Progress is reported to an observer closure, never printed.

use crate::AdError;

mod adam;
mod lbfgs;

pub use adam::{Adam, AdamConfig, AdamState};
pub use lbfgs::{Lbfgs, LbfgsConfig};

/// One of the two optimisers with its settings, chosen by `kind` in a
/// config file (`{ kind = "lbfgs", ... }` or `{ kind = "adam", ... }`;
/// keys left out take that optimiser's defaults). The GP's training and the
/// policy's optimisation both choose by it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum OptimizerConfig {
    /// L-BFGS with a More-Thuente line search (defaults: memory 10, 200
    /// iterations, gradient tolerance 1e-8); it needs a deterministic
    /// objective.
    Lbfgs(LbfgsConfig),
    /// Adam (defaults: learning rate 1e-3, 1000 iterations).
    Adam(AdamConfig),
}

impl OptimizerConfig {
    /// Checks the chosen optimiser's settings.
    pub fn validate(&self) -> crate::Result<()> {
        match self {
            OptimizerConfig::Lbfgs(c) => c.validate(),
            OptimizerConfig::Adam(c) => c.validate(),
        }
    }

    /// Minimises `f` from `x0` with the chosen optimiser
    /// ([`Lbfgs::minimize_observed`], [`Adam::minimize_observed`]).
    pub fn minimize_observed<E, F, O>(&self, f: F, x0: &[f64], observer: O) -> Result<OptimReport, E>
    where
        E: From<AdError>,
        F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
        O: FnMut(&Progress) -> Control,
    {
        match self {
            OptimizerConfig::Lbfgs(c) => Lbfgs::new(c.clone()).minimize_observed(f, x0, observer),
            OptimizerConfig::Adam(c) => Adam::new(c.clone()).minimize_observed(f, x0, observer),
        }
    }
}

/// Why an optimiser stopped.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum StopReason {
    /// The gradient norm fell below the tolerance.
    GradientTolerance,
    /// The change in the objective fell below the tolerance.
    CostTolerance,
    /// The iteration budget was spent.
    MaxIterations,
    /// The observer asked to stop.
    Interrupted,
    /// The line search could not make progress (often: converged to rounding).
    LineSearch(String),
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::GradientTolerance => f.write_str("gradient norm below tolerance"),
            StopReason::CostTolerance => f.write_str("objective change below tolerance"),
            StopReason::MaxIterations => f.write_str("iteration budget spent"),
            StopReason::Interrupted => f.write_str("stopped by the observer"),
            StopReason::LineSearch(m) => write!(f, "line search stopped: {m}"),
        }
    }
}

/// What an optimiser reports when it stops.
#[derive(Debug, Clone)]
pub struct OptimReport {
    /// The best point found.
    pub x: Vec<f64>,
    /// The objective at `x`.
    pub value: f64,
    /// Iterations performed.
    pub iterations: usize,
    /// Objective evaluations (forward plus backward passes).
    pub evaluations: usize,
    /// Why it stopped.
    pub stop: StopReason,
}

impl OptimReport {
    /// Whether the stop was a convergence test rather than a budget or a failure.
    pub fn converged(&self) -> bool {
        matches!(self.stop, StopReason::GradientTolerance | StopReason::CostTolerance)
    }
}

/// One iteration as seen by an observer.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Iteration number, from 1.
    pub iteration: usize,
    /// Objective at the current point.
    pub value: f64,
    /// Euclidean norm of the gradient at the current point.
    pub grad_norm: f64,
}

/// What the observer tells the optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Go on.
    Continue,
    /// Stop now and report the best point so far.
    Stop,
}

pub(crate) fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
