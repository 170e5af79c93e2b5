//! Batch normalisation (thesis eqs. 3-10 to 3-13) with train and eval modes.
//!
//! For a batch `x` (`m x c`, one sample a row), per feature `k`:
//!
//! - train mode: `mu_k = 1/m sum_i x_ik`, `s2_k = 1/m sum_i (x_ik - mu_k)^2`
//!   (the biased batch variance), `y_ik = gamma_k (x_ik - mu_k) / sqrt(s2_k + eps) + beta_k`;
//! - eval mode: the same map with the running statistics in place of
//!   `mu` and `s2`, a fixed affine map `y = x a + t` with
//!   `a = gamma / sqrt(rv + eps)`, `t = beta - rm a`;
//! - after each training step the running statistics move towards the
//!   batch's: `rm <- (1 - momentum) rm + momentum mu`,
//!   `rv <- (1 - momentum) rv + momentum s2 m / (m - 1)` (the unbiased batch
//!   variance, as PyTorch's `BatchNorm1d`). They start at 0 and 1.
//!
//! On the tape the train-mode layer is a handful of whole-batch nodes (two
//! column reductions, a centring, a square, a square root and a scaled
//! shift), so its gradient with respect to `x`, `gamma` and `beta` comes
//! from the ops' own vector-Jacobian products. A batch of one sample has no
//! variance: [`DklError::BatchTooSmall`].

use ad_core::{Tape, Var};
use faer::{Mat, MatRef};

use crate::error::{DklError, Result};

/// The statistics of one training batch, to update the running averages.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchStats {
    /// Batch mean per feature.
    pub mean: Vec<f64>,
    /// Biased batch variance per feature (what the batch was normalised by).
    pub variance: Vec<f64>,
    /// Number of samples `m >= 2`.
    pub batch_size: usize,
}

/// A batch-normalisation layer over `c` features: scale `gamma`, shift
/// `beta` (learned) and the running mean and variance (tracked).
#[derive(Debug, Clone, PartialEq)]
pub struct BatchNorm {
    pub(crate) gamma: Mat<f64>,
    pub(crate) beta: Mat<f64>,
    pub(crate) running_mean: Vec<f64>,
    pub(crate) running_var: Vec<f64>,
    pub(crate) momentum: f64,
    pub(crate) eps: f64,
}

impl BatchNorm {
    /// A fresh layer: `gamma = 1`, `beta = 0`, running mean 0, running
    /// variance 1.
    pub fn new(width: usize, momentum: f64, eps: f64) -> Self {
        Self {
            gamma: Mat::from_fn(1, width, |_, _| 1.0),
            beta: Mat::zeros(1, width),
            running_mean: vec![0.0; width],
            running_var: vec![1.0; width],
            momentum,
            eps,
        }
    }

    /// Number of features `c`.
    pub fn width(&self) -> usize {
        self.gamma.ncols()
    }

    /// The scale `gamma` (`1 x c`).
    pub fn gamma(&self) -> MatRef<'_, f64> {
        self.gamma.as_ref()
    }

    /// The shift `beta` (`1 x c`).
    pub fn beta(&self) -> MatRef<'_, f64> {
        self.beta.as_ref()
    }

    /// Running mean per feature.
    pub fn running_mean(&self) -> &[f64] {
        &self.running_mean
    }

    /// Running variance per feature.
    pub fn running_var(&self) -> &[f64] {
        &self.running_var
    }

    /// Momentum of the running statistics.
    pub fn momentum(&self) -> f64 {
        self.momentum
    }

    /// The `eps` added to the variance.
    pub fn eps(&self) -> f64 {
        self.eps
    }

    /// Replaces the running statistics (e.g. from a file); lengths must be
    /// the width and variances positive.
    pub fn set_running_stats(&mut self, mean: Vec<f64>, var: Vec<f64>) -> Result<()> {
        let c = self.width();
        for (what, v) in [("running mean entries", &mean), ("running variance entries", &var)] {
            if v.len() != c {
                return Err(DklError::DimensionMismatch {
                    what,
                    expected: c,
                    got: v.len(),
                });
            }
        }
        if let Some(k) = var.iter().position(|v| !(*v >= 0.0 && v.is_finite())) {
            return Err(DklError::InvalidConfig {
                field: "batch norm running variance",
                reason: format!("entry {k} is {}: must be non-negative and finite", var[k]),
            });
        }
        self.running_mean = mean;
        self.running_var = var;
        Ok(())
    }

    /// Train mode on the tape: normalise `x` (`m x c`, `m >= 2`) by its own
    /// batch statistics, then scale by `gamma` and shift by `beta` (nodes,
    /// `1 x c`). Returns the output and the batch statistics (the running
    /// averages are not touched: apply them with [`update`](Self::update)).
    pub fn forward_train_on_tape(&self, tape: &mut Tape, x: Var, gamma: Var, beta: Var) -> Result<(Var, BatchStats)> {
        let (m, c) = tape.shape(x)?;
        if m < 2 {
            return Err(DklError::BatchTooSmall { size: m });
        }
        self.check_width(c)?;
        let inv_m = 1.0 / m as f64;
        let s = tape.sum_rows(x)?;
        let mu = tape.scale(s, inv_m)?;
        let xc = tape.sub(x, mu)?;
        let sq = tape.square(xc)?;
        let ss = tape.sum_rows(sq)?;
        let var = tape.scale(ss, inv_m)?;
        let ve = tape.shift(var, self.eps)?;
        let sd = tape.sqrt(ve)?;
        let a = tape.div(gamma, sd)?;
        let y = tape.mul(xc, a)?;
        let y = tape.add(y, beta)?;
        let stats = BatchStats {
            mean: row(tape.value(mu)?),
            variance: row(tape.value(var)?),
            batch_size: m,
        };
        Ok((y, stats))
    }

    /// Eval mode on the tape: the affine map of the running statistics with
    /// `gamma` and `beta` given as nodes (`1 x c`), so the output is
    /// differentiable with respect to `x`, `gamma` and `beta`.
    pub fn forward_eval_on_tape(&self, tape: &mut Tape, x: Var, gamma: Var, beta: Var) -> Result<Var> {
        let (_, c) = tape.shape(x)?;
        self.check_width(c)?;
        let inv_sd: Vec<f64> = self.running_var.iter().map(|v| 1.0 / (v + self.eps).sqrt()).collect();
        let inv_sd = tape.constant_slice(1, c, &inv_sd)?;
        let rm = tape.constant_slice(1, c, &self.running_mean)?;
        let a = tape.mul(gamma, inv_sd)?;
        let ma = tape.mul(rm, a)?;
        let t = tape.sub(beta, ma)?;
        let y = tape.mul(x, a)?;
        Ok(tape.add(y, t)?)
    }

    /// The eval-mode map as `y = x diag(a) + t`: returns `(a, t)`.
    pub fn eval_affine(&self) -> (Vec<f64>, Vec<f64>) {
        let c = self.width();
        let mut a = vec![0.0; c];
        let mut t = vec![0.0; c];
        for k in 0..c {
            a[k] = self.gamma[(0, k)] / (self.running_var[k] + self.eps).sqrt();
            t[k] = self.beta[(0, k)] - self.running_mean[k] * a[k];
        }
        (a, t)
    }

    /// Train mode off the tape: the output and the batch statistics.
    pub fn forward_train(&self, x: MatRef<'_, f64>) -> Result<(Mat<f64>, BatchStats)> {
        let (m, c) = (x.nrows(), x.ncols());
        if m < 2 {
            return Err(DklError::BatchTooSmall { size: m });
        }
        self.check_width(c)?;
        let mut mean = vec![0.0; c];
        let mut variance = vec![0.0; c];
        for k in 0..c {
            let mu = (0..m).map(|i| x[(i, k)]).sum::<f64>() / m as f64;
            let s2 = (0..m).map(|i| (x[(i, k)] - mu).powi(2)).sum::<f64>() / m as f64;
            mean[k] = mu;
            variance[k] = s2;
        }
        let y = Mat::from_fn(m, c, |i, k| {
            self.gamma[(0, k)] * (x[(i, k)] - mean[k]) / (variance[k] + self.eps).sqrt() + self.beta[(0, k)]
        });
        Ok((
            y,
            BatchStats {
                mean,
                variance,
                batch_size: m,
            },
        ))
    }

    /// Eval mode off the tape.
    pub fn forward_eval(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        self.check_width(x.ncols())?;
        let (a, t) = self.eval_affine();
        Ok(Mat::from_fn(x.nrows(), x.ncols(), |i, k| x[(i, k)] * a[k] + t[k]))
    }

    /// Moves the running statistics towards those of a training batch (see
    /// the module docs).
    pub fn update(&mut self, stats: &BatchStats) {
        let mo = self.momentum;
        let m = stats.batch_size as f64;
        let unbias = if stats.batch_size > 1 { m / (m - 1.0) } else { 1.0 };
        for k in 0..self.width() {
            self.running_mean[k] = (1.0 - mo) * self.running_mean[k] + mo * stats.mean[k];
            self.running_var[k] = (1.0 - mo) * self.running_var[k] + mo * stats.variance[k] * unbias;
        }
    }

    fn check_width(&self, c: usize) -> Result<()> {
        if c != self.width() {
            return Err(DklError::DimensionMismatch {
                what: "features entering batch norm (its width)",
                expected: self.width(),
                got: c,
            });
        }
        Ok(())
    }
}

fn row(m: MatRef<'_, f64>) -> Vec<f64> {
    (0..m.ncols()).map(|k| m[(0, k)]).collect()
}
