//! L-BFGS with a strong-Wolfe (More-Thuente) line search, from the `argmin`
//! crate, behind the same objective interface as [`Adam`](super::Adam).
//!
//! argmin asks for the cost and the gradient separately at the same point;
//! the wrapper evaluates both in one call of the objective and caches them.
//! The wrapper also remembers the best point evaluated, so an interrupted or
//! failed line search still returns the best it saw.

use std::cell::RefCell;

use argmin::core::{CostFunction, Executor, Gradient, State, TerminationReason, TerminationStatus};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;

use super::{Control, OptimReport, Progress, StopReason, norm};
use crate::error::AdError;

/// Settings of [`Lbfgs`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LbfgsConfig {
    /// Number of correction pairs kept (history length), >= 1.
    pub memory: usize,
    /// Iteration budget.
    pub max_iters: usize,
    /// Stop when the gradient norm falls below this.
    pub grad_tolerance: f64,
    /// Stop when the objective changes by less than this between iterations.
    pub cost_tolerance: f64,
}

impl Default for LbfgsConfig {
    fn default() -> Self {
        Self {
            memory: 10,
            max_iters: 200,
            grad_tolerance: 1e-8,
            cost_tolerance: 1e-14,
        }
    }
}

impl LbfgsConfig {
    /// Checks every setting, naming the first one out of range.
    pub fn validate(&self) -> Result<(), AdError> {
        if self.memory == 0 {
            return Err(AdError::InvalidSetting {
                name: "memory",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if !(self.grad_tolerance >= 0.0) {
            return Err(AdError::InvalidSetting {
                name: "grad_tolerance",
                value: self.grad_tolerance,
                reason: "must be non-negative",
            });
        }
        if !(self.cost_tolerance >= 0.0) {
            return Err(AdError::InvalidSetting {
                name: "cost_tolerance",
                value: self.cost_tolerance,
                reason: "must be non-negative",
            });
        }
        Ok(())
    }
}

/// L-BFGS minimiser.
///
/// ```
/// use ad_core::optim::{Lbfgs, LbfgsConfig};
/// let report = Lbfgs::new(LbfgsConfig::default()).minimize(
///     |x: &[f64], g: &mut [f64]| {
///         g[0] = 2.0 * (x[0] - 1.0);
///         g[1] = 20.0 * (x[1] + 2.0);
///         Ok::<_, ad_core::AdError>((x[0] - 1.0).powi(2) + 10.0 * (x[1] + 2.0).powi(2))
///     },
///     &[0.0, 0.0],
/// )?;
/// assert!((report.x[0] - 1.0).abs() < 1e-6 && (report.x[1] + 2.0).abs() < 1e-6);
/// # Ok::<(), ad_core::AdError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Lbfgs {
    config: LbfgsConfig,
}

struct Cache {
    x: Vec<f64>,
    value: f64,
    grad: Vec<f64>,
    valid: bool,
    best_x: Vec<f64>,
    best: f64,
    evaluations: usize,
}

struct Problem<'a, E, F, O> {
    f: RefCell<&'a mut F>,
    observer: RefCell<&'a mut O>,
    cache: RefCell<Cache>,
    error: RefCell<Option<E>>,
    interrupted: RefCell<bool>,
}

impl<E, F, O> Problem<'_, E, F, O>
where
    F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
    O: FnMut(&Progress) -> Control,
{
    fn eval(&self, x: &[f64]) -> Result<(f64, Vec<f64>), argmin::core::Error> {
        {
            let c = self.cache.borrow();
            if c.valid && c.x == x {
                return Ok((c.value, c.grad.clone()));
            }
        }
        let mut grad = vec![0.0; x.len()];
        let value = match (self.f.borrow_mut())(x, &mut grad) {
            Ok(v) => v,
            Err(e) => {
                *self.error.borrow_mut() = Some(e);
                return Err(argmin::core::Error::msg("objective failed"));
            }
        };
        let mut c = self.cache.borrow_mut();
        c.evaluations += 1;
        c.x.clear();
        c.x.extend_from_slice(x);
        c.value = value;
        c.grad.clone_from(&grad);
        c.valid = true;
        // A non-finite trial point is reported to the line search as +inf so
        // that it backs off, rather than as an error.
        let finite = value.is_finite() && grad.iter().all(|g| g.is_finite());
        if finite && value < c.best {
            c.best = value;
            c.best_x.clear();
            c.best_x.extend_from_slice(x);
        }
        let progress = Progress {
            iteration: c.evaluations,
            value,
            grad_norm: norm(&grad),
        };
        drop(c);
        if (self.observer.borrow_mut())(&progress) == Control::Stop {
            *self.interrupted.borrow_mut() = true;
            return Err(argmin::core::Error::msg("interrupted"));
        }
        if finite {
            Ok((value, grad))
        } else {
            Ok((f64::INFINITY, grad))
        }
    }
}

impl<E, F, O> CostFunction for &Problem<'_, E, F, O>
where
    F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
    O: FnMut(&Progress) -> Control,
{
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, p: &Self::Param) -> Result<Self::Output, argmin::core::Error> {
        self.eval(p).map(|(v, _)| v)
    }
}

impl<E, F, O> Gradient for &Problem<'_, E, F, O>
where
    F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
    O: FnMut(&Progress) -> Control,
{
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;

    fn gradient(&self, p: &Self::Param) -> Result<Self::Gradient, argmin::core::Error> {
        self.eval(p).map(|(_, g)| g)
    }
}

impl Lbfgs {
    /// L-BFGS with these settings.
    pub fn new(config: LbfgsConfig) -> Self {
        Self { config }
    }

    /// The settings.
    pub fn config(&self) -> &LbfgsConfig {
        &self.config
    }

    /// Minimises `f` from `x0`.
    pub fn minimize<E, F>(&self, f: F, x0: &[f64]) -> Result<OptimReport, E>
    where
        E: From<AdError>,
        F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
    {
        self.minimize_observed(f, x0, |_| Control::Continue)
    }

    /// Minimises `f` from `x0`, calling `observer` after every evaluation of
    /// the objective (L-BFGS evaluates one or more points per iteration).
    pub fn minimize_observed<E, F, O>(&self, mut f: F, x0: &[f64], mut observer: O) -> Result<OptimReport, E>
    where
        E: From<AdError>,
        F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
        O: FnMut(&Progress) -> Control,
    {
        self.config.validate()?;
        // Check the starting point first: argmin would only say "failed".
        let mut g0 = vec![0.0; x0.len()];
        let v0 = f(x0, &mut g0)?;
        if !v0.is_finite() || g0.iter().any(|g| !g.is_finite()) {
            return Err(AdError::NonFiniteObjective {
                optimiser: "lbfgs",
                iteration: 0,
            }
            .into());
        }
        let problem = Problem {
            f: RefCell::new(&mut f),
            observer: RefCell::new(&mut observer),
            cache: RefCell::new(Cache {
                x: x0.to_vec(),
                value: v0,
                grad: g0,
                valid: true,
                best_x: x0.to_vec(),
                best: v0,
                evaluations: 1,
            }),
            error: RefCell::new(None),
            interrupted: RefCell::new(false),
        };
        let setting = |e: argmin::core::Error| AdError::Solver(e.to_string());
        let linesearch = MoreThuenteLineSearch::new();
        let solver = LBFGS::new(linesearch, self.config.memory)
            .with_tolerance_grad(self.config.grad_tolerance)
            .map_err(setting)?
            .with_tolerance_cost(self.config.cost_tolerance)
            .map_err(setting)?;
        let max_iters = self.config.max_iters as u64;
        let result = Executor::new(&problem, solver)
            .configure(|state| state.param(x0.to_vec()).max_iters(max_iters))
            .timer(false)
            .run();
        if let Some(e) = problem.error.borrow_mut().take() {
            return Err(e);
        }
        let interrupted = *problem.interrupted.borrow();
        let (iterations, stop) = match &result {
            Ok(res) => {
                let state = res.state();
                let stop = match state.get_termination_status() {
                    TerminationStatus::Terminated(TerminationReason::MaxItersReached) => StopReason::MaxIterations,
                    TerminationStatus::Terminated(TerminationReason::SolverConverged) => {
                        if state
                            .get_gradient()
                            .is_some_and(|g| norm(g) < self.config.grad_tolerance)
                        {
                            StopReason::GradientTolerance
                        } else {
                            StopReason::CostTolerance
                        }
                    }
                    TerminationStatus::Terminated(TerminationReason::SolverExit(m)) => {
                        StopReason::LineSearch(m.clone())
                    }
                    other => StopReason::LineSearch(other.to_string()),
                };
                (state.get_iter() as usize, stop)
            }
            Err(_) if interrupted => (0, StopReason::Interrupted),
            Err(e) => (0, StopReason::LineSearch(e.to_string())),
        };
        let cache = problem.cache.into_inner();
        Ok(OptimReport {
            x: cache.best_x,
            value: cache.best,
            iterations,
            evaluations: cache.evaluations,
            stop,
        })
    }
}
