//! Scaled sigma points and their weights (SPEC section 4, Wan & van der
//! Merwe).
//!
//! For `z ~ N(mu, P)` in `R^N`:
//!
//! ```text
//! lambda = alpha^2 (N + kappa) - N
//! chi_0 = mu,  chi_i = mu + c_i,  chi_{i+N} = mu - c_i,   c_i = column i of chol((N + lambda) P)
//! Wm_0 = lambda / (N + lambda),  Wc_0 = Wm_0 + (1 - alpha^2 + beta)
//! Wm_i = Wc_i = 1 / (2 (N + lambda)),  i = 1..2N
//! ```
//!
//! The sigma points are the rows of one `(2N + 1) x N` matrix on the tape:
//! drawing them adds two nodes (the Cholesky factor, with the tape's jitter
//! policy, and the fused point matrix) whatever `N` is.

use std::sync::Arc;

use ad_core::{Tape, Var};
use serde::{Deserialize, Serialize};

use crate::error::{Result, UtError};
use crate::ops;

/// The three parameters of the scaled unscented transform.
///
/// Defaults `alpha = 1`, `beta = 0`, `kappa = 0`: `lambda = 0`, so the
/// central point has weight 0 and all weights are non-negative, which keeps
/// every predicted covariance positive semi-definite. The thesis's
/// suggestions (`beta = 2` for Gaussians, `kappa = 3 - N`) are available by
/// setting the fields; a negative `Wc_0` can then make a covariance
/// indefinite, which a rollout reports as an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UtParams {
    /// Spread of the points around the mean (`alpha > 0`).
    pub alpha: f64,
    /// Prior knowledge of the distribution; enters only `Wc_0`.
    pub beta: f64,
    /// Secondary scaling; `N + kappa` must be positive.
    pub kappa: f64,
}

impl Default for UtParams {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 0.0,
            kappa: 0.0,
        }
    }
}

impl UtParams {
    /// Parameters from their three values.
    pub const fn new(alpha: f64, beta: f64, kappa: f64) -> Self {
        Self { alpha, beta, kappa }
    }

    /// `lambda = alpha^2 (N + kappa) - N`.
    pub fn lambda(&self, dim: usize) -> f64 {
        self.alpha * self.alpha * (dim as f64 + self.kappa) - dim as f64
    }

    /// Checks that the values are finite and `alpha != 0` (what can be
    /// checked without the dimension); `stage` names them in the error.
    pub fn validate(&self, stage: &'static str) -> Result<()> {
        if !(self.alpha.is_finite() && self.beta.is_finite() && self.kappa.is_finite()) || self.alpha == 0.0 {
            return Err(UtError::InvalidConfig {
                name: "ut parameters",
                reason: format!(
                    "{stage} stage: alpha = {}, beta = {}, kappa = {} must be finite with alpha != 0",
                    self.alpha, self.beta, self.kappa
                ),
            });
        }
        Ok(())
    }

    /// The weights for an `N`-dimensional Gaussian; an error when
    /// `N + lambda <= 0`.
    pub fn weights(&self, dim: usize, stage: &'static str) -> Result<SigmaWeights> {
        self.validate(stage)?;
        let n = dim as f64;
        let lambda = self.lambda(dim);
        let spread = n + lambda;
        if !(spread > 0.0 && spread.is_finite()) || dim == 0 {
            return Err(UtError::InvalidParams {
                stage,
                alpha: self.alpha,
                kappa: self.kappa,
                dim,
                spread,
            });
        }
        let wi = 1.0 / (2.0 * spread);
        let mut mean = vec![wi; 2 * dim + 1];
        mean[0] = lambda / spread;
        let mut cov = mean.clone();
        cov[0] += 1.0 - self.alpha * self.alpha + self.beta;
        Ok(SigmaWeights {
            dim,
            spread,
            mean: mean.into(),
            cov: cov.into(),
        })
    }
}

/// Sigma-point weights for one dimension (shared, cheap to clone).
#[derive(Debug, Clone, PartialEq)]
pub struct SigmaWeights {
    dim: usize,
    spread: f64,
    mean: Arc<[f64]>,
    cov: Arc<[f64]>,
}

impl SigmaWeights {
    /// Dimension `N` of the Gaussian.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of sigma points, `2N + 1`.
    pub fn count(&self) -> usize {
        2 * self.dim + 1
    }

    /// `N + lambda`, the factor under the square root of the spread.
    pub fn spread(&self) -> f64 {
        self.spread
    }

    /// The mean weights `Wm_0..Wm_2N` (they sum to 1).
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The covariance weights `Wc_0..Wc_2N`.
    pub fn cov(&self) -> &[f64] {
        &self.cov
    }
}

/// The sigma points of `N(mu, P)` on a tape, with what the moments need.
#[derive(Debug, Clone)]
pub struct SigmaPoints {
    /// The `(2N + 1) x N` matrix of points, one a row (`chi_0 = mu` first,
    /// then `mu + c_i`, then `mu - c_i`).
    pub points: Var,
    /// The `1 x N` mean `mu` they were drawn from.
    pub mean: Var,
    /// The lower Cholesky factor of `P` (unscaled).
    pub chol: Var,
    /// The weights.
    pub weights: SigmaWeights,
}

impl SigmaPoints {
    /// Draws the points of `N(mean, cov)`: `mean` is `1 x N`, `cov` is
    /// `N x N` and symmetric (only its lower triangle is read, and its
    /// gradient is the symmetric one, valid along symmetric perturbations).
    /// The factorisation follows the tape's jitter policy (SPEC section 2).
    pub fn new(tape: &mut Tape, mean: Var, cov: Var, params: &UtParams, stage: &'static str) -> Result<Self> {
        let (r, n) = tape.shape(mean)?;
        if r != 1 {
            return Err(UtError::Shape {
                what: "mean of the Gaussian",
                expected: "a 1 x N row".into(),
                got: (r, n),
            });
        }
        let cs = tape.shape(cov)?;
        if cs != (n, n) {
            return Err(UtError::Shape {
                what: "covariance of the Gaussian",
                expected: format!("{n} x {n}"),
                got: cs,
            });
        }
        let weights = params.weights(n, stage)?;
        let chol = tape.cholesky(cov)?;
        let points = ops::sigma_points(tape, mean, chol, weights.spread().sqrt())?;
        Ok(Self {
            points,
            mean,
            chol,
            weights,
        })
    }

    /// Number of points, `2N + 1`.
    pub fn count(&self) -> usize {
        self.weights.count()
    }

    /// `sum_i Wm_i y_i` for transformed points `y` (`(2N + 1) x M`): `1 x M`.
    pub fn weighted_mean(&self, tape: &mut Tape, y: Var) -> Result<Var> {
        ops::weighted_mean(tape, y, &self.weights.mean)
    }

    /// `sum_i Wc_i (y_i - m)^T (y_i - m)`: `M x M`, exactly symmetric.
    pub fn covariance(&self, tape: &mut Tape, y: Var, m: Var) -> Result<Var> {
        ops::weighted_cov(tape, y, m, &self.weights.cov)
    }

    /// `sum_i Wc_i (chi_i - mu)^T (y_i - m)`: `N x M`, the cross-covariance
    /// `cov(z, y)` (not `P^-1` times it).
    pub fn cross_covariance(&self, tape: &mut Tape, y: Var, m: Var) -> Result<Var> {
        ops::weighted_cross_cov(tape, self.points, self.mean, y, m, &self.weights.cov)
    }
}
