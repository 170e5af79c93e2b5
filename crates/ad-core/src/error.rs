//! The one error type of `ad-core`.

/// A matrix shape, `(rows, cols)`.
pub type Shape = (usize, usize);

/// Everything that can go wrong on the tape or in an optimiser.
///
/// Every variant names the operation that failed, so a message read far from
/// the call site still says where the problem is.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AdError {
    /// Two operands whose shapes do not fit the operation.
    #[error("shape mismatch in `{op}`: left is {left:?}, right is {right:?}")]
    ShapeMismatch {
        /// The operation.
        op: &'static str,
        /// Shape of the first operand.
        left: Shape,
        /// Shape of the second operand.
        right: Shape,
    },
    /// An operand whose shape is invalid on its own (e.g. a non-square matrix
    /// given to a Cholesky, a slice out of range).
    #[error("invalid shape in `{op}`: got {shape:?}, expected {expected}")]
    InvalidShape {
        /// The operation.
        op: &'static str,
        /// The shape received.
        shape: Shape,
        /// What was expected, in words.
        expected: String,
    },
    /// A Cholesky factorisation failed even after the whole jitter ladder.
    #[error(
        "`{op}`: matrix of size {size} is not positive definite: pivot {index} is {pivot:e} \
         (largest jitter tried: {max_jitter:e} added to the diagonal)"
    )]
    NotPositiveDefinite {
        /// The operation.
        op: &'static str,
        /// Size of the matrix.
        size: usize,
        /// Index of the first non-positive pivot without jitter.
        index: usize,
        /// Value of that pivot (the Schur complement entry), without jitter.
        pivot: f64,
        /// The largest absolute jitter added to the diagonal before giving up.
        max_jitter: f64,
    },
    /// A singular matrix given to a determinant gradient or a general solve.
    #[error("`{op}`: matrix is singular")]
    Singular {
        /// The operation.
        op: &'static str,
    },
    /// A NaN or infinite value where an operation checks for them.
    #[error("`{op}`: non-finite value in {what}")]
    NonFinite {
        /// The operation.
        op: &'static str,
        /// Which operand or quantity.
        what: &'static str,
    },
    /// `backward` was asked for the gradient of a non-scalar output.
    #[error("gradient asked of a non-scalar output of shape {shape:?}; seed it with `backward_with`")]
    NotScalar {
        /// Shape of the output.
        shape: Shape,
    },
    /// A [`Var`](crate::Var) from another tape, or from before a `clear`.
    #[error("variable {index} is stale or belongs to another tape (tape generation {tape}, variable generation {var})")]
    StaleVar {
        /// Index of the variable.
        index: usize,
        /// Current generation of the tape.
        tape: u32,
        /// Generation recorded in the variable.
        var: u32,
    },
    /// A parameter vector or gradient of the wrong length.
    #[error("`{what}`: expected length {expected}, got {got}")]
    LengthMismatch {
        /// What was being read or written.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length received.
        got: usize,
    },
    /// An optimiser setting outside its allowed range.
    #[error("invalid optimiser setting `{name}` = {value}: {reason}")]
    InvalidSetting {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// The objective returned a non-finite value or gradient at the start.
    #[error("optimiser `{optimiser}`: objective is non-finite at iteration {iteration}")]
    NonFiniteObjective {
        /// The optimiser.
        optimiser: &'static str,
        /// The iteration.
        iteration: usize,
    },
    /// The L-BFGS solver itself failed (its message is kept).
    #[error("L-BFGS failed: {0}")]
    Solver(String),
}

/// Result alias of this crate.
pub type Result<T, E = AdError> = std::result::Result<T, E>;
