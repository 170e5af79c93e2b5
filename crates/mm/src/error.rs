//! The one error type of `mm`.

use ad_core::AdError;
use ut::UtError;

/// Everything that can go wrong while a model is built or a Gaussian is
/// moment-matched through it.
///
/// Inside a rollout the step that failed is named by
/// [`MmError::AtStep`] (or, for the rollout's own checks, by the wrapped
/// [`UtError`]); the [`Propagate`](ut::Propagate) implementation keeps the
/// error in this type.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MmError {
    /// A tape operation failed (shape mismatch, a Cholesky that failed after
    /// the whole jitter ladder, a non-finite value...).
    #[error(transparent)]
    Ad(#[from] AdError),
    /// An error of the shared propagation layer (beliefs, rewards, rollouts).
    #[error(transparent)]
    Ut(#[from] UtError),
    /// An error of a policy (wrong parameter blocks...).
    #[error(transparent)]
    Policy(#[from] policies::PolicyError),
    /// An error of the `gp` crate while converting one of its models.
    #[error(transparent)]
    Gp(#[from] gp::GpError),
    /// An operand of the wrong shape.
    #[error("shape mismatch for {what}: expected {expected}, got {got:?}")]
    Shape {
        /// What was being checked.
        what: &'static str,
        /// The shape wanted, in words.
        expected: String,
        /// The shape received.
        got: (usize, usize),
    },
    /// A model or policy setting outside its allowed range (a non-positive
    /// lengthscale, a non-finite training input...), with the value.
    #[error("invalid {what}: {reason}")]
    Invalid {
        /// The quantity.
        what: &'static str,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// A policy or kernel that moment matching cannot handle in closed form
    /// (tanh squashing, an MLP policy, a Matérn kernel).
    #[error("moment matching does not support {what}")]
    Unsupported {
        /// What was asked for.
        what: String,
    },
    /// The training-data factorisation of output `output` failed.
    #[error("output {output}: Ky = K + sn2 I is not positive definite: {source}")]
    Factorisation {
        /// The output dimension `a`.
        output: usize,
        /// What the Cholesky reported (it names the largest jitter tried).
        #[source]
        source: AdError,
    },
    /// A covariance inside a propagation step that is not positive
    /// semi-definite (its smallest eigenvalue is below
    /// `-tolerance * max(1e-300, |largest|)`): the input of the named
    /// stage. Within a rollout the error comes wrapped in
    /// [`UtError::AtStep`], which names the step.
    #[error(
        "the {stage} covariance is not positive semi-definite (smallest eigenvalue \
         {min_eigenvalue:e}, largest {max_eigenvalue:e})"
    )]
    NotPsd {
        /// Which covariance: `"state"`, `"policy input"`, `"joint state-action"`...
        stage: &'static str,
        /// Smallest eigenvalue.
        min_eigenvalue: f64,
        /// Largest eigenvalue.
        max_eigenvalue: f64,
    },
    /// Any error raised while computing step `step` of a rollout (errors
    /// of the shared layer name their step inside [`MmError::Ut`]).
    #[error("step {step}: {source}")]
    AtStep {
        /// The step, counted from 1.
        step: usize,
        /// What went wrong.
        #[source]
        source: Box<MmError>,
    },
    /// A non-finite value in a covariance inside a propagation step.
    #[error("non-finite value in the {stage} covariance")]
    NonFinite {
        /// Which covariance.
        stage: &'static str,
    },
}

impl ut::AtStep for MmError {
    fn at_step(self, step: usize) -> Self {
        match self {
            MmError::Ut(e) => MmError::Ut(e.at_step(step)),
            e @ MmError::AtStep { .. } => e,
            e => MmError::AtStep {
                step,
                source: Box::new(e),
            },
        }
    }
}

impl MmError {
    /// Converts into the error type of the [`Propagate`](ut::Propagate)
    /// trait: tape and `ut` errors pass through unchanged, the others are
    /// kept as the source of [`UtError::External`].
    pub fn into_ut(self) -> UtError {
        match self {
            MmError::Ad(e) => UtError::Ad(e),
            MmError::Ut(e) => e,
            other => UtError::external("moment matching", other),
        }
    }

    /// The step named by the error, if any.
    pub fn step(&self) -> Option<usize> {
        match self {
            MmError::AtStep { step, .. } => Some(*step),
            MmError::Ut(e) => e.step(),
            _ => None,
        }
    }

    pub(crate) fn shape(what: &'static str, expected: impl Into<String>, got: (usize, usize)) -> Self {
        MmError::Shape {
            what,
            expected: expected.into(),
            got,
        }
    }

    pub(crate) fn invalid(what: &'static str, reason: impl Into<String>) -> Self {
        MmError::Invalid {
            what,
            reason: reason.into(),
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = MmError> = std::result::Result<T, E>;
