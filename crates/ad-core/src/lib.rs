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
//! # Custom operations
//!
//! A downstream crate records one node whose value and vector-Jacobian
//! product it computes itself (a kernel matrix, a likelihood, an expected
//! reward), without `ad-core` knowing about kernels or rewards. The node is
//! recorded by [`Tape::custom`] in three parts:
//!
//! - the **op**, a value implementing [`CustomOp`]: what the node is and how
//!   its gradient is computed. It is boxed on the tape: a zero-sized op
//!   (configuration that fits in its type, such as a kernel's profile)
//!   costs no allocation, an op with fields one small allocation per node;
//!   per-node data belongs in saved matrices.
//! - the **forward pass**, a closure given a [`CustomForward`]: it reads the
//!   inputs, takes its output and any intermediate matrices from the tape's
//!   shape-keyed pool ([`CustomForward::take`]), and *saves* the
//!   intermediates the backward pass needs ([`CustomForward::save`]). Saved
//!   matrices belong to the node.
//! - the **backward pass**, [`CustomOp::backward`], given a
//!   [`CustomBackward`] (inputs, output, the output's cotangent, one
//!   gradient accumulator per input, temporaries from the pool) and the
//!   node's saved matrices, in the order they were saved.
//!
//! [`Tape::clear`] returns the output, the saved matrices, the gradients and
//! the temporaries to the pool, so a loop that rebuilds the same computation
//! takes all of them out again on its next pass: with a zero-sized op and a
//! forward pass that takes its buffers from the context, a cleared tape
//! records and differentiates a custom node without allocating.
//!
//! ## Example: `y = c x`, with `c` saved on the node
//!
//! ```
//! use ad_core::{CustomBackward, CustomForward, CustomOp, Mat, Tape};
//!
//! struct Scale;
//!
//! impl CustomOp for Scale {
//!     fn name(&self) -> &'static str {
//!         "scale"
//!     }
//!
//!     fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
//!         let c = saved[0][(0, 0)];
//!         let g = ctx.grad_output();
//!         if let Some(mut gx) = ctx.grad(0) {
//!             for j in 0..g.ncols() {
//!                 for i in 0..g.nrows() {
//!                     gx[(i, j)] += c * g[(i, j)];
//!                 }
//!             }
//!         }
//!         Ok(())
//!     }
//! }
//!
//! fn scale(tape: &mut Tape, x: ad_core::Var, c: f64) -> ad_core::Result<ad_core::Var> {
//!     tape.custom(Scale, [x], |f: &mut CustomForward<'_>| {
//!         let xv = f.input(0);
//!         let mut y = f.take(xv.nrows(), xv.ncols());
//!         for j in 0..xv.ncols() {
//!             for i in 0..xv.nrows() {
//!                 y[(i, j)] = c * xv[(i, j)];
//!             }
//!         }
//!         f.save_scalars(&[c]);
//!         Ok(y)
//!     })
//! }
//!
//! let mut tape = Tape::new();
//! let x = tape.param(faer::mat![[1.0, 2.0]]);
//! let y = scale(&mut tape, x, 3.0)?;
//! let s = tape.sum(y)?;
//! tape.backward(s)?;
//! assert_eq!(tape.grad(x).unwrap()[(0, 1)], 3.0);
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
//! - [`CustomOp`]: fused operations defined downstream, with their saved
//!   matrices and buffers from the tape's pool ([`Tape::custom`]).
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

pub use custom::{CustomBackward, CustomForward, CustomInputs, CustomOp};
pub use error::{AdError, Result, Shape};
pub use linalg::JitterPolicy;
pub use ops::{Side, TriSolveSpec, Triangle};
pub use tape::{Tape, Var};

/// The matrix type of every value on the tape.
pub use faer::Mat;
