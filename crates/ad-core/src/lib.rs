//! Reverse-mode automatic differentiation over dense `f64` matrices.
//!
//! Everything in DKL-PILCO is differentiated through linear algebra: the GP
//! marginal likelihood through a Cholesky factor, the policy objective
//! through `T` steps of uncertainty propagation. This crate is that engine.
//!
//! # The model
//!
//! A [`Tape`] is a Wengert list: an append-only arena of nodes whose values
//! are `faer::Mat<f64>` (a scalar is `1 x 1`). Each call such as
//! [`Tape::matmul`] computes its value at once and appends **one node per
//! matrix operation**. Leaves are either parameters ([`Tape::param`], which
//! take gradients) or constants ([`Tape::constant`], which do not). A
//! reverse sweep from a scalar ([`Tape::backward`]) fills the gradient of
//! every node that depends on a parameter; [`Tape::grad`] reads it.
//! [`Tape::clear`] empties the tape but keeps its buffers, so the next pass
//! of an optimisation loop reuses them instead of allocating.
//!
//! Every operation returns `Result`: shape mismatches, matrices that are not
//! positive definite (after the jitter ladder of [`JitterPolicy`]), and
//! non-finite inputs to the linear-algebra ops are [`AdError`]s, never panics.
//!
//! # Example: the gradient of a GP log marginal likelihood
//!
//! ```
//! use ad_core::Tape;
//! use faer::mat;
//!
//! let x = mat![[0.0], [0.5], [1.3]];
//! let y = mat![[0.1], [0.4], [-0.2]];
//! let mut tape = Tape::new();
//! let xv = tape.constant(x);
//! let yv = tape.constant(y);
//! let inv_l2 = tape.param(mat![[1.0 / 0.7f64.powi(2)]]); // 1 / lengthscale^2
//! let d2 = tape.sqdist(xv, xv, Some(inv_l2))?;
//! let half = tape.scale(d2, -0.5)?;
//! let k = tape.exp(half)?;
//! let noise = tape.scalar(0.01);
//! let ky = tape.add_diag(k, noise)?;
//! let l = tape.cholesky(ky)?;
//! let alpha = tape.chol_solve(l, yv)?;
//! let quad = tape.dot(yv, alpha)?;
//! let logdet = tape.logdet_chol(l)?;
//! let twice_nlml = tape.add(quad, logdet)?; // 2 nlml, up to a constant
//! tape.backward(twice_nlml)?;
//! let g = tape.grad(inv_l2).expect("a parameter gets a gradient");
//! assert!(g[(0, 0)].is_finite());
//! # Ok::<(), ad_core::AdError>(())
//! ```
//!
//! # Layout
//!
//! - [`tape`](Tape): the arena, leaves, and the reverse sweep (one
//!   exhaustive `match` over the operations).
//! - `ops/`: one file per family of operations, each with its forward
//!   kernel and vector-Jacobian product: elementwise with broadcasting,
//!   elementwise functions, matrix products, reductions, slicing and
//!   concatenation, the fused ARD squared distance, Cholesky, triangular and
//!   SPD solves, and log-determinants. Domain nodes (kernels, likelihoods,
//!   rewards) are [`CustomOp`]s of the crates that own them.
//! - [`linalg`]: the project's single Cholesky jitter policy and shared dense
//!   kernels, usable off the tape.
//! - [`optim`]: Adam and L-BFGS over flat parameter vectors.
//! - [`CustomOp`]: the escape hatch for fused operations defined downstream.
//! - [`matrix_io`]: serde form of a matrix for files.
//! - `testing` (feature `testing`): the gradient-check helper all crates use.
//!
//! # Dependencies
//!
//! - `faer`: dense matrices, Cholesky, triangular solves and products.
//! - `thiserror`: the [`AdError`] type.
//! - `serde`: saved optimiser settings and the [`matrix_io`] file form.
//! - `argmin`, `argmin-math`: the L-BFGS solver and its More-Thuente
//!   strong-Wolfe line search, rather than writing our own.
//! - `rand`, `rand_xoshiro` (feature `testing` only): seeded random test
//!   matrices.

mod custom;
mod dense;
mod error;
pub mod linalg;
pub mod matrix_io;
mod ops;
pub mod optim;
mod pool;
mod tape;
#[cfg(feature = "testing")]
pub mod testing;
pub mod vexp;

pub use custom::CustomOp;
pub use error::{AdError, Result, Shape};
pub use linalg::JitterPolicy;
pub use ops::{Side, TriSolveSpec, Triangle};
pub use tape::{Tape, Var};

/// The matrix type of every value on the tape.
pub use faer::Mat;
