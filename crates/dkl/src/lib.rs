//! Deep kernel learning: an MLP with batch norm in front of a `gp` kernel,
//! trained jointly by the marginal likelihood (maths.md section 3; thesis
//! sections 2-2-6, 3-2 and 4-5). The dynamics model of DKL-PILCO.
//!
//! # Tutorial
//!
//! The deep kernel is `k(p, q) = k_base(Phi(p), Phi(q))` ([`DeepKernel`]):
//! any `gp` kernel over the features of a network [`Mlp`]. The default
//! network is that of thesis Table 3-1: hidden layers `[32, 64, 16]`, each
//! `Linear -> BatchNorm -> ReLU`, then `Linear(16, E)` with `E = D + F` the
//! input width ([`NetworkConfig`]). [`BatchNorm`] normalises by batch
//! statistics in train mode and by running averages (momentum 0.1, eps
//! 1e-5) in eval mode, where `Phi` is a fixed differentiable map.
//! With [`NetworkConfig::skip_input`] the input is appended to the
//! network's output, `Phi(x) = [f(x), x]`: the SE kernel over `Phi` is then
//! the product of a kernel on the learned features and an ARD kernel on the
//! inputs, so correlations still fade with distance in the input space and
//! the marginal likelihood can switch the features off (feature
//! lengthscales grown large) where they do not help; the plain SE-GP is
//! that limit.
//!
//! [`DklGp`] models one output, [`MultiDkl`] one per state dimension (one
//! network per output as in the thesis, or one shared network). `fit`
//! trains by thesis Algorithm 5 ([`train`]): Adam on mini-batches of the
//! negative log marginal likelihood (batch 64, learning rate 1e-3; or full
//! batch at 1e-2), network weights, batch-norm parameters and kernel
//! hyperparameters jointly, with seeded shuffling, optional weight decay,
//! an optional validation split (its loss recorded every epoch) and
//! optional early stopping; then the model's posterior is recomputed on all
//! the data in eval mode. [`DklTrainer`] runs the same steps one at a time.
//!
//! Predictions go through `gp`'s [`Predictive`](gp::Predictive) trait,
//! exactly as for a plain GP, so propagation code treats both alike: off
//! the tape (means and variances at many points) and on it (nodes whose
//! gradient reaches the test inputs, with `Phi(X)`, the Cholesky factor and
//! `beta` held as constants).
//!
//! ```
//! use dkl::{DklConfig, MultiDkl};
//! use gp::{Predictive, VarianceKind};
//! use rand::{RngExt, SeedableRng};
//!
//! // 60 noisy transitions of a toy system, inputs [x1, x2, u], two outputs.
//! let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(3);
//! let x: faer::Mat<f64> = faer::Mat::from_fn(60, 3, |_, _| rng.random_range(-1.0..1.0));
//! let y = faer::Mat::from_fn(60, 2, |i, a| {
//!     let f = if a == 0 { x[(i, 1)] } else { (2.0 * x[(i, 0)]).sin() + 0.5 * x[(i, 2)] };
//!     f + 0.01 * rng.random_range(-1.0..1.0)
//! });
//!
//! let mut config = DklConfig::default(); // thesis network and Algorithm 5
//! config.training.full_batch = true; // learning rate 1e-2
//! config.training.epochs = 200;
//! let mut model = MultiDkl::new(config, x.as_ref(), y.as_ref())?;
//! let reports = model.fit()?;
//! assert!(reports.iter().all(|r| r.log_marginal_likelihood.is_finite()));
//!
//! // Off the tape: means and latent variances, m x 2, data units.
//! let test = faer::mat![[0.2, -0.4, 0.1], [-0.5, 0.3, 0.0]];
//! let p = model.predict(test.as_ref(), VarianceKind::Latent)?;
//! assert!((p.mean[(0, 0)] + 0.4).abs() < 0.15);
//!
//! // On the tape: the gradient of the predictions reaches the test inputs.
//! let mut tape = ad_core::Tape::new();
//! let xv = tape.param(test.clone());
//! let tp = model.predict_on_tape(&mut tape, xv, VarianceKind::Latent)?;
//! let total = tape.sum(tp.mean)?;
//! tape.backward(total)?;
//! assert!(tape.grad(xv).is_some());
//! # Ok::<(), dkl::DklError>(())
//! ```
//!
//! # Conventions
//!
//! - Data are row-major "one sample a row": inputs `n x E`, targets `n x D`.
//! - Inputs and targets are standardised by default ([`Standardize`]);
//!   means and variances at the API are in data units, lengthscales in
//!   feature units (they measure distances between network outputs).
//! - Variances are latent or noisy as asked ([`gp::VarianceKind`]).
//! - Every factorisation follows the project's jitter ladder
//!   ([`ad_core::JitterPolicy`]).
//! - Training batches need two samples with batch norm
//!   ([`DklError::BatchTooSmall`]); a network whose output width is not the
//!   kernel's input dimension is [`DklError::ArchitectureMismatch`].
//!
//! # Layout
//!
//! - [`linear`](Linear), [`batchnorm`](BatchNorm), [`mlp`](Mlp): the
//!   network on the tape (whole-batch nodes) and off it.
//! - [`kernel`](DeepKernel): the deep kernel and the mini-batch marginal
//!   likelihood.
//! - `model` ([`DklGp`]), `multi` ([`MultiDkl`]): the models.
//! - [`train`]: Algorithm 5; [`io`]: JSON files; `config`, `error`.
//!
//! # Dependencies
//!
//! - `ad-core`: the tape every forward and backward pass runs on, Adam.
//! - `gp`: the base kernels, the fused marginal-likelihood node, the
//!   posterior and its tape prediction, hyperparameter transforms, priors,
//!   standardisation and the `Predictive` trait.
//! - `faer`: the dense products of the off-tape network.
//! - `rand`, `rand_xoshiro`: seeded weight initialisation, validation split
//!   and shuffling with a portable generator.
//! - `rayon`: training the independent networks of a [`MultiDkl`] in
//!   parallel.
//! - `serde`, `serde_json` (with `float_roundtrip`): configs and model files
//!   that reload bit for bit.
//! - `thiserror`: the [`DklError`] enum.
//! - `ad-core` feature `testing`, `proptest` (dev): gradient checks against
//!   finite differences; `envs` (dev): the mountain-car learning test.
//!   The benchmarks against the data size, beside `gp`'s, are the
//!   workspace's `models` benchmark (`cargo bench -p benches --bench models`).

mod batchnorm;
mod config;
mod data;
mod error;
pub mod io;
mod kernel;
mod linear;
mod mlp;
mod model;
mod multi;
pub mod train;

pub use batchnorm::{BatchNorm, BatchStats};
pub use config::{Activation, DklConfig, EarlyStopping, Init, NetworkConfig, Standardize, TrainConfig};
pub use error::{DklError, Result};
pub use io::FORMAT_VERSION;
pub use kernel::DeepKernel;
pub use linear::Linear;
pub use mlp::{EvalNetwork, HiddenLayer, Mlp};
pub use model::DklGp;
pub use multi::MultiDkl;
pub use train::{DklTrainer, EpochRecord, StopCause, TrainReport};
