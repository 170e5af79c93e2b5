//! Adam (Kingma and Ba 2015) with bias correction, optional gradient-norm
//! clipping, optional L2 weight decay and a learning-rate schedule hook.

use super::{Control, OptimReport, Progress, StopReason, norm};
use crate::error::AdError;

/// Settings of [`Adam`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Learning rate (step size), > 0.
    pub learning_rate: f64,
    /// Decay of the first-moment estimate, in [0, 1).
    pub beta1: f64,
    /// Decay of the second-moment estimate, in [0, 1).
    pub beta2: f64,
    /// Added to the root of the second moment, > 0.
    pub epsilon: f64,
    /// Iteration budget of [`Adam::minimize`].
    pub max_iters: usize,
    /// Rescale the gradient to at most this Euclidean norm, if set.
    pub clip_grad_norm: Option<f64>,
    /// L2 penalty coefficient added to the gradient (`grad += wd * x`).
    pub weight_decay: f64,
    /// Stop when the gradient norm falls below this (0 disables).
    pub grad_tolerance: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            max_iters: 1000,
            clip_grad_norm: None,
            weight_decay: 0.0,
            grad_tolerance: 0.0,
        }
    }
}

impl AdamConfig {
    /// Checks every setting, naming the first one out of range.
    pub fn validate(&self) -> Result<(), AdError> {
        let bad = |name, value, reason| Err(AdError::InvalidSetting { name, value, reason });
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate", self.learning_rate, "must be positive and finite");
        }
        if !(0.0..1.0).contains(&self.beta1) {
            return bad("beta1", self.beta1, "must be in [0, 1)");
        }
        if !(0.0..1.0).contains(&self.beta2) {
            return bad("beta2", self.beta2, "must be in [0, 1)");
        }
        if !(self.epsilon > 0.0) {
            return bad("epsilon", self.epsilon, "must be positive");
        }
        if let Some(c) = self.clip_grad_norm.filter(|c| !(*c > 0.0)) {
            return bad("clip_grad_norm", c, "must be positive");
        }
        if !(self.weight_decay >= 0.0) {
            return bad("weight_decay", self.weight_decay, "must be non-negative");
        }
        Ok(())
    }
}

/// The moment estimates of Adam, for loops that drive the steps themselves
/// (mini-batches: a new objective every step).
#[derive(Debug, Clone)]
pub struct AdamState {
    m: Vec<f64>,
    v: Vec<f64>,
    t: u64,
}

impl AdamState {
    /// Fresh state for `n` parameters.
    pub fn new(n: usize) -> Self {
        Self {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One Adam update of `x` with gradient `grad` (modified in place by
    /// clipping and weight decay) and learning rate `lr`.
    pub fn step(&mut self, config: &AdamConfig, lr: f64, x: &mut [f64], grad: &mut [f64]) -> Result<(), AdError> {
        if x.len() != self.m.len() || grad.len() != self.m.len() {
            return Err(AdError::LengthMismatch {
                what: "Adam step",
                expected: self.m.len(),
                got: x.len().min(grad.len()),
            });
        }
        if config.weight_decay > 0.0 {
            for (g, xi) in grad.iter_mut().zip(x.iter()) {
                *g += config.weight_decay * xi;
            }
        }
        if let Some(c) = config.clip_grad_norm {
            let n = norm(grad);
            if n > c {
                let s = c / n;
                grad.iter_mut().for_each(|g| *g *= s);
            }
        }
        self.t += 1;
        let (b1, b2) = (config.beta1, config.beta2);
        let c1 = 1.0 - b1.powi(self.t as i32);
        let c2 = 1.0 - b2.powi(self.t as i32);
        for i in 0..x.len() {
            let g = grad[i];
            self.m[i] = b1 * self.m[i] + (1.0 - b1) * g;
            self.v[i] = b2 * self.v[i] + (1.0 - b2) * g * g;
            let mhat = self.m[i] / c1;
            let vhat = self.v[i] / c2;
            x[i] -= lr * mhat / (vhat.sqrt() + config.epsilon);
        }
        Ok(())
    }
}

/// Adam over a fixed objective.
///
/// ```
/// use ad_core::optim::{Adam, AdamConfig};
/// let config = AdamConfig { learning_rate: 0.1, max_iters: 500, ..Default::default() };
/// let report = Adam::new(config)
///     .minimize(|x: &[f64], g: &mut [f64]| {
///         g[0] = 2.0 * (x[0] - 3.0);
///         Ok::<_, ad_core::AdError>((x[0] - 3.0).powi(2))
///     }, &[0.0])?;
/// assert!((report.x[0] - 3.0).abs() < 1e-2);
/// # Ok::<(), ad_core::AdError>(())
/// ```
pub struct Adam {
    config: AdamConfig,
    schedule: Option<Box<dyn Fn(usize) -> f64 + Send + Sync>>,
}

impl std::fmt::Debug for Adam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Adam")
            .field("config", &self.config)
            .field("schedule", &self.schedule.is_some())
            .finish()
    }
}

impl Adam {
    /// Adam with these settings and a constant learning rate.
    pub fn new(config: AdamConfig) -> Self {
        Self { config, schedule: None }
    }

    /// Multiplies the learning rate at iteration `t` (from 0) by `schedule(t)`.
    pub fn with_schedule(mut self, schedule: impl Fn(usize) -> f64 + Send + Sync + 'static) -> Self {
        self.schedule = Some(Box::new(schedule));
        self
    }

    /// The settings.
    pub fn config(&self) -> &AdamConfig {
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

    /// Minimises `f` from `x0`, calling `observer` after every iteration.
    /// Returns the best point seen (Adam is not monotone).
    pub fn minimize_observed<E, F, O>(&self, mut f: F, x0: &[f64], mut observer: O) -> Result<OptimReport, E>
    where
        E: From<AdError>,
        F: FnMut(&[f64], &mut [f64]) -> Result<f64, E>,
        O: FnMut(&Progress) -> Control,
    {
        self.config.validate()?;
        let n = x0.len();
        let mut x = x0.to_vec();
        let mut grad = vec![0.0; n];
        let mut state = AdamState::new(n);
        let mut best_x = x.clone();
        let mut best = f64::INFINITY;
        let mut stop = StopReason::MaxIterations;
        let mut iterations = 0;
        let mut evaluations = 0;
        for t in 0..self.config.max_iters {
            let value = f(&x, &mut grad)?;
            evaluations += 1;
            if !value.is_finite() || grad.iter().any(|g| !g.is_finite()) {
                if t == 0 {
                    return Err(AdError::NonFiniteObjective {
                        optimiser: "adam",
                        iteration: t,
                    }
                    .into());
                }
                stop = StopReason::LineSearch(format!("non-finite objective at iteration {t}; kept the best point"));
                break;
            }
            if value < best {
                best = value;
                best_x.copy_from_slice(&x);
            }
            let gn = norm(&grad);
            iterations = t + 1;
            if observer(&Progress {
                iteration: t + 1,
                value,
                grad_norm: gn,
            }) == Control::Stop
            {
                stop = StopReason::Interrupted;
                break;
            }
            if gn < self.config.grad_tolerance {
                stop = StopReason::GradientTolerance;
                break;
            }
            let lr = self.config.learning_rate * self.schedule.as_ref().map_or(1.0, |s| s(t));
            state.step(&self.config, lr, &mut x, &mut grad)?;
        }
        if stop == StopReason::MaxIterations {
            // Evaluate the final point too: it may be the best.
            let value = f(&x, &mut grad)?;
            evaluations += 1;
            if value.is_finite() && value < best {
                best = value;
                best_x.copy_from_slice(&x);
            }
        }
        Ok(OptimReport {
            x: best_x,
            value: best,
            iterations,
            evaluations,
            stop,
        })
    }
}
