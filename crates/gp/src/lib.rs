//! Exact Gaussian-process regression with SE-ARD and Matérn kernels, trained
//! by maximising the marginal likelihood (maths.md section 2): the dynamics
//! model of classic PILCO and the last layer of the deep kernel.
//!
//! # Tutorial
//!
//! A model is data plus a [`GpConfig`] (kernel, hyperparameter transform and
//! bounds, priors, what is fixed, standardisation, optimiser). [`ExactGp`]
//! models one output; [`MultiOutputGp`] one independent GP per output on
//! shared inputs, as PILCO models the state differences, trained in
//! parallel. [`fit`](ExactGp::fit) maximises the marginal likelihood (or the
//! posterior density with priors) with L-BFGS or Adam and seeded random
//! restarts, and returns a [`TrainReport`]. Predictions go through the
//! [`Predictive`] trait, off the tape (plain matrices) and on it (nodes
//! whose gradient reaches the test inputs, for uncertainty propagation).
//!
//! ```
//! use gp::{GpConfig, MultiOutputGp, Predictive, VarianceKind};
//! use rand::{RngExt, SeedableRng};
//!
//! // Noisy samples of two functions of two inputs.
//! let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
//! let x = faer::Mat::from_fn(40, 2, |_, _| rng.random_range(-2.0..2.0f64));
//! let y = faer::Mat::from_fn(40, 2, |i, a| {
//!     let f = if a == 0 { x[(i, 0)].sin() } else { x[(i, 0)] * x[(i, 1)] };
//!     f + 0.05 * rng.random_range(-1.0..1.0)
//! });
//!
//! let mut config = GpConfig::default(); // SE-ARD, softplus, L-BFGS
//! config.training.restarts = 2;
//! let mut model = MultiOutputGp::new(config, x.as_ref(), y.as_ref())?;
//! let reports = model.fit()?;
//! assert!(reports.iter().all(|r| r.objective.is_finite()));
//!
//! // Off the tape: means and latent variances, m x 2.
//! let test = faer::mat![[0.5, -1.0], [1.0, 1.0]];
//! let p = model.predict(test.as_ref(), VarianceKind::Latent)?;
//! assert!((p.mean[(0, 0)] - 0.5f64.sin()).abs() < 0.1);
//!
//! // On the tape: the gradient of a predicted mean reaches the test inputs.
//! let mut tape = ad_core::Tape::new();
//! let xv = tape.param(test.clone());
//! let tp = model.predict_on_tape(&mut tape, xv, VarianceKind::Latent)?;
//! let total = tape.sum(tp.mean)?;
//! tape.backward(total)?;
//! assert!(tape.grad(xv).is_some());
//! # Ok::<(), gp::GpError>(())
//! ```
//!
//! # Conventions
//!
//! - Kernels `k(p, q) = sf2 r(sum_k (p_k - q_k)^2 / l_k^2)` with ARD
//!   lengthscales `l`, signal variance `sf2`; noise variance `sn2`;
//!   `Ky = K + sn2 I` ([`kernel`]).
//! - Hyperparameters are positive through a transform with lower bounds,
//!   softplus by default ([`transform`]); priors are Gamma densities on the
//!   natural values ([`prior`]).
//! - Every Cholesky factorisation follows the project's jitter ladder
//!   ([`ad_core::JitterPolicy`]: `1e-8 .. 1e-4` times the mean diagonal);
//!   a factorisation that still fails is [`GpError::NotPositiveDefinite`],
//!   naming the output dimension and the largest jitter tried.
//! - Variances are latent (`f`) or noisy (`y = f + eps`) as the caller asks
//!   ([`VarianceKind`]); the full latent covariance of a batch comes from
//!   `predict_covariance`.
//! - Data and hyperparameters are in data units at the API; optional
//!   standardisation ([`Standardization`]) is applied and undone inside.
//!
//! # Layout
//!
//! - [`kernel`]: the [`Kernel`] trait, the SE and Matérn profiles, the
//!   tape node `k(A, B)`.
//! - `nlml`: the fused negative log marginal likelihood node
//!   ([`MarginalLikelihood`]), the training objective.
//! - `posterior`: the cached factor and `beta`, predictions on and off the
//!   tape ([`Posterior`]).
//! - `exact`, `multi`: the models; `train`: optimisers and restarts; `io`:
//!   JSON files; `config`, `hyper`, `data`, [`prior`], [`transform`]: the
//!   pieces of a configuration.
//!
//! # Dependencies
//!
//! - `ad-core`: the tape the kernels, the marginal likelihood and the
//!   predictions are differentiated on, the jitter policy, L-BFGS and Adam.
//! - `faer`: dense Cholesky, triangular inverse, solves and products.
//! - `rand`, `rand_xoshiro`: the seeded random restarts (a portable
//!   generator, so a seed gives the same starts everywhere).
//! - `rayon`: training the outputs of a [`MultiOutputGp`] in parallel, and
//!   optionally the two halves of the marginal likelihood's inverse.
//! - `serde`: configs (`deny_unknown_fields`) and model files.
//! - `serde_json` (with `float_roundtrip`): model files that reload bit for bit.
//! - `thiserror`: the [`GpError`] enum.
//! - `ad-core` feature `testing` (dev): gradient checks against finite
//!   differences; `proptest` (dev): property tests of the posterior. The
//!   benchmarks (the objective and predictions against the data size, with
//!   `dkl`'s) are the workspace's `models` benchmark
//!   (`cargo bench -p benches --bench models`).

mod chol;
mod config;
mod data;
mod error;
mod exact;
mod hyper;
mod inverse;
mod io;
pub mod kernel;
mod multi;
mod nlml;
mod posterior;
mod predict;
pub mod prior;
mod train;
pub mod transform;
mod util;

pub use config::GpConfig;
pub use data::{Standardization, StandardizeConfig};
pub use error::{GpError, Result};
pub use exact::ExactGp;
pub use hyper::{FixedHyperparameters, Hyperparameters, InitialHyperparameters, LowerBounds};
pub use io::FORMAT_VERSION;
pub use kernel::{Kernel, KernelKind, KernelVars};
pub use multi::MultiOutputGp;
pub use nlml::{GpVars, MarginalLikelihood, neg_log_marginal_likelihood};
pub use posterior::Posterior;
pub use predict::{Prediction, Predictive, TapePrediction, VarianceKind};
pub use prior::{GammaPrior, HyperPriors, Prior};
pub use train::{OptimizerConfig, StartReport, TrainProgress, TrainReport, TrainingConfig};
pub use transform::PositiveTransform;
pub use util::derive_seed;
