//! One module per family of operations: the forward kernel, its
//! vector-Jacobian product (`vjp*`), and the `Tape` methods that record it.

pub(crate) mod cholesky;
pub(crate) mod diagonal;
pub(crate) mod elementwise;
pub(crate) mod logdet;
pub(crate) mod matmul;
pub(crate) mod reduce;
pub(crate) mod scalar;
pub(crate) mod shape;
pub(crate) mod solve;
pub(crate) mod sqdist;
pub(crate) mod triangular;
pub(crate) mod unary;

pub use triangular::{Side, TriSolveSpec, Triangle};
