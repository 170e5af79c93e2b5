//! `T`-step rollouts over any [`Propagate`]: the predicted trajectory, the
//! expected reward of every state and the condition number of every
//! covariance.
//!
//! # The total-reward convention
//!
//! One convention, maths.md section 7 (and PILCO-MATLAB):
//!
//! ```text
//! J = sum_{t=1..T} E[r(x_t)]
//! ```
//!
//! the initial state is excluded (the policy cannot change it) and the last
//! predicted state included. The per-step values are reported for every
//! `t = 0..T` ([`Trajectory::reward_means`] has `T + 1` entries), so other
//! conventions are one subtraction away:
//!
//! - GPflow PILCO (`testdata/pilco_gpflow/mm_rollout.json`):
//!   `sum_{t=0..T-1}` = `J + E[r(x_0)] - E[r(x_T)]`
//!   ([`Trajectory::total_reward_gpflow`]); compare with the peer step by
//!   step through `reward_means[t]`, which is its `step_reward_means[t]`.
//! - The thesis (3-30): `sum_{t=0..T}` = `J + E[r(x_0)]`
//!   ([`Trajectory::total_reward_thesis`]).
//!
//! # Memory
//!
//! [`rollout`] keeps every step on the tape so one reverse sweep from
//! [`TapeRollout::total`] gives the gradient through all `T` steps.
//! [`rollout_values`] takes no gradient: it clears the tape every
//! [`RolloutOptions::clear_every`] steps, rebuilds the propagator's leaves
//! with its `build` closure and carries the belief on as constants, so the
//! tape stays the size of a few steps whatever `T` is (the returned
//! trajectory itself is `O(T D^2)`).
//!
//! # Checks
//!
//! Every predicted belief is checked off the tape: finite, and its
//! covariance positive semi-definite to [`RolloutOptions::psd_tolerance`]
//! (eigenvalues, which also give the condition number). A failure is an
//! error naming the step ([`UtError::NotPsd`], [`UtError::NonFinite`],
//! [`UtError::AtStep`]), never a NaN carried on.

use ad_core::{Mat, Tape, Var};
use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::belief::{Belief, Propagate};
use crate::error::{Result, UtError};
use crate::ops::symmetrize;
use crate::rewards::Reward;
use crate::spectrum::check_belief;

/// Settings of a rollout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RolloutOptions {
    /// Relative tolerance of the positive-semi-definiteness check: the
    /// smallest eigenvalue must be at least `-psd_tolerance * largest`.
    /// Default `1e-9`.
    pub psd_tolerance: f64,
    /// [`rollout_values`] clears the tape after this many steps (at least
    /// 1). Default 8: the propagator's constants are rebuilt once per 8
    /// steps and the tape holds at most 8 steps.
    pub clear_every: usize,
    /// Also compute `var[r(x_t)]` (default `true`); otherwise
    /// [`Trajectory::reward_variances`] holds NaN.
    pub reward_variance: bool,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            psd_tolerance: 1e-9,
            clear_every: 8,
            reward_variance: true,
        }
    }
}

impl RolloutOptions {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if !(self.psd_tolerance >= 0.0 && self.psd_tolerance.is_finite()) {
            return Err(UtError::InvalidConfig {
                name: "psd_tolerance",
                reason: format!("must be finite and non-negative, got {}", self.psd_tolerance),
            });
        }
        if self.clear_every == 0 {
            return Err(UtError::InvalidConfig {
                name: "clear_every",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// The values of a predicted trajectory, indexed by `t = 0..T` (`x_0` is the
/// initial state).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// `m_t`, each `1 x D`.
    pub means: Vec<Mat<f64>>,
    /// `S_t`, each `D x D` and symmetric.
    pub covs: Vec<Mat<f64>>,
    /// `E[r(x_t)]`.
    pub reward_means: Vec<f64>,
    /// `var[r(x_t)]` (NaN when not asked for).
    pub reward_variances: Vec<f64>,
    /// The 2-norm condition number of `S_t` (largest over smallest
    /// eigenvalue).
    pub condition_numbers: Vec<f64>,
}

impl Trajectory {
    fn with_capacity(n: usize) -> Self {
        Self {
            means: Vec::with_capacity(n),
            covs: Vec::with_capacity(n),
            reward_means: Vec::with_capacity(n),
            reward_variances: Vec::with_capacity(n),
            condition_numbers: Vec::with_capacity(n),
        }
    }

    /// The horizon `T`.
    pub fn horizon(&self) -> usize {
        self.means.len().saturating_sub(1)
    }

    /// `J = sum_{t=1..T} E[r(x_t)]`, this crate's convention (module docs).
    pub fn total_reward(&self) -> f64 {
        self.reward_means.iter().skip(1).sum()
    }

    /// `sum_{t=0..T-1} E[r(x_t)]`, the GPflow PILCO convention.
    pub fn total_reward_gpflow(&self) -> f64 {
        let t = self.horizon();
        self.reward_means.iter().take(t).sum()
    }

    /// `sum_{t=0..T} E[r(x_t)]`, the thesis's (3-30).
    pub fn total_reward_thesis(&self) -> f64 {
        self.reward_means.iter().sum()
    }

    /// Records the belief of step `t` (checked) and its reward.
    fn record(&mut self, tape: &mut Tape, t: usize, b: &Belief, reward: &Reward, opts: &RolloutOptions) -> Result<Var> {
        let (m, s) = (tape.value(b.mean)?, tape.value(b.cov)?);
        let spec = check_belief(t, m, s, opts.psd_tolerance)?;
        self.means.push(m.to_owned());
        self.covs.push(s.to_owned());
        self.condition_numbers.push(spec.condition_number);
        let (mean, var) = if opts.reward_variance {
            let rm = reward.moments(tape, b)?;
            (rm.mean, Some(rm.variance))
        } else {
            (reward.expected(tape, b)?, None)
        };
        self.reward_means.push(tape.scalar_value(mean)?);
        self.reward_variances
            .push(var.map(|v| tape.scalar_value(v)).transpose()?.unwrap_or(f64::NAN));
        Ok(mean)
    }
}

/// A rollout kept on the tape, ready for a reverse sweep.
#[derive(Debug, Clone)]
pub struct TapeRollout {
    /// The values.
    pub trajectory: Trajectory,
    /// The beliefs `x_0..x_T` on the tape (`x_0` symmetrised).
    pub beliefs: Vec<Belief>,
    /// `E[r(x_t)]` on the tape, `t = 0..T`.
    pub rewards: Vec<Var>,
    /// `J = sum_{t=1..T} E[r(x_t)]`, `1 x 1` (0 when `T = 0`).
    pub total: Var,
}

/// Rolls `init` forward `horizon` steps through `propagator`, keeping the
/// whole computation on `tape`; `tape.backward(result.total)` then gives the
/// gradient of `J` with respect to every parameter the propagator (or the
/// initial belief) holds.
pub fn rollout<P: Propagate + ?Sized>(
    tape: &mut Tape,
    propagator: &P,
    init: &Belief,
    horizon: usize,
    reward: &Reward,
    options: &RolloutOptions,
) -> Result<TapeRollout> {
    options.validate()?;
    init.dim(tape)?;
    let mut traj = Trajectory::with_capacity(horizon + 1);
    let mut beliefs = Vec::with_capacity(horizon + 1);
    let mut rewards = Vec::with_capacity(horizon + 1);
    let mut b = Belief {
        mean: init.mean,
        cov: symmetrize(tape, init.cov)?,
    };
    rewards.push(traj.record(tape, 0, &b, reward, options)?);
    beliefs.push(b);
    for t in 1..=horizon {
        b = step_at(tape, propagator, &b, t)?;
        let r = traj.record(tape, t, &b, reward, options).map_err(|e| e.at_step(t))?;
        rewards.push(r);
        beliefs.push(b);
    }
    let total = if horizon == 0 {
        tape.scalar(0.0)
    } else {
        let row = tape.hcat(&rewards[1..])?;
        tape.sum(row)?
    };
    Ok(TapeRollout {
        trajectory: traj,
        beliefs,
        rewards,
        total,
    })
}

fn step_at<P: Propagate + ?Sized>(tape: &mut Tape, p: &P, b: &Belief, t: usize) -> Result<Belief> {
    let next = p.propagate(tape, b).map_err(|e| e.at_step(t))?;
    next.dim(tape).map_err(|e| e.at_step(t))?;
    Ok(next)
}

/// Rolls `N(m0, s0)` forward `horizon` steps without gradients and with the
/// tape's size bounded (module docs): `build` puts the propagator's leaves
/// (policy parameters and model data, as constants) on a freshly cleared
/// tape and returns it; it is called once per
/// [`RolloutOptions::clear_every`] steps. `s0` is symmetrised.
pub fn rollout_values<F, P>(
    tape: &mut Tape,
    mut build: F,
    m0: MatRef<'_, f64>,
    s0: MatRef<'_, f64>,
    horizon: usize,
    reward: &Reward,
    options: &RolloutOptions,
) -> Result<Trajectory>
where
    F: FnMut(&mut Tape) -> Result<P>,
    P: Propagate,
{
    options.validate()?;
    let mut traj = Trajectory::with_capacity(horizon + 1);
    let mut s_sym = s0.to_owned();
    if s_sym.nrows() == s_sym.ncols() {
        ad_core::linalg::symmetrize_in_place(s_sym.as_mut());
    }
    tape.clear();
    let mut prop = build(tape)?;
    let mut b = Belief::constant(tape, m0, s_sym.as_ref())?;
    traj.record(tape, 0, &b, reward, options)?;
    for t in 1..=horizon {
        b = step_at(tape, &prop, &b, t)?;
        traj.record(tape, t, &b, reward, options).map_err(|e| e.at_step(t))?;
        if t % options.clear_every == 0 && t < horizon {
            tape.clear();
            prop = build(tape).map_err(|e| e.at_step(t + 1))?;
            b = Belief::constant(tape, traj.means[t].as_ref(), traj.covs[t].as_ref())?;
        }
    }
    Ok(traj)
}
