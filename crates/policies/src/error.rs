//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong when building, evaluating, saving or loading
/// a policy. Each message names the offending input and its value.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PolicyError {
    /// A state (or a batch of states) with the wrong number of components.
    #[error("state has {got} components, the policy expects {expected}")]
    StateDim {
        /// The policy's state dimension `D`.
        expected: usize,
        /// What was passed in.
        got: usize,
    },
    /// An action buffer with the wrong number of components.
    #[error("action buffer has {got} components, the policy has {expected} controls")]
    ActionDim {
        /// The policy's control dimension `F`.
        expected: usize,
        /// What was passed in.
        got: usize,
    },
    /// A flat parameter vector (or gradient buffer) of the wrong length.
    #[error("{what} has length {got}, the policy has {expected} parameters")]
    ParamLength {
        /// Which vector.
        what: &'static str,
        /// The policy's number of parameters.
        expected: usize,
        /// What was passed in.
        got: usize,
    },
    /// The tape variables passed to a forward pass do not belong to this
    /// policy (wrong number or shape of parameter blocks).
    #[error("policy variables do not fit this policy: {reason}")]
    VarsMismatch {
        /// What does not fit.
        reason: String,
    },
    /// A NaN or infinite number where a finite one is needed.
    #[error("{what}[{index}] is {value}, not a finite number")]
    NonFinite {
        /// Which input (state, parameter vector, matrix in a file...).
        what: &'static str,
        /// Position of the first bad entry (row-major for matrices).
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A configuration or constructor value outside its allowed range.
    #[error("invalid policy setting `{key}` = {value}: {reason}")]
    InvalidConfig {
        /// The config key (e.g. `rbf.num_basis`, `action_max`).
        key: &'static str,
        /// The offending value, printed.
        value: String,
        /// What is allowed.
        reason: &'static str,
    },
    /// A matrix of the wrong shape given to a constructor or read from a file.
    #[error("`{what}` has shape {got:?}, expected {expected:?}")]
    Shape {
        /// Which matrix.
        what: &'static str,
        /// The shape required, `(rows, cols)`.
        expected: (usize, usize),
        /// The shape found.
        got: (usize, usize),
    },
    /// The initial-state distribution is unusable (covariance not symmetric
    /// positive semi-definite, wrong sizes).
    #[error("initial-state distribution: {reason}")]
    InitialState {
        /// What is wrong.
        reason: String,
    },
    /// A saved policy whose format tag is not this crate's.
    #[error("not a saved policy: format is {found:?}, expected {expected:?}")]
    Format {
        /// The tag this crate writes.
        expected: &'static str,
        /// The tag found in the file.
        found: String,
    },
    /// A saved policy written by an incompatible version of this crate.
    #[error("saved policy has format version {found}, this build reads version {supported}")]
    Version {
        /// The version found in the file.
        found: u32,
        /// The version this build reads and writes.
        supported: u32,
    },
    /// Malformed JSON, or JSON of the wrong structure.
    #[error("policy JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// Reading or writing a policy file failed.
    #[error("policy file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// An error from the autodiff tape (shapes, Cholesky failures, stale
    /// variables).
    #[error(transparent)]
    Ad(#[from] ad_core::AdError),
}

/// Result alias of this crate.
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;

/// The first non-finite entry of `data`, as a [`PolicyError::NonFinite`].
pub(crate) fn check_finite(what: &'static str, data: &[f64]) -> Result<()> {
    match data.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(PolicyError::NonFinite {
            what,
            index,
            value: data[index],
        }),
        None => Ok(()),
    }
}
