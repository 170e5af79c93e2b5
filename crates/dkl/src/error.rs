//! The crate's one error type.

use ad_core::AdError;
use gp::GpError;
use thiserror::Error;

/// Everything that can go wrong when building, training, querying, saving or
/// loading a deep-kernel model. Each message names the offending input.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DklError {
    /// An error of the autodiff tape or of the optimiser.
    #[error(transparent)]
    Ad(#[from] AdError),
    /// An error of the GP layer (kernel matrix, posterior, hyperparameters).
    #[error(transparent)]
    Gp(#[from] GpError),
    /// A training batch too small for batch normalisation.
    #[error(
        "a training batch of {size} sample(s): batch normalisation needs at least two \
         (use a batch size >= 2, more training data, or turn batch norm off)"
    )]
    BatchTooSmall {
        /// The number of samples in the batch.
        size: usize,
    },
    /// The network's output width does not match the kernel's input dimension.
    #[error(
        "architecture mismatch: the network outputs {network_output} features but the kernel \
         takes {kernel_input} inputs ({what})"
    )]
    ArchitectureMismatch {
        /// Width of the network's last layer.
        network_output: usize,
        /// Input dimension of the kernel (number of lengthscales).
        kernel_input: usize,
        /// Where the kernel's dimension comes from.
        what: &'static str,
    },
    /// A configuration value outside its allowed range.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The setting.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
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
    /// The training inputs or targets have no rows or no columns.
    #[error("{what} is empty: a deep-kernel GP needs at least one training point and input")]
    NoData {
        /// Which matrix.
        what: &'static str,
    },
    /// A prediction was asked at no test points.
    #[error("the test set is empty: predictions need at least one test point")]
    EmptyTestSet,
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
    /// Training produced a non-finite objective or gradient.
    #[error(
        "training diverged at epoch {epoch}, step {step}: the objective or its gradient is not \
         finite (try a smaller learning rate or a larger noise lower bound)"
    )]
    Diverged {
        /// Epoch (from 0).
        epoch: usize,
        /// Optimiser step within the epoch (from 0).
        step: usize,
    },
    /// An error that belongs to one output dimension of a multi-output model.
    #[error("output dimension {output}: {source}")]
    Output {
        /// Which output dimension.
        output: usize,
        /// What went wrong.
        source: Box<DklError>,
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

impl DklError {
    /// Tags an error with the output dimension it belongs to (a no-op for
    /// errors that already carry one).
    pub(crate) fn for_output(self, output: usize) -> Self {
        match self {
            DklError::Output { .. } => self,
            other => DklError::Output {
                output,
                source: Box::new(other),
            },
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = DklError> = std::result::Result<T, E>;
