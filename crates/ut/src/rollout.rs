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

use crate::belief::{AtStep, Belief, Propagate};
use crate::error::{Result, UtError};
use crate::ops::symmetrize;
use crate::rewards::Reward;
use crate::spectrum::{Spectrum, check_belief, spectrum};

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
    /// The objective charges `action_cost * E[|u_t|^2]` for every action a
    /// step reports ([`Step::action`]): `J = sum_{t=1..T} E[r(x_t)] -
    /// action_cost sum_{t=0..T-1} E[|u_t|^2]`. Default 0 (no charge).
    pub action_cost: f64,
    /// A covariance that fails the check but whose smallest eigenvalue is
    /// at least `-repair_tolerance * largest` is repaired by the minimal
    /// shift `S + (-min + psd_tolerance * max) I` (in the propagator's
    /// checking coordinates, [`Propagate::check_scaling`]; the shift a
    /// constant, no gradient through it) and counted in
    /// [`TapeRollout::repairs`]. Default `None`: every failure is an error.
    pub repair_tolerance: Option<f64>,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            psd_tolerance: 1e-9,
            clear_every: 8,
            reward_variance: true,
            action_cost: 0.0,
            repair_tolerance: None,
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
        if !(self.action_cost >= 0.0 && self.action_cost.is_finite()) {
            return Err(UtError::InvalidConfig {
                name: "action_cost",
                reason: format!("must be finite and non-negative, got {}", self.action_cost),
            });
        }
        if let Some(r) = self.repair_tolerance
            && !(r >= 0.0 && r.is_finite())
        {
            return Err(UtError::InvalidConfig {
                name: "repair_tolerance",
                reason: format!("must be finite and non-negative, got {r}"),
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

    /// Checks the belief of step `t` (in `scaling`'s coordinates, with the
    /// minimal repair when `options` allow it, counted in `repairs`),
    /// records its values and returns it, repaired or as it was.
    fn check_and_record(
        &mut self,
        tape: &mut Tape,
        t: usize,
        b: Belief,
        scaling: Option<&[f64]>,
        options: &RolloutOptions,
        repairs: &mut usize,
    ) -> Result<Belief> {
        let (b, known) = checked(tape, t, b, scaling, options, repairs)?;
        let (m, s) = (tape.value(b.mean)?, tape.value(b.cov)?);
        // The check's own spectrum when it is that of `s`; otherwise (scaled
        // or repaired) that of `s` itself.
        let condition = known
            .map(|sp| sp.condition_number)
            .unwrap_or_else(|| spectrum(s).map_or(f64::NAN, |sp| sp.condition_number));
        self.means.push(m.to_owned());
        self.covs.push(s.to_owned());
        self.condition_numbers.push(condition);
        Ok(b)
    }

    /// Records the reward of the last recorded belief.
    fn record_reward(&mut self, tape: &Tape, mean: Var, variance: Option<Var>) -> Result<()> {
        self.reward_means.push(tape.scalar_value(mean)?);
        self.reward_variances
            .push(variance.map(|v| tape.scalar_value(v)).transpose()?.unwrap_or(f64::NAN));
        Ok(())
    }
}

/// `b` checked at step `t` (module docs): finite, and its covariance
/// (scaled by `scaling` when given) positive semi-definite to
/// [`RolloutOptions::psd_tolerance`]; within
/// [`RolloutOptions::repair_tolerance`] it comes back shifted by the
/// minimal repair and `repairs` counts it. The spectrum comes back too when
/// it is that of the returned covariance (unscaled and unrepaired).
fn checked(
    tape: &mut Tape,
    t: usize,
    b: Belief,
    scaling: Option<&[f64]>,
    options: &RolloutOptions,
    repairs: &mut usize,
) -> Result<(Belief, Option<Spectrum>)> {
    let tol = options.psd_tolerance;
    let (m, s) = (tape.value(b.mean)?, tape.value(b.cov)?);
    let result = match scaling {
        None => check_belief(t, m, s, tol),
        Some(c) => {
            let scaled = Mat::from_fn(s.nrows(), s.ncols(), |i, j| s[(i, j)] * c[i] * c[j]);
            check_belief(t, m, scaled.as_ref(), tol)
        }
    };
    match (result, options.repair_tolerance) {
        (Ok(sp), _) => Ok((b, scaling.is_none().then_some(sp))),
        (
            Err(UtError::NotPsd {
                min_eigenvalue: min,
                max_eigenvalue: max,
                ..
            }),
            Some(r),
        ) if min >= -r * max.abs() => {
            let shift = -min + tol * max;
            let d = s.nrows();
            let diag = Mat::from_fn(d, d, |i, j| {
                if i != j {
                    0.0
                } else {
                    scaling.map_or(shift, |c| shift / (c[i] * c[i]))
                }
            });
            let diag = tape.constant(diag);
            *repairs += 1;
            let cov = tape.add(b.cov, diag)?;
            Ok((Belief { mean: b.mean, cov }, None))
        }
        (Err(e), _) => Err(e),
    }
}

/// A rollout kept on the tape, ready for a reverse sweep.
#[derive(Debug, Clone)]
pub struct TapeRollout {
    /// The values.
    pub trajectory: Trajectory,
    /// The beliefs `x_0..x_T` on the tape (`x_0` symmetrised; repaired ones
    /// as repaired).
    pub beliefs: Vec<Belief>,
    /// `E[r(x_t)]` on the tape, `t = 0..T`.
    pub rewards: Vec<Var>,
    /// `J = sum_{t=1..T} E[r(x_t)]`, less the action charge of
    /// [`RolloutOptions::action_cost`] when set; `1 x 1` (0 when `T = 0`).
    pub total: Var,
    /// Covariances that needed the minimal repair of
    /// [`RolloutOptions::repair_tolerance`].
    pub repairs: usize,
}

/// The reward a rollout takes of each belief: `E[r(x)]` and, when wanted,
/// `var[r(x)]`, on the tape.
pub type RewardTerms = (Var, Option<Var>);

/// Rolls `init` forward `horizon` steps through `propagator`, keeping the
/// whole computation on `tape`; `tape.backward(result.total)` then gives the
/// gradient of `J` with respect to every parameter the propagator (or the
/// initial belief) holds. The reward of every belief is `reward`'s (its
/// variance when [`RolloutOptions::reward_variance`] is on).
pub fn rollout<P: Propagate + ?Sized>(
    tape: &mut Tape,
    propagator: &P,
    init: &Belief,
    horizon: usize,
    reward: &Reward,
    options: &RolloutOptions,
) -> std::result::Result<TapeRollout, P::Error> {
    let moments = |tape: &mut Tape, b: &Belief| -> std::result::Result<RewardTerms, P::Error> {
        Ok(reward_moments(tape, reward, b, options)?)
    };
    rollout_with(tape, propagator, init, horizon, moments, options)
}

/// [`rollout`] with the reward of each belief given by a closure: the one
/// rollout loop of the workspace (the planner of crate `pilco` runs every
/// propagator through it). Each step: propagate, check (and, when allowed,
/// repair) the successor, take its reward; the actions the steps report
/// are charged by [`RolloutOptions::action_cost`].
pub fn rollout_with<P, R>(
    tape: &mut Tape,
    propagator: &P,
    init: &Belief,
    horizon: usize,
    reward: R,
    options: &RolloutOptions,
) -> std::result::Result<TapeRollout, P::Error>
where
    P: Propagate + ?Sized,
    R: Fn(&mut Tape, &Belief) -> std::result::Result<RewardTerms, P::Error>,
{
    options.validate()?;
    init.dim(tape)?;
    let scaling = propagator.check_scaling();
    let mut traj = Trajectory::with_capacity(horizon + 1);
    let mut beliefs = Vec::with_capacity(horizon + 1);
    let mut rewards = Vec::with_capacity(horizon + 1);
    let mut energies = Vec::new();
    let mut repairs = 0;
    let b0 = Belief {
        mean: init.mean,
        cov: symmetrize(tape, init.cov)?,
    };
    let mut b = traj.check_and_record(tape, 0, b0, scaling, options, &mut repairs)?;
    let (r, v) = reward(tape, &b)?;
    traj.record_reward(tape, r, v)?;
    rewards.push(r);
    beliefs.push(b);
    for t in 1..=horizon {
        let step = propagator.step(tape, &b, t).map_err(|e| e.at_step(t))?;
        step.next.dim(tape).map_err(|e| P::Error::from(e).at_step(t))?;
        if options.action_cost > 0.0
            && let Some(a) = step.action
        {
            energies.push(expected_squared_norm(tape, &a)?);
        }
        b = traj.check_and_record(tape, t, step.next, scaling, options, &mut repairs)?;
        let (r, v) = reward(tape, &b).map_err(|e| e.at_step(t))?;
        traj.record_reward(tape, r, v)?;
        rewards.push(r);
        beliefs.push(b);
    }
    let total = objective_total(tape, &rewards[1..], &energies, options.action_cost)?;
    Ok(TapeRollout {
        trajectory: traj,
        beliefs,
        rewards,
        total,
        repairs,
    })
}

/// `sum rewards - action_cost sum energies` (`0` without rewards).
fn objective_total(tape: &mut Tape, rewards: &[Var], energies: &[Var], action_cost: f64) -> Result<Var> {
    let mut total = if rewards.is_empty() {
        tape.scalar(0.0)
    } else {
        let row = tape.hcat(rewards)?;
        tape.sum(row)?
    };
    if !energies.is_empty() {
        let row = tape.hcat(energies)?;
        let energy = tape.sum(row)?;
        let charged = tape.scale(energy, -action_cost)?;
        total = tape.add(total, charged)?;
    }
    Ok(total)
}

/// `E[|u|^2] = |m|^2 + tr S` for `u ~ N(m, S)`.
pub fn expected_squared_norm(tape: &mut Tape, action: &Belief) -> Result<Var> {
    let m2 = tape.dot(action.mean, action.mean)?;
    let tr = tape.trace(action.cov)?;
    Ok(tape.add(m2, tr)?)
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
) -> std::result::Result<Trajectory, P::Error>
where
    F: FnMut(&mut Tape) -> std::result::Result<P, P::Error>,
    P: Propagate,
{
    options.validate()?;
    let mut traj = Trajectory::with_capacity(horizon + 1);
    let mut repairs = 0;
    let mut s_sym = s0.to_owned();
    if s_sym.nrows() == s_sym.ncols() {
        ad_core::linalg::symmetrize_in_place(s_sym.as_mut());
    }
    tape.clear();
    let mut prop = build(tape)?;
    let b0 = Belief::constant(tape, m0, s_sym.as_ref())?;
    let mut b = traj.check_and_record(tape, 0, b0, prop.check_scaling(), options, &mut repairs)?;
    let (r, v) = reward_moments(tape, reward, &b, options)?;
    traj.record_reward(tape, r, v)?;
    for t in 1..=horizon {
        let step = prop.step(tape, &b, t).map_err(|e| e.at_step(t))?;
        step.next.dim(tape).map_err(|e| P::Error::from(e).at_step(t))?;
        b = traj.check_and_record(tape, t, step.next, prop.check_scaling(), options, &mut repairs)?;
        let (r, v) = reward_moments(tape, reward, &b, options).map_err(|e| e.at_step(t))?;
        traj.record_reward(tape, r, v)?;
        if t % options.clear_every == 0 && t < horizon {
            tape.clear();
            prop = build(tape).map_err(|e| e.at_step(t + 1))?;
            b = Belief::constant(tape, traj.means[t].as_ref(), traj.covs[t].as_ref())?;
        }
    }
    Ok(traj)
}

/// `reward`'s moments at `b`, the variance when
/// [`RolloutOptions::reward_variance`] is on.
fn reward_moments(tape: &mut Tape, reward: &Reward, b: &Belief, options: &RolloutOptions) -> Result<RewardTerms> {
    Ok(if options.reward_variance {
        let rm = reward.moments(tape, b)?;
        (rm.mean, Some(rm.variance))
    } else {
        (reward.expected(tape, b)?, None)
    })
}
