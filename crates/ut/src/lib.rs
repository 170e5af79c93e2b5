//! The unscented transform (maths.md section 4), the one-step belief propagation
//! of DKL-PILCO (maths.md section 4.1), expected rewards (maths.md section 7) and
//! `T`-step rollouts, all on the `ad-core` tape.
//!
//! # Architecture
//!
//! `ut` is the propagation core of the workspace. It owns:
//!
//! 1. **Sigma points** ([`UtParams`], [`SigmaPoints`]): scaled sigma points
//!    and weights, with separate parameter sets for the policy stage and the
//!    model stage ([`StepConfig::policy_ut`], [`StepConfig::model_ut`],
//!    default `alpha = 1, beta = 0, kappa = 0`). The points are the rows of
//!    one matrix variable, so one transform adds a fixed handful of nodes
//!    whatever the dimension. The model stage can draw a denser
//!    Gauss-Hermite product rule instead ([`PointSet`],
//!    [`StepConfig::model_points`]; `q^N` points, exact for polynomials of
//!    degree `2q - 1` in each coordinate), for closed loops whose policy
//!    changes steeply across the belief, or random symmetric points the
//!    caller draws afresh at every evaluation ([`PointSet::RandomSymmetric`],
//!    [`PointDraw`], [`symmetric_nodes`]: a whitened antithetic sample of
//!    `N(0, I)`, the Gaussian's mean and covariance exact at every draw),
//!    so that a policy optimiser cannot fit the policy to where fixed
//!    points lie.
//! 2. **The transform** ([`unscented_transform`]): `N(mu, P)` through any
//!    function on the tape, given as a closure over the sigma-point matrix,
//!    returning the mean, the (symmetric) covariance and the
//!    cross-covariance `cov(z, y)`; differentiable with respect to `mu`, `P`
//!    and the closure's parameters.
//! 3. **The belief and the propagation interface** ([`Belief`],
//!    [`Propagate`]): a Gaussian of tape variables, and "belief in, belief
//!    out" one step. Both this crate's [`UtPropagator`] and the
//!    moment-matching propagator of crate `mm` implement it, so `pilco`
//!    switches between them by configuration, and [`rollout`](fn@rollout) and the
//!    rewards work with either.
//! 4. **The DKL-PILCO step** ([`ut_step`], [`UtPropagator`],
//!    [`StepConfig`]): two-stage and corrected (the default, with the model
//!    variance `diag(sum Wm v)` on), the single-stage variant, and the
//!    thesis's uncorrected Algorithm 3 only behind the explicit
//!    [`Scheme::ThesisAlgorithm3`] switch for the reproduction study. The
//!    policy is a closure from sigma rows of states to rows of actions (it
//!    does its own `tanh` squashing, [`tanh_squash`]); the model a closure
//!    returning per-point predictive means and variances. `ut` knows nothing
//!    of GPs or policies. [`model_stage`] is the second half alone, for a
//!    joint belief over state and action formed elsewhere (`pilco` forms
//!    it from the policy's exact moments, crate `mm`).
//! 5. **Rewards** ([`Reward`], [`ExponentialReward`], [`LinearReward`]):
//!    expected exponential reward and its variance (one fused node each,
//!    value and gradient together), a linear reward, and weighted sums with
//!    exact cross-covariances.
//! 6. **Rollouts** ([`rollout`](fn@rollout), [`rollout_values`], [`Trajectory`]): `T`
//!    steps over any [`Propagate`], with per-step means, covariances,
//!    expected rewards and their variances, and the condition number of each
//!    `S_t`. The total is `J = sum_{t=1..T} E[r(x_t)]` (maths.md 7; the
//!    [`rollout`](mod@rollout) module docs relate it to the GPflow and thesis
//!    conventions). Every covariance is symmetrised every step and checked
//!    positive semi-definite; a failure is a [`UtError`] naming the step.
//!    Without gradients the rollout runs with a tape of bounded size.
//!
//! # What the `mm` crate builds on
//!
//! `mm` implements [`Propagate`] for its PILCO step (returning an exactly
//! symmetric covariance, e.g. through [`sym_sum`]) and reuses [`Belief`],
//! the rewards, [`rollout`](fn@rollout), [`rollout_values`] and [`UtError`] (wrapping
//! its own errors with [`UtError::external`] if it has any beyond
//! [`ad_core::AdError`]).
//!
//! # Example: the gradient of a predicted return
//!
//! ```
//! use ad_core::Tape;
//! use ut::{rollout, Belief, ExponentialReward, Prediction, Reward, RolloutOptions, StepConfig, UtPropagator};
//!
//! let mut tape = Tape::new();
//! // A linear policy u = tanh(x K) with a trainable gain K (D = 2, F = 1).
//! let gain = tape.param(faer::mat![[-0.8], [-0.4]]);
//! let a_max = tape.constant(faer::mat![[1.0]]);
//! let policy = move |t: &mut Tape, x| {
//!     let raw = t.matmul(x, gain)?;
//!     ut::tanh_squash(t, raw, a_max)
//! };
//! // A "learned" model: Delta = [x, u] B, with a small predictive variance.
//! let b = tape.constant(faer::mat![[0.0, -0.05], [0.1, 0.0], [0.0, 0.1]]);
//! let model = move |t: &mut Tape, xu, _want_variance: bool| {
//!     let mean = t.matmul(xu, b)?;
//!     let zero = t.scale(mean, 0.0)?;
//!     let variance = Some(t.shift(zero, 1e-4)?);
//!     Ok(Prediction { mean, variance })
//! };
//! let step = UtPropagator::new(StepConfig::default(), policy, model);
//! let reward = Reward::Exponential(ExponentialReward::with_widths(&[0.0, 0.0], &[0.5, 1.0])?);
//! let x0 = Belief::constant(&mut tape, faer::mat![[1.0, 0.0]].as_ref(), faer::mat![[0.01, 0.0], [0.0, 0.01]].as_ref())?;
//! let out = rollout(&mut tape, &step, &x0, 10, &reward, &RolloutOptions::default())?;
//! tape.backward(out.total)?;
//! let dj_dk = tape.grad(gain).expect("the gain takes a gradient");
//! assert!(dj_dk[(0, 0)].is_finite());
//! assert_eq!(out.trajectory.reward_means.len(), 11); // t = 0..=10
//! # Ok::<(), ut::UtError>(())
//! ```
//!
//! # Layout
//!
//! - `sigma`: [`UtParams`], [`SigmaWeights`], [`SigmaPoints`].
//! - `ops`: the fused tape ops (sigma points, weighted mean, covariance,
//!   cross-covariance, symmetrised sum), one node each, gradients in the
//!   module docs.
//! - `transform`: [`unscented_transform`].
//! - `belief`: [`Belief`], [`Propagate`].
//! - `step`: [`ut_step`], [`UtPropagator`], [`StepConfig`], [`Scheme`].
//! - `rewards`: [`Reward`] and the fused Gaussian-exponential expectation.
//! - [`spectrum`](mod@spectrum): the off-tape PSD check and condition number.
//! - [`rollout`](mod@rollout): [`rollout`](fn@rollout), [`rollout_values`].
//! - `error`: [`UtError`].
//!
//! # Dependencies
//!
//! - `ad-core`: the tape, its Cholesky with the project's jitter policy, and
//!   `CustomOp` for the fused nodes.
//! - `faer`: dense kernels inside the fused ops and the symmetric
//!   eigensolver for condition numbers.
//! - `serde`: the configuration structs ([`StepConfig`], [`UtParams`],
//!   [`RolloutOptions`], [`RewardConfig`]).
//! - `thiserror`: the [`UtError`] type.

mod belief;
mod error;
mod ops;
mod rewards;
pub mod rollout;
mod sigma;
pub mod spectrum;
mod step;
mod symmetric;
mod transform;

pub use belief::{AtStep, Belief, Propagate, PropagateFn, Step};
pub use error::{Result, UtError};
pub use ops::{sym_sum, symmetrize};
pub use rewards::{ExponentialReward, LinearReward, Reward, RewardConfig, RewardMoments, WeightedRewardConfig};
pub use rollout::{
    RewardTerms, RolloutOptions, TapeRollout, Trajectory, expected_squared_norm, rollout, rollout_values, rollout_with,
};
pub use sigma::{
    MAX_GAUSS_HERMITE_POINTS, MAX_RANDOM_PAIRS, PointDraw, PointSet, ROTATION_TOLERANCE, SigmaPoints, SigmaWeights,
    UtParams, gauss_hermite_nodes,
};
pub use step::{
    ModelFn, ModelMoments, PolicyFn, Prediction, Scheme, StepConfig, StepDetail, UtPropagator, model_moments,
    model_stage, tanh_squash, ut_step, ut_step_turned,
};
pub use symmetric::symmetric_nodes;
pub use transform::{Transformed, unscented_transform};
