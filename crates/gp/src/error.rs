//! The crate's one error type.

use ad_core::AdError;
use thiserror::Error;

/// Everything that can go wrong when building, training, querying, saving or
/// loading a Gaussian process. Each message names the offending input.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum GpError {
    /// An error of the autodiff tape or of an optimiser.
    #[error(transparent)]
    Ad(#[from] AdError),
    /// The training inputs or targets have no rows.
    #[error("{what} has no rows: a Gaussian process needs at least one training point")]
    NoData {
        /// Which matrix ("training inputs", "training targets").
        what: &'static str,
    },
    /// The inputs have no columns.
    #[error("{what} has no columns: inputs need at least one dimension")]
    NoInputDimensions {
        /// Which matrix.
        what: &'static str,
    },
    /// A prediction was asked at no test points.
    #[error("the test set is empty: predictions need at least one test point")]
    EmptyTestSet,
    /// Two things whose sizes must agree do not.
    #[error("{what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was being compared, in words.
        what: &'static str,
        /// The size required.
        expected: usize,
        /// The size received.
        got: usize,
    },
    /// A NaN or infinite entry in data.
    #[error("{what} has a non-finite value {value} at row {row}, column {col}")]
    NonFiniteData {
        /// Which matrix.
        what: &'static str,
        /// Row of the first bad entry.
        row: usize,
        /// Column of the first bad entry.
        col: usize,
        /// The entry.
        value: f64,
    },
    /// The kernel matrix of one output could not be factorised, even after
    /// the whole jitter ladder of maths.md section 2.
    #[error(
        "output dimension {output}: the kernel matrix (n = {size}) is not positive definite \
         even with jitter {max_jitter:e} added to its diagonal (the largest tried); \
         try a larger noise lower bound or check for NaN hyperparameters ({source})"
    )]
    NotPositiveDefinite {
        /// Which output dimension (0 for a single-output GP).
        output: usize,
        /// Size of the matrix.
        size: usize,
        /// The largest absolute jitter tried.
        max_jitter: f64,
        /// The underlying factorisation error.
        source: AdError,
    },
    /// A hyperparameter outside its allowed range (non-positive, below its
    /// lower bound, non-finite).
    #[error("hyperparameter `{name}` = {value}: {reason}")]
    InvalidHyperparameter {
        /// The hyperparameter (e.g. `lengthscales[2]`).
        name: String,
        /// Its value.
        value: f64,
        /// What is allowed.
        reason: String,
    },
    /// A configuration value outside its allowed range.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The setting.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// Training failed for one output dimension of a multi-output model.
    #[error("output dimension {output}: {source}")]
    Output {
        /// Which output dimension.
        output: usize,
        /// What went wrong.
        source: Box<GpError>,
    },
    /// A saved model of another format version.
    #[error("model file has format version {found}, this library reads version {supported} only")]
    UnsupportedVersion {
        /// Version in the file.
        found: u32,
        /// The version this library writes and reads.
        supported: u32,
    },
    /// A saved model that parses but is not a valid model.
    #[error("invalid model file: {reason}")]
    InvalidFile {
        /// Why, in words (which field, what was expected).
        reason: String,
    },
    /// The JSON of a saved model does not parse.
    #[error("model file is not valid JSON for this format: {0}")]
    Json(#[from] serde_json::Error),
    /// Reading or writing a model file failed.
    #[error("cannot access model file `{path}`: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
}

impl GpError {
    /// Tags an error with the output dimension it belongs to (a no-op for
    /// errors that already carry one).
    pub(crate) fn for_output(self, output: usize) -> Self {
        match self {
            GpError::NotPositiveDefinite { .. } | GpError::Output { .. } => self,
            other => GpError::Output {
                output,
                source: Box::new(other),
            },
        }
    }

    /// Rewrites a factorisation failure of the tape as the typed
    /// [`GpError::NotPositiveDefinite`] of `output`.
    pub(crate) fn from_ad(e: AdError, output: usize) -> Self {
        match e {
            AdError::NotPositiveDefinite { size, max_jitter, .. } => GpError::NotPositiveDefinite {
                output,
                size,
                max_jitter,
                source: e,
            },
            other => GpError::Ad(other),
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = GpError> = std::result::Result<T, E>;
