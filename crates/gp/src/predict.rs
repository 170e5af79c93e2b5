//! The predictive interface shared by the models of this crate and the deep
//! kernel GP of `dkl`.

use ad_core::{AdError, Tape, Var};
use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

/// Which variance a prediction returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceKind {
    /// The variance of the latent function `f(x*)`, `sf2 - k*^T Ky^-1 k*`
    /// (maths.md section 2; what propagation and moment matching use).
    #[default]
    Latent,
    /// The variance of a noisy observation `y* = f(x*) + eps`: latent plus
    /// the noise variance.
    Noisy,
}

/// Predictions at `m` test points of a model with `P` outputs, in data units.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// Predictive means, `m x P`.
    pub mean: Mat<f64>,
    /// Predictive variances, `m x P` (latent or noisy as asked).
    pub variance: Mat<f64>,
}

/// Predictions recorded on a tape: two nodes, each `m x P`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TapePrediction {
    /// Predictive means, `m x P`.
    pub mean: Var,
    /// Predictive variances, `m x P`.
    pub variance: Var,
}

/// A model that predicts a Gaussian per output at deterministic test inputs
/// (one row per test point), off the tape and on it.
///
/// The outputs are independent: a prediction is a mean and a variance per
/// output and test point, no cross-output covariance. On the tape the
/// training data and the posterior are constants and gradients flow to the
/// test inputs only (maths.md section 3), which is what uncertainty propagation
/// differentiates.
pub trait Predictive {
    /// The error of the model.
    type Error: std::error::Error + From<AdError>;

    /// Number of input columns a test point has.
    fn input_dim(&self) -> usize;

    /// Number of outputs `P`.
    fn output_dim(&self) -> usize;

    /// Means and variances at the rows of `x` (`m x input_dim`).
    fn predict(&self, x: MatRef<'_, f64>, variance: VarianceKind) -> Result<Prediction, Self::Error>;

    /// Means and variances at the rows of the node `x` (`m x input_dim`),
    /// recorded on `tape`.
    fn predict_on_tape(&self, tape: &mut Tape, x: Var, variance: VarianceKind) -> Result<TapePrediction, Self::Error>;

    /// The means alone at the rows of the node `x` (`m x P`), recorded on
    /// `tape`. The default discards the variance of
    /// [`predict_on_tape`](Self::predict_on_tape); the GPs of this crate and
    /// of `dkl` skip its `O(n^2)` work per row (for propagation without
    /// model variance, thesis Algorithm 3).
    fn predict_mean_on_tape(&self, tape: &mut Tape, x: Var) -> Result<Var, Self::Error> {
        Ok(self.predict_on_tape(tape, x, VarianceKind::Latent)?.mean)
    }
}
