//! Controllers `u = pi(x)` on the `ad-core` tape, with a fast evaluation
//! path for running on the real system.
//!
//! Policy search differentiates the predicted cost through the policy, so
//! every policy here is evaluated on an [`ad_core::Tape`] for a batch of
//! states (the sigma points of the unscented transform are the rows of one
//! `n x D` matrix; the actions come back as one `n x F` matrix). On the real
//! system the same policy runs off the tape through [`Policy::act`], which
//! performs the same floating-point operations and so agrees with the tape
//! to the last bit.
//!
//! - [`RbfPolicy`]: PILCO's RBF network, a deterministic GP mean (maths.md 6.1),
//!   with the pseudo-target parameterisation of the PILCO peers and
//!   [`RbfPolicy::tape_parts`] for moment matching.
//! - [`LinearPolicy`]: `u = squash(W x + b)`.
//! - [`MlpPolicy`]: a multilayer perceptron with tanh or ReLU hidden layers.
//! - [`Squash`]: `a_max tanh(u~ / a_max)` (thesis 3-21, for the UT),
//!   `a_max sin(u~)` (maths.md 6.2, for moment matching), or none.
//! - [`PolicyConfig`] picks and configures one from a config file and builds
//!   an [`AnyPolicy`] with a seeded initialisation; [`AnyPolicy::save`] and
//!   [`AnyPolicy::load`] keep a trained one.
//!
//! Each policy has a flat parameter vector (see [`Policy`]): read it with
//! [`Policy::params`], write it with [`Policy::set_params`], put it on the
//! tape with [`Policy::vars`], and read the gradient back with
//! [`Policy::grad_into`].
//!
//! # Example
//!
//! ```
//! use ad_core::{Mat, Tape};
//! use policies::{Leaf, Policy, PolicyConfig, PolicyError, StateDistribution};
//!
//! # fn main() -> Result<(), PolicyError> {
//! // An RBF policy for a 2-dimensional state and one control in [-2, 2],
//! // centres drawn from the initial-state distribution N(m0, S0).
//! let config: PolicyConfig = serde_json::from_str(r#"{"kind": "rbf", "num_basis": 10}"#)?;
//! let initial = StateDistribution::diagonal(vec![0.0, 0.0], &[0.1, 0.1])?;
//! let policy = config.build(&[2.0], &initial, 42)?;
//!
//! // On the tape: a batch of three states, and d sum(u) / d theta.
//! let mut tape = Tape::new();
//! let vars = policy.current_vars(&mut tape, Leaf::Param)?;
//! let x = tape.constant(Mat::from_fn(3, 2, |i, j| 0.1 * (i + j) as f64));
//! let u = policy.forward(&mut tape, &vars, x)?;
//! let total = tape.sum(u)?;
//! tape.backward(total)?;
//! let mut grad = vec![0.0; policy.num_params()];
//! policy.grad_into(&tape, &vars, &mut grad)?;
//!
//! // Off the tape, one state at a time: the same numbers.
//! let mut action = [0.0];
//! policy.act(&[0.1, 0.2], &mut action)?;
//! assert!((action[0] - tape.value(u)?[(1, 0)]).abs() <= 1e-14);
//! assert!(action[0].abs() <= 2.0);
//!
//! // Bad input is an error, not a panic.
//! assert!(matches!(
//!     policy.act(&[f64::NAN, 0.0], &mut action),
//!     Err(PolicyError::NonFinite { .. })
//! ));
//! # Ok(())
//! # }
//! ```
//!
//! # Layout
//!
//! One job per module: `policy` (the trait and parameter plumbing),
//! `squash`, `rbf`, `linear`, `mlp`, `dense` (the fused affine node shared by
//! the linear and MLP policies), `init` (initial-state distribution and
//! seeded draws), `config`, `any` (the enum), `io` (files), `error`.
//!
//! # Dependencies
//!
//! - `ad-core`: the tape the policies are evaluated and differentiated on,
//!   its custom-op escape hatch (the fused affine node) and `MatrixData` for
//!   files.
//! - `faer`: the matrices of the parameters and the products in the affine
//!   node's backward pass.
//! - `rand`: uniform draws (`RngExt::random`, `random_range`) for the seeded
//!   initialisation.
//! - `rand_xoshiro`: `Xoshiro256PlusPlus`, the portable seeded generator.
//! - `serde`: policy configs and saved policies.
//! - `serde_json`: the saved-policy files (with `float_roundtrip`, so a
//!   loaded policy equals the saved one bit for bit).
//! - `thiserror`: the [`PolicyError`] enum.

mod any;
mod config;
mod dense;
mod error;
mod init;
mod io;
mod linear;
mod mlp;
mod policy;
mod rbf;
mod squash;

pub use any::AnyPolicy;
pub use config::{LinearConfig, MlpConfig, PolicyConfig, RbfConfig};
pub use error::{PolicyError, Result};
pub use init::{StateDistribution, policy_rng, standard_normal};
pub use io::{FORMAT, FORMAT_VERSION};
pub use linear::LinearPolicy;
pub use mlp::{Activation, Layer, MlpPolicy};
pub use policy::{Leaf, Policy, PolicyVars};
pub use rbf::{
    DEFAULT_TARGET_NOISE, GPFLOW_TARGET_NOISE, LENGTHSCALE_MIN, RbfOptions, RbfPolicy, RbfTapeParts, RbfWeights,
    lengthscale_from_param, lengthscale_to_param,
};
pub use squash::Squash;
