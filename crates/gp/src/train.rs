//! Training: minimise the negative log marginal likelihood (plus the
//! negative log prior, for MAP) over the free hyperparameters, from the
//! current values and from seeded random restarts, keeping the best.
//!
//! The objective is evaluated on one [`Tape`] reused across iterations (its
//! buffers are recycled) with the fused [`MarginalLikelihood`] node (its
//! `n x n` buffers are kept too), so an iteration allocates nothing large.
//! A point where even the jitter ladder cannot factorise `Ky` is reported
//! to the optimiser as `+inf`, so a line search backs off from it.

use ad_core::optim::{Control, LbfgsConfig, OptimReport, Progress};
use ad_core::{JitterPolicy, Tape};
use faer::MatRef;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};
use crate::hyper::{HyperLayout, Hyperparameters};
use crate::kernel::KernelKind;
use crate::nlml::{GpVars, MarginalLikelihood};
use crate::prior::HyperPriors;
use crate::util::derive_seed;

/// The optimiser, chosen by `kind` in a config file (ad-core's, re-exported
/// here; GP hyperparameters with Adam usually want a learning rate of 1e-2
/// to 1e-1).
pub use ad_core::optim::OptimizerConfig;

/// The GP's default optimiser: L-BFGS with ad-core's defaults.
fn default_optimizer() -> OptimizerConfig {
    OptimizerConfig::Lbfgs(LbfgsConfig::default())
}

/// How a GP is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainingConfig {
    /// The optimiser; default L-BFGS.
    pub optimizer: OptimizerConfig,
    /// Extra random starts after the one from the current hyperparameters;
    /// default 0. The best final objective is kept, so restarts never give a
    /// worse result than none.
    pub restarts: usize,
    /// Spread of a random start in decades: each free hyperparameter is the
    /// current value times `10^u`, `u ~ U(-spread, spread)`; default 1.
    pub restart_spread: f64,
    /// Base seed of the restarts; each (output, restart) pair derives its
    /// own stream from it. Default 0.
    pub seed: u64,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            optimizer: default_optimizer(),
            restarts: 0,
            restart_spread: 1.0,
            seed: 0,
        }
    }
}

impl TrainingConfig {
    /// Checks every setting.
    pub fn validate(&self) -> Result<()> {
        if !(self.restart_spread >= 0.0 && self.restart_spread.is_finite()) {
            return Err(GpError::InvalidConfig {
                field: "training.restart_spread",
                reason: format!("must be non-negative and finite, got {}", self.restart_spread),
            });
        }
        Ok(self.optimizer.validate()?)
    }
}

/// One evaluation during training, as an observer sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainProgress {
    /// Output dimension being trained.
    pub output: usize,
    /// Start (0 = from the current hyperparameters, then the restarts).
    pub start: usize,
    /// Evaluation or iteration number within the start, from 1.
    pub evaluation: usize,
    /// The objective there.
    pub objective: f64,
    /// Norm of its gradient (unconstrained coordinates).
    pub grad_norm: f64,
}

/// The outcome of one start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StartReport {
    /// The objective at the starting point (`None` if it could not be evaluated).
    pub initial_objective: Option<f64>,
    /// The final objective (`None` if the start failed).
    pub objective: Option<f64>,
    /// Iterations of the optimiser.
    pub iterations: usize,
    /// Objective evaluations.
    pub evaluations: usize,
    /// Whether a convergence test stopped it.
    pub converged: bool,
    /// Norm of the gradient at its final point.
    pub grad_norm: f64,
    /// Why it stopped, or why it failed.
    pub stop: String,
}

/// What training did (model units for the objective values).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// Output dimension.
    pub output: usize,
    /// The minimised objective at the returned hyperparameters:
    /// `-log p(y | theta)`, minus `log p(theta)` with priors.
    pub objective: f64,
    /// `log p(y | theta)` there (of the targets in model units).
    pub log_marginal_likelihood: f64,
    /// `log p(theta)` there (0 without priors).
    pub log_prior: f64,
    /// Iterations of the best start.
    pub iterations: usize,
    /// Objective evaluations over all starts.
    pub evaluations: usize,
    /// Whether the best start stopped on a convergence test.
    pub converged: bool,
    /// Why the best start stopped.
    pub stop: String,
    /// Norm of the objective's gradient (unconstrained coordinates) at the
    /// returned point: small when a line search stopped at rounding level
    /// rather than on a convergence test.
    pub grad_norm: f64,
    /// Index of the best start.
    pub best_start: usize,
    /// Every start, in order.
    pub starts: Vec<StartReport>,
    /// The hyperparameters found, in data units.
    pub hyperparameters: Hyperparameters,
}

/// The training objective of one GP over the unconstrained vector.
pub(crate) struct Objective<'a> {
    kernel: KernelKind,
    x: MatRef<'a, f64>,
    y: MatRef<'a, f64>,
    layout: HyperLayout,
    priors: Option<HyperPriors>,
    hypers: Hyperparameters,
    tape: Tape,
    mll: MarginalLikelihood,
    output: usize,
    /// The factorisation error of the last failed evaluation.
    last_error: Option<GpError>,
    grad_l: Vec<f64>,
}

impl<'a> Objective<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        kernel: KernelKind,
        x: MatRef<'a, f64>,
        y: MatRef<'a, f64>,
        layout: HyperLayout,
        priors: Option<HyperPriors>,
        base: Hyperparameters,
        policy: &JitterPolicy,
        output: usize,
    ) -> Self {
        let mut tape = Tape::new();
        tape.set_jitter_policy(policy.clone());
        let d = x.ncols();
        Self {
            kernel,
            x,
            y,
            layout,
            priors,
            hypers: base,
            tape,
            mll: MarginalLikelihood::new(),
            output,
            last_error: None,
            grad_l: vec![0.0; d],
        }
    }

    /// The negative log marginal likelihood (without priors) and its
    /// gradient with respect to the natural hyperparameters `h`.
    pub(crate) fn nlml_natural(&mut self, h: &Hyperparameters) -> Result<(f64, Hyperparameters)> {
        let d = self.x.ncols();
        let tape = &mut self.tape;
        tape.clear();
        let x = tape.constant_ref(self.x);
        let y = tape.constant_ref(self.y);
        let vars = GpVars {
            lengthscales: tape.param_slice(1, d, &h.lengthscales)?,
            signal_variance: tape.param_scalar(h.signal_variance),
            noise_variance: tape.param_scalar(h.noise_variance),
        };
        let nlml = self
            .mll
            .neg_log_marginal_likelihood(tape, &self.kernel, x, y, &vars)
            .map_err(|e| match e {
                GpError::Ad(a) => GpError::from_ad(a, self.output),
                other => other,
            })?;
        let value = tape.scalar_value(nlml)?;
        tape.backward(nlml)?;
        tape.grad_into(vars.lengthscales, &mut self.grad_l)?;
        let mut grad = h.clone();
        grad.lengthscales.copy_from_slice(&self.grad_l);
        grad.signal_variance = tape.grad(vars.signal_variance).map_or(0.0, |g| g[(0, 0)]);
        grad.noise_variance = tape.grad(vars.noise_variance).map_or(0.0, |g| g[(0, 0)]);
        Ok((value, grad))
    }

    /// The objective at `u`, its gradient into `grad`.
    pub(crate) fn eval(&mut self, u: &[f64], grad: &mut [f64]) -> Result<f64> {
        let mut h = std::mem::replace(&mut self.hypers, Hyperparameters::new(vec![], 0.0, 0.0));
        self.layout.unpack_into(u, &mut h);
        let result = self.nlml_natural(&h);
        let out = match result {
            Ok((mut value, mut g)) => {
                if let Some(p) = &self.priors {
                    let (lp, glp) = h.log_prior(p);
                    value -= lp;
                    for (a, b) in g.lengthscales.iter_mut().zip(&glp.lengthscales) {
                        *a -= b;
                    }
                    g.signal_variance -= glp.signal_variance;
                    g.noise_variance -= glp.noise_variance;
                }
                self.layout.chain(u, &g, grad);
                Ok(value)
            }
            Err(e @ GpError::NotPositiveDefinite { .. }) => {
                // Let the line search back off.
                self.last_error = Some(e);
                grad.fill(0.0);
                Ok(f64::INFINITY)
            }
            Err(e) => Err(e),
        };
        self.hypers = h;
        out
    }
}

/// A random start around `h0`: every free hyperparameter times
/// `10^U(-spread, spread)`, kept above twice its lower bound.
fn perturb(h0: &Hyperparameters, layout: &HyperLayout, spread: f64, rng: &mut Xoshiro256PlusPlus) -> Hyperparameters {
    let mut h = h0.clone();
    let b = &layout.bounds;
    let draw = |v: f64, lower: f64, rng: &mut Xoshiro256PlusPlus| {
        let e: f64 = if spread > 0.0 {
            rng.random_range(-spread..spread)
        } else {
            0.0
        };
        (v * 10f64.powf(e)).max(2.0 * lower).max(f64::MIN_POSITIVE)
    };
    if !layout.fixed.lengthscales {
        for l in h.lengthscales.iter_mut() {
            *l = draw(*l, b.lengthscale, rng);
        }
    }
    if !layout.fixed.signal_variance {
        h.signal_variance = draw(h.signal_variance, b.signal_variance, rng);
    }
    if !layout.fixed.noise_variance {
        h.noise_variance = draw(h.noise_variance, b.noise_variance, rng);
    }
    h
}

/// Everything [`train`] needs besides the data.
pub(crate) struct TrainSetup<'a> {
    pub(crate) kernel: KernelKind,
    pub(crate) layout: HyperLayout,
    pub(crate) priors: Option<HyperPriors>,
    pub(crate) training: &'a TrainingConfig,
    pub(crate) policy: &'a JitterPolicy,
    pub(crate) output: usize,
}

/// Trains from `h0` (model units): returns the best hyperparameters (model
/// units) and the report (whose `hyperparameters` the caller converts).
pub(crate) fn train(
    setup: &TrainSetup<'_>,
    x: MatRef<'_, f64>,
    y: MatRef<'_, f64>,
    h0: &Hyperparameters,
    observer: &mut dyn FnMut(&TrainProgress) -> Control,
) -> Result<(Hyperparameters, TrainReport)> {
    let layout = &setup.layout;
    let mut objective = Objective::new(
        setup.kernel,
        x,
        y,
        layout.clone(),
        setup.priors,
        h0.clone(),
        setup.policy,
        setup.output,
    );
    let n_starts = 1 + setup.training.restarts;
    let mut starts = Vec::with_capacity(n_starts);
    let mut best: Option<(usize, OptimReport, f64)> = None;
    let mut first_error = None;
    let mut evaluations = 0;
    for start in 0..n_starts {
        let init = if start == 0 {
            h0.clone()
        } else {
            let seed = derive_seed(setup.training.seed, &[setup.output as u64, start as u64]);
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            perturb(h0, layout, setup.training.restart_spread, &mut rng)
        };
        let outcome = run_start(&mut objective, setup, &init, start, observer);
        match outcome {
            Ok(StartOutcome {
                report,
                initial,
                grad_norm,
            }) => {
                evaluations += report.evaluations;
                starts.push(StartReport {
                    initial_objective: initial,
                    objective: Some(report.value),
                    iterations: report.iterations,
                    evaluations: report.evaluations,
                    converged: report.converged(),
                    grad_norm,
                    stop: report.stop.to_string(),
                });
                let better = best.as_ref().is_none_or(|(_, b, _)| report.value < b.value);
                if better && report.value.is_finite() {
                    best = Some((start, report, grad_norm));
                }
            }
            Err(e) => {
                starts.push(StartReport {
                    initial_objective: None,
                    objective: None,
                    iterations: 0,
                    evaluations: 0,
                    converged: false,
                    grad_norm: f64::NAN,
                    stop: format!("failed: {e}"),
                });
                first_error.get_or_insert(e);
            }
        }
    }
    let Some((best_start, report, grad_norm)) = best else {
        return Err(first_error.unwrap_or(GpError::InvalidConfig {
            field: "training",
            reason: "no start produced a finite objective".into(),
        }));
    };
    let mut h = h0.clone();
    layout.unpack_into(&report.x, &mut h);
    let log_prior = setup.priors.map_or(0.0, |p| h.log_prior(&p).0);
    let log_marginal_likelihood = -(report.value + log_prior);
    let out = TrainReport {
        output: setup.output,
        objective: report.value,
        log_marginal_likelihood,
        log_prior,
        iterations: report.iterations,
        evaluations,
        converged: report.converged(),
        stop: report.stop.to_string(),
        grad_norm,
        best_start,
        starts,
        hyperparameters: h.clone(),
    };
    Ok((h, out))
}

/// What one start produced.
struct StartOutcome {
    report: OptimReport,
    /// The objective at the starting point.
    initial: Option<f64>,
    /// The gradient norm at the best point evaluated.
    grad_norm: f64,
}

/// One start: optimise from `init`.
fn run_start(
    objective: &mut Objective<'_>,
    setup: &TrainSetup<'_>,
    init: &Hyperparameters,
    start: usize,
    observer: &mut dyn FnMut(&TrainProgress) -> Control,
) -> Result<StartOutcome> {
    let layout = &setup.layout;
    let u0 = layout.pack(init)?;
    objective.hypers = init.clone();
    objective.last_error = None;
    // Every evaluation passes through `f` below (the optimisers evaluate
    // the starting point without showing it to the observer).
    let mut initial = None;
    let mut best = (f64::INFINITY, f64::NAN);
    let output = setup.output;
    let obs = |p: &Progress| {
        observer(&TrainProgress {
            output,
            start,
            evaluation: p.iteration,
            objective: p.value,
            grad_norm: p.grad_norm,
        })
    };
    if u0.is_empty() {
        // Everything fixed: one evaluation.
        let value = objective.eval(&u0, &mut [])?;
        if let Some(e) = objective.last_error.take() {
            return Err(e);
        }
        return Ok(StartOutcome {
            report: OptimReport {
                x: u0,
                value,
                iterations: 0,
                evaluations: 1,
                stop: ad_core::optim::StopReason::GradientTolerance,
            },
            initial: Some(value),
            grad_norm: 0.0,
        });
    }
    let f = |u: &[f64], g: &mut [f64]| {
        let value = objective.eval(u, g)?;
        if initial.is_none() {
            initial = Some(value);
        }
        if value <= best.0 {
            best = (value, g.iter().map(|x| x * x).sum::<f64>().sqrt());
        }
        Ok(value)
    };
    let result = setup.training.optimizer.minimize_observed(f, &u0, obs);
    match result {
        Ok(report) => {
            let grad_norm = if report.value <= best.0 { best.1 } else { f64::NAN };
            Ok(StartOutcome {
                report,
                initial,
                grad_norm,
            })
        }
        // A start that cannot be evaluated at all: say why.
        Err(GpError::Ad(ad_core::AdError::NonFiniteObjective { .. })) => {
            Err(objective.last_error.take().unwrap_or(GpError::InvalidConfig {
                field: "initial",
                reason: "the objective is not finite at the starting hyperparameters".into(),
            }))
        }
        Err(e) => Err(e),
    }
}
