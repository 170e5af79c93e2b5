//! Moment matching of SE-kernel Gaussian processes and RBF policies at
//! uncertain inputs: the classic PILCO propagation (maths.md section 6), the
//! baseline of DKL-PILCO.
//!
//! # Tutorial
//!
//! A trained dynamics model becomes an [`SeGpModel`] (from raw matrices with
//! [`SeGpModel::new`], or from the `gp` crate's `MultiOutputGp` with
//! `SeGpModel::try_from`). On a tape, the model's constants
//! ([`SeGpModel::on_tape`]) and the policy's variables (`policies::Policy::vars`)
//! make an [`MmPropagator`], which implements [`ut::Propagate`]: the rollouts,
//! rewards and checks of crate `ut` work with it unchanged, and `pilco`
//! switches between it and the unscented transform by configuration.
//!
//! Every quantity is recorded on the `ad-core` tape with matrix operations,
//! so one reverse sweep gives the gradient of a whole rollout's predicted
//! return with respect to the policy parameters. The one fused node
//! ([`pair`](crate#layout): the `n x n` matrix `Q` of every output pair,
//! built and contracted at once, never stored) has its gradient derived in
//! its module docs and checked against finite differences.
//!
//! ```
//! use ad_core::Tape;
//! use mm::{MmConfig, MmPropagator, SeGpModel};
//! use policies::{AnyPolicy, Leaf, Policy, RbfOptions, RbfPolicy, Squash};
//! use ut::{Belief, ExponentialReward, Reward, RolloutOptions};
//!
//! // A GP model of state differences (D = 2) from inputs [x, u] (E = 3).
//! let x = faer::Mat::from_fn(12, 3, |i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
//! let y = faer::Mat::from_fn(12, 2, |i, a| 0.1 * (x[(i, a)] + x[(i, 2)]).sin());
//! let lengthscales = faer::mat![[1.0, 1.2, 0.9], [0.8, 1.0, 1.1]];
//! let model = SeGpModel::new(x.as_ref(), y.as_ref(), lengthscales.as_ref(), &[0.05, 0.05], &[1e-4, 1e-4])?;
//!
//! // An RBF policy with sine squashing (the moment-matching choice).
//! let centres = faer::mat![[0.0, 0.0], [0.5, -0.5], [-0.5, 0.5]];
//! let targets = faer::mat![[0.1], [-0.2], [0.3]];
//! let options = RbfOptions { squash: Squash::Sin, ..RbfOptions::default() };
//! let policy = AnyPolicy::Rbf(RbfPolicy::new(centres, targets, faer::mat![[1.0, 1.0]].as_ref(), vec![1.0], options)?);
//!
//! // Forward and backward through a T = 5 rollout.
//! let mut tape = Tape::new();
//! let vars = policy.current_vars(&mut tape, Leaf::Param)?;
//! let step = MmPropagator::build(&mut tape, &model, &policy, &vars, &MmConfig::default())?;
//! let x0 = Belief::constant(&mut tape, faer::mat![[0.1, -0.1]].as_ref(), faer::mat![[0.01, 0.0], [0.0, 0.01]].as_ref())?;
//! let reward = Reward::Exponential(ExponentialReward::with_widths(&[0.0, 0.0], &[1.0, 1.0])?);
//! let out = ut::rollout(&mut tape, &step, &x0, 5, &reward, &RolloutOptions::default())?;
//! tape.backward(out.total)?;
//! let mut grad = vec![0.0; policy.num_params()];
//! policy.grad_into(&tape, &vars, &mut grad)?;
//! assert!(grad.iter().all(|g| g.is_finite()));
//! assert_eq!(out.trajectory.means.len(), 6);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # Conventions (those of the PILCO peers, maths.md 6)
//!
//! - Means are `1 x k` rows, covariances `k x k`, exactly symmetric.
//! - Input-output covariances are returned premultiplied by the inverse
//!   input covariance ([`Moments::v`]: `V = Sigma^-1 cov(x, f)`); the
//!   covariance itself is `Sigma V`, and `Sigma` is never inverted.
//! - The GP's noise variance is not added to the predicted covariance
//!   (latent function); its variance term `tr(Ky^-1 Q)` is.
//! - The RBF policy: unit signal variance, `1e-6` added to its covariance
//!   ([`POLICY_COV_JITTER`]); sine squashing `a_max sin(u~)`, chained as
//!   `V_total = V_policy C`.
//! - Rollouts are `ut`'s ([`ut::rollout`], [`rollout_values`]), whose total is
//!   `J = sum_{t=1..T} E[r(x_t)]`; the GPflow peer's `sum_{t=0..T-1}` is
//!   [`ut::Trajectory::total_reward_gpflow`] (`J + E[r(x_0)] - E[r(x_T)]`).
//!
//! # Layout
//!
//! - `model`: [`SeGpModel`] (and why `Ky^-1` is formed once), [`SeGpTape`].
//! - `moments`: the SE moment-matching core and [`Moments`].
//! - `pair`: the fused `Q` contraction (one custom node per output pair).
//! - `exp`: the vectorised exponential of the `n x n` blocks.
//! - `gp_moments`, `rbf_moments`, `linear`, `squash`, `trig`: the moment
//!   functions ([`gp_moments()`], [`rbf_moments()`], [`linear_moments`],
//!   [`sin_squash`], [`trig_moments`]).
//! - `joint`: [`Joint`], the growing state-trig-action Gaussian.
//! - `policy`: [`MmPolicy`]; `step`: [`MmPropagator`], [`MmConfig`].
//! - `error`: [`MmError`].
//!
//! # Dependencies
//!
//! - `ad-core`: the tape, its Cholesky with the project's jitter policy, and
//!   `CustomOp` for the fused pair node.
//! - `faer`: dense products inside the fused node, and (re-exported by it)
//!   `pulp`'s runtime SIMD dispatch for the exponentials.
//! - `gp`: the conversion from its trained multi-output model.
//! - `policies`: the RBF and linear policies whose moments are matched.
//! - `serde`: the step configuration [`MmConfig`].
//! - `thiserror`: the [`MmError`] type.
//! - `ut`: the belief, the propagation trait, rewards, rollouts and the
//!   positive-semi-definiteness check this crate builds on.

mod error;
mod exp;
mod gp_moments;
mod joint;
mod linear;
mod model;
mod moments;
mod pair;
mod policy;
mod rbf_moments;
mod simd;
mod squash;
mod step;
mod trig;

pub use error::{MmError, Result};
pub use exp::exp_in_place;
pub use gp_moments::gp_moments;
pub use joint::{Joint, check_psd};
pub use linear::linear_moments;
pub use model::{SeGpModel, SeGpTape};
pub use moments::Moments;
pub use policy::{MmPolicy, PolicyKind};
pub use rbf_moments::{POLICY_COV_JITTER, rbf_moments};
pub use squash::{chain_v, sin_squash};
pub use step::{MmConfig, MmPropagator, MmStep};
pub use trig::trig_moments;

use ad_core::Tape;
use faer::MatRef;
use policies::{AnyPolicy, Leaf, Policy};
use ut::{Reward, RolloutOptions, Trajectory};

/// A forward-only moment-matching rollout of `T = horizon` steps from
/// `N(m0, s0)` with the tape's size bounded whatever `T` is: `ut`'s
/// [`ut::rollout_values`], rebuilding the model's constants and the policy's
/// (constant) variables every [`RolloutOptions::clear_every`] steps.
pub fn rollout_values(
    tape: &mut Tape,
    model: &SeGpModel,
    policy: &AnyPolicy,
    config: &MmConfig,
    m0: MatRef<'_, f64>,
    s0: MatRef<'_, f64>,
    horizon: usize,
    reward: &Reward,
    options: &RolloutOptions,
) -> Result<Trajectory> {
    let build = |t: &mut Tape| -> Result<MmPropagator> {
        let vars = policy.current_vars(t, Leaf::Constant)?;
        MmPropagator::build(t, model, policy, &vars, config)
    };
    ut::rollout_values(tape, build, m0, s0, horizon, reward, options)
}
