//! The one error type of `ut`.

use ad_core::AdError;

/// Everything that can go wrong while sigma points are drawn, a Gaussian is
/// propagated, a reward is taken or a rollout is run.
///
/// Errors raised inside step `t` of a rollout come wrapped in
/// [`UtError::AtStep`], so the message always says where the trajectory
/// broke.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum UtError {
    /// A tape operation failed (shape mismatch, a Cholesky factorisation that
    /// failed after the whole jitter ladder, a non-finite value...).
    #[error(transparent)]
    Ad(#[from] AdError),
    /// UT parameters for which `N + lambda = alpha^2 (N + kappa)` is not
    /// positive, so the sigma points are undefined.
    #[error(
        "invalid UT parameters for the {stage} stage: alpha = {alpha}, kappa = {kappa} give \
         N + lambda = {spread} (N = {dim}); it must be positive and finite"
    )]
    InvalidParams {
        /// Which stage (`"policy"`, `"model"` or `"transform"`).
        stage: &'static str,
        /// The `alpha` given.
        alpha: f64,
        /// The `kappa` given.
        kappa: f64,
        /// Dimension of the Gaussian.
        dim: usize,
        /// The resulting `N + lambda`.
        spread: f64,
    },
    /// A configuration value outside its allowed range.
    #[error("invalid setting `{name}`: {reason}")]
    InvalidConfig {
        /// The setting.
        name: &'static str,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// An operand of the wrong shape (a belief whose mean is not a row, a
    /// closure that returned the wrong number of rows...).
    #[error("shape mismatch for {what}: expected {expected}, got {got:?}")]
    Shape {
        /// What was being checked.
        what: &'static str,
        /// The shape wanted, in words.
        expected: String,
        /// The shape received.
        got: (usize, usize),
    },
    /// The step needs the model's predictive variance (`model_variance =
    /// true`) and the model closure returned none.
    #[error("the model closure returned no predictive variance, but `model_variance` is on")]
    MissingVariance,
    /// A predicted state covariance that is not positive semi-definite: its
    /// smallest eigenvalue is below `-tolerance * max(1, largest)`.
    #[error(
        "step {step}: the state covariance is not positive semi-definite (smallest eigenvalue \
         {min_eigenvalue:e}, largest {max_eigenvalue:e})"
    )]
    NotPsd {
        /// The step whose covariance failed (`S_step`; 0 is the initial state).
        step: usize,
        /// Smallest eigenvalue.
        min_eigenvalue: f64,
        /// Largest eigenvalue.
        max_eigenvalue: f64,
    },
    /// A predicted mean or covariance with a NaN or an infinity.
    #[error("step {step}: non-finite value in the predicted {what}")]
    NonFinite {
        /// The step (0 is the initial state).
        step: usize,
        /// `"mean"` or `"covariance"`.
        what: &'static str,
    },
    /// Any error raised while computing step `step` of a rollout (the step
    /// that produces `x_step`).
    #[error("step {step}: {source}")]
    AtStep {
        /// The step, counted from 1 (`x_1` is the first predicted state).
        step: usize,
        /// What went wrong.
        #[source]
        source: Box<UtError>,
    },
    /// An error from a policy or model closure that is not an [`AdError`]
    /// (a policy crate's own error, say), kept as its source.
    #[error("{context}: {source}")]
    External {
        /// Who raised it.
        context: &'static str,
        /// The original error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl UtError {
    /// Wraps a foreign error raised inside a policy or model closure.
    pub fn external(context: &'static str, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::External {
            context,
            source: Box::new(source),
        }
    }

    /// Tags the error with the rollout step it happened in (errors that
    /// already name a step are left as they are).
    pub fn at_step(self, step: usize) -> Self {
        match self {
            e @ (Self::AtStep { .. } | Self::NotPsd { .. } | Self::NonFinite { .. }) => e,
            e => Self::AtStep {
                step,
                source: Box::new(e),
            },
        }
    }

    /// The step named by the error, if any.
    pub fn step(&self) -> Option<usize> {
        match self {
            Self::AtStep { step, .. } | Self::NotPsd { step, .. } | Self::NonFinite { step, .. } => Some(*step),
            _ => None,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = UtError> = std::result::Result<T, E>;
