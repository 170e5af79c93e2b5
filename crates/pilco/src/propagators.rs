//! The planner's propagators: one [`ut::Propagate`] implementation for each
//! way the configuration can carry a belief one step, all run by the one
//! rollout loop [`ut::rollout_with`] (which checks, repairs and charges).
//!
//! - [`SigmaPointStep`]: the unscented transform through the policy and the
//!   model (crate `ut`'s step, in observation coordinates, with the feature
//!   map on the tape inside the policy and model closures).
//! - [`ExactPolicyStep`]: the policy's exact moments (crate `mm`, in the
//!   scaled state where the features are exactly `mm`'s), then the UT model
//!   stage on the joint `(x, u)` ([`ut::model_stage`]); optionally with the
//!   policy reading a noisy state.
//! - [`FeatureSpaceStep`]: the exact policy moments, then the UT model stage
//!   on the Gaussian over the model's own inputs `[z, u]`, with `cov(x,
//!   Delta)` formed by the joint's linear regression as moment matching
//!   forms it.
//! - [`MomentMatchingStep`]: PILCO's moment matching (crate `mm`) in the
//!   scaled state `x' = c x`, the belief mapped back to `x` after each step.
//!
//! [`PlanReward`] gives the expected reward of a belief in observation
//! coordinates, on the state or on the features.

use std::cell::Cell;

use ad_core::{Mat, Tape, Var};
use envs::derive_seed;
use policies::{AnyPolicy, Policy, PolicyVars};
use ut::{Belief, Propagate, Reward, RewardTerms, Step, UtError};

use crate::config::RewardFeatures;
use crate::features::Features;
use crate::model::DynamicsModel;
use crate::planner::ObjectiveError;

type Result<T> = std::result::Result<T, ObjectiveError>;

/// The expected reward of a belief over the state `x` (observation
/// coordinates): on the state itself, or on the features, whose Gaussian is
/// formed by their exact moments (maths.md 6.3) or by the unscented
/// transform.
pub(crate) struct PlanReward<'a> {
    reward: &'a Reward,
    features: &'a Features,
    on_features: Option<RewardFeatures>,
}

impl<'a> PlanReward<'a> {
    /// The reward on the features when its dimension is theirs (and they
    /// differ from the state), by `mode`; otherwise on the state.
    pub(crate) fn new(reward: &'a Reward, features: &'a Features, mode: RewardFeatures) -> Self {
        let on = features.dim() != features.state_dim() && crate::config::reward_dim(reward) == Some(features.dim());
        Self {
            reward,
            features,
            on_features: on.then_some(mode),
        }
    }

    /// `E[r]` at `b` (no variance).
    pub(crate) fn moments(&self, tape: &mut Tape, b: &Belief) -> Result<RewardTerms> {
        let r = match self.on_features {
            None => self.reward.expected(tape, b)?,
            Some(RewardFeatures::Exact {}) => {
                let scaled = rescaled(tape, b, &self.features.state_scaling())?;
                let (joint, idx) = feature_joint(tape, self.features, &scaled)?;
                let (m, s) = joint.marginal(tape, &idx)?;
                self.reward.expected(tape, &Belief::new(tape, m, s)?)?
            }
            Some(RewardFeatures::Unscented(params)) => {
                let f = self.features;
                let tr = ut::unscented_transform(tape, b.mean, b.cov, &params, |t, pts| Ok(f.on_tape(t, pts)?))?;
                self.reward.expected(tape, &Belief::new(tape, tr.mean, tr.cov)?)?
            }
        };
        Ok((r, None))
    }
}

/// Where a step's model-stage points come from: unturned (`None`), turned
/// by a rotation, or drawn (a random set), per evaluation and step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PointDraws {
    /// The planner's base seed.
    pub seed: u64,
    /// The evaluation's draw (`None`: the unturned points; a random set
    /// takes draw 0).
    pub draw: Option<u64>,
    /// The model stage's point set.
    pub points: ut::PointSet,
    /// The dimension of the Gaussian the points are drawn for.
    pub dim: usize,
}

impl PointDraws {
    /// Step `t`'s draw.
    fn at(&self, t: usize) -> Option<DrawnPoints> {
        let k = if self.points.is_random() {
            Some(self.draw.unwrap_or(0))
        } else {
            self.draw
        }?;
        let seed = derive_seed(derive_seed(self.seed, k), t as u64);
        Some(match self.points {
            ut::PointSet::RandomSymmetric { pairs } => {
                DrawnPoints::Gaussian(crate::rotation::standard_normal_draws(seed, pairs, self.dim))
            }
            _ => DrawnPoints::Rotation(crate::rotation::random_rotation(seed, self.dim)),
        })
    }
}

/// One prediction step's random draw for the model stage's points.
enum DrawnPoints {
    /// A rotation of a fixed point set.
    Rotation(Mat<f64>),
    /// The draws of `N(0, I)` of a random set.
    Gaussian(Mat<f64>),
}

impl DrawnPoints {
    /// The draw as the model stage takes it.
    fn as_draw(&self) -> ut::PointDraw<'_> {
        match self {
            DrawnPoints::Rotation(r) => ut::PointDraw::Rotation(r.as_ref()),
            DrawnPoints::Gaussian(z) => ut::PointDraw::Gaussian(z.as_ref()),
        }
    }
}

/// The model on the tape for inputs `[x, u]` in observation coordinates:
/// the features of `x` formed on the tape before the model.
fn model_on_state(
    features: &Features,
    model: &DynamicsModel,
    tape: &mut Tape,
    xu: Var,
    want_variance: bool,
) -> ut::Result<ut::Prediction> {
    let input = if features.is_identity() {
        xu
    } else {
        let d = features.state_dim();
        let (_, c) = tape.shape(xu)?;
        let x = tape.cols(xu, 0, d)?;
        let u = tape.cols(xu, d, c - d)?;
        let z = features.on_tape(tape, x)?;
        tape.hcat(&[z, u])?
    };
    model.predict_on_tape(tape, input, want_variance)
}

/// The unscented transform through the policy and the model
/// ([`ut::ut_step_turned`]).
pub(crate) struct SigmaPointStep<'a> {
    pub step: ut::StepConfig,
    pub features: &'a Features,
    pub model: &'a DynamicsModel,
    pub policy: &'a AnyPolicy,
    pub vars: &'a PolicyVars,
    pub draws: PointDraws,
}

impl Propagate for SigmaPointStep<'_> {
    type Error = ObjectiveError;

    fn step(&self, tape: &mut Tape, b: &Belief, t: usize) -> Result<Step> {
        let (features, policy, vars) = (self.features, self.policy, self.vars);
        let policy_fn = |t: &mut Tape, x: Var| -> ut::Result<Var> {
            let z = features.on_tape(t, x)?;
            policy.forward(t, vars, z).map_err(|e| UtError::external("policy", e))
        };
        let model_fn = |t: &mut Tape, xu: Var, v: bool| model_on_state(features, self.model, t, xu, v);
        let r = self.draws.at(t);
        let detail = ut::ut_step_turned(
            tape,
            b,
            &self.step,
            &policy_fn,
            &model_fn,
            r.as_ref().map(DrawnPoints::as_draw),
        )?;
        Ok(detail.into_step())
    }
}

/// The policy's exact moments, then the UT model stage on the joint `(x,
/// u)`; with `reading_noise` the policy reads `y = x + e`.
pub(crate) struct ExactPolicyStep<'a> {
    pub step: ut::StepConfig,
    pub features: &'a Features,
    pub model: &'a DynamicsModel,
    pub policy: mm::MmPolicy,
    /// The tape constant `R = diag(planning.reading_noise.variances)`, or
    /// `None` when the policy reads the state itself.
    pub reading_noise: Option<Var>,
    /// Report the action for the objective's charge, and on which reading:
    /// `None` (no charge), `Some(false)` (the action taken on the reading),
    /// `Some(true)` (the policy's moments at the state itself).
    pub charge_on_state: Option<bool>,
    pub draws: PointDraws,
}

impl Propagate for ExactPolicyStep<'_> {
    type Error = ObjectiveError;

    fn step(&self, tape: &mut Tape, b: &Belief, t: usize) -> Result<Step> {
        let joint = exact_policy_joint(tape, self.features, &self.policy, b, self.reading_noise)?;
        let model_fn = |t: &mut Tape, xu: Var, v: bool| model_on_state(self.features, self.model, t, xu, v);
        let r = self.draws.at(t);
        let next = ut::model_stage(
            tape,
            b,
            &joint,
            &self.step,
            &model_fn,
            r.as_ref().map(DrawnPoints::as_draw),
        )?
        .next;
        let action = match self.charge_on_state {
            None => None,
            Some(on_state) => {
                // Without a reading noise `joint` already is the state's.
                let charged = if on_state && self.reading_noise.is_some() {
                    exact_policy_joint(tape, self.features, &self.policy, b, None)?
                } else {
                    joint
                };
                let d = self.features.state_dim();
                let (_, e) = tape.shape(charged.mean)?;
                Some(Belief {
                    mean: tape.cols(charged.mean, d, e - d)?,
                    cov: tape.block(charged.cov, d, d, e - d, e - d)?,
                })
            }
        };
        Ok(Step { next, action })
    }
}

/// The exact policy stage, then the UT model stage in the model's own input
/// space.
pub(crate) struct FeatureSpaceStep<'a> {
    pub step: ut::StepConfig,
    /// `propagation.model_stage.repair_tolerance`.
    pub repair_tolerance: f64,
    /// `planning.rollout.psd_tolerance`.
    pub psd_tolerance: f64,
    pub features: &'a Features,
    pub model: &'a DynamicsModel,
    pub policy: mm::MmPolicy,
    /// Repairs of the Gaussian over the model inputs.
    pub repairs: &'a Cell<usize>,
    pub draws: PointDraws,
}

impl Propagate for FeatureSpaceStep<'_> {
    type Error = ObjectiveError;

    /// Sigma points of the Gaussian over `[z, u]` (PILCO's Gaussian over
    /// the features) straight into the model; `cov(x, Delta)` by the
    /// joint's linear regression `cov(x', [z, u]) S_zu^-1 cov([z, u],
    /// Delta)`, as moment matching forms it.
    fn step(&self, tape: &mut Tape, b: &Belief, t: usize) -> Result<Step> {
        let c = self.features.state_scaling();
        let d = c.len();
        let fdim = self.policy.action_dim();
        let (joint, model_idx) = exact_policy_features(tape, self.features, &self.policy, b)?;
        let (mz, sz) = joint.marginal(tape, &model_idx)?;
        let sz = self.repaired_model_input_cov(tape, sz)?;
        let model = |t: &mut Tape, x: Var, want_variance: bool| self.model.predict_on_tape(t, x, want_variance);
        let r = self.draws.at(t);
        let delta = ut::model_moments(
            tape,
            &Belief { mean: mz, cov: sz },
            d,
            &self.step,
            &model,
            r.as_ref().map(DrawnPoints::as_draw),
        )?;
        let v = tape.spd_solve(sz, delta.cross)?;
        // cov(x', Delta), then rows divided by c for cov(x, Delta).
        let cross = joint.cross(tape, 0..d, &model_idx, v)?;
        let inv = tape.constant(Mat::from_fn(d, d, |i, _| 1.0 / c[i]));
        let cross = tape.mul(cross, inv)?;
        let mean = tape.add(b.mean, delta.mean)?;
        let cov = ut::sym_sum(tape, &[(b.cov, 1.0), (delta.cov, 1.0), (cross, 2.0)])?;
        let before_u = joint.dim() - fdim;
        let (m_u, s_u) = joint.marginal(tape, &(before_u..before_u + fdim).collect::<Vec<_>>())?;
        Ok(Step {
            next: Belief { mean, cov },
            action: Some(Belief { mean: m_u, cov: s_u }),
        })
    }
}

impl FeatureSpaceStep<'_> {
    /// `S_zu` itself, or with the documented minimal repair of
    /// [`crate::FeatureModelStage::repair_tolerance`] when rounding made it
    /// slightly indefinite (counted).
    fn repaired_model_input_cov(&self, tape: &mut Tape, sz: Var) -> Result<Var> {
        let tol = self.psd_tolerance;
        let s = ut::spectrum::spectrum(tape.value(sz)?).map_err(|_| ObjectiveError::IndefiniteModelInputs {
            min: f64::NAN,
            max: f64::NAN,
        })?;
        let scale = s.max.abs().max(1e-300);
        if s.min >= tol * scale {
            return Ok(sz);
        }
        if s.min < -self.repair_tolerance * scale {
            return Err(ObjectiveError::IndefiniteModelInputs { min: s.min, max: s.max });
        }
        let shift = tape.constant(Mat::from_fn(1, 1, |_, _| -s.min + tol * scale));
        self.repairs.set(self.repairs.get() + 1);
        Ok(tape.add_diag(sz, shift)?)
    }
}

/// PILCO's moment matching in the scaled state `x' = c x`: the belief is
/// scaled on the way in and mapped back on the way out, and the rollout
/// checks it in the scaled units, where the coordinates are of one
/// magnitude (the relative test would otherwise compare the rounding of a
/// `1e-6` velocity variance with a `1e-3` position one).
pub(crate) struct MomentMatchingStep {
    pub propagator: mm::MmPropagator,
    /// `c`, one factor per state dimension.
    pub scaling: Vec<f64>,
    /// `x -> x'` and back as tape constants, made once per rollout (`None`
    /// when every factor is 1).
    maps: Option<[Scale; 2]>,
}

/// The tape constants of one change of units `y = k x`: the row `k` and
/// the outer product `k k^T`.
#[derive(Clone, Copy)]
struct Scale {
    row: Var,
    outer: Var,
}

impl Scale {
    fn new(tape: &mut Tape, k: &[f64]) -> Self {
        let d = k.len();
        Self {
            row: tape.constant(Mat::from_fn(1, d, |_, j| k[j])),
            outer: tape.constant(Mat::from_fn(d, d, |i, j| k[i] * k[j])),
        }
    }

    fn apply(&self, tape: &mut Tape, b: &Belief) -> Result<Belief> {
        Ok(Belief {
            mean: tape.mul(b.mean, self.row)?,
            cov: tape.mul(b.cov, self.outer)?,
        })
    }
}

impl MomentMatchingStep {
    /// The step of `propagator` for beliefs over `x`, working in `x' = c x`.
    pub(crate) fn new(tape: &mut Tape, propagator: mm::MmPropagator, scaling: Vec<f64>) -> Self {
        let maps = (!scaling.iter().all(|&v| v == 1.0)).then(|| {
            let back: Vec<f64> = scaling.iter().map(|c| 1.0 / c).collect();
            [Scale::new(tape, &scaling), Scale::new(tape, &back)]
        });
        Self {
            propagator,
            scaling,
            maps,
        }
    }
}

impl Propagate for MomentMatchingStep {
    type Error = ObjectiveError;

    fn step(&self, tape: &mut Tape, b: &Belief, _t: usize) -> Result<Step> {
        let scaled = match &self.maps {
            Some([to, _]) => to.apply(tape, b)?,
            None => *b,
        };
        let step = self.propagator.step(tape, &scaled)?;
        let next = match &self.maps {
            Some([_, back]) => back.apply(tape, &step.next)?,
            None => step.next,
        };
        Ok(Step {
            next,
            action: Some(Belief {
                mean: step.action.mean,
                cov: step.action.cov,
            }),
        })
    }

    fn check_scaling(&self) -> Option<&[f64]> {
        self.maps.is_some().then_some(&self.scaling[..])
    }
}

/// The joint Gaussian `[x', trig]` of a belief over the scaled state `x'`
/// with the angles' `(sin, cos)` by their exact moments (maths.md 6.3), and
/// the indices of the features `z = [x'_others, sin, cos]` in it.
fn feature_joint(tape: &mut Tape, f: &Features, scaled: &Belief) -> Result<(mm::Joint, Vec<usize>)> {
    let d = f.state_dim();
    let mut joint = mm::Joint::new(tape, scaled)?;
    if !f.angles().is_empty() {
        let (m, s) = joint.marginal(tape, f.angles())?;
        let trig = mm::trig_moments(tape, m, s)?;
        joint = joint.append(tape, f.angles(), &trig)?;
    }
    let idx = (0..d)
        .filter(|i| !f.angles().contains(i))
        .chain(d..d + 2 * f.angles().len())
        .collect();
    Ok((joint, idx))
}

/// The joint Gaussian `[x', trig, u]` from the state belief `b` with the
/// policy's exact moments: in the scaled state `x' = c x`, angles as `(sin,
/// cos)` by their exact moments, the policy's moments at the marginal of
/// its features. Returns the joint and the indices of the model's inputs in
/// it (the features `z` of the state, then `u`).
fn exact_policy_features(
    tape: &mut Tape,
    features: &Features,
    policy: &mm::MmPolicy,
    b: &Belief,
) -> Result<(mm::Joint, Vec<usize>)> {
    let scaled = rescaled(tape, b, &features.state_scaling())?;
    let (mut joint, inputs) = feature_joint(tape, features, &scaled)?;
    let (m, s) = joint.marginal(tape, &inputs)?;
    let action = policy.moments(tape, m, s)?;
    let before_u = joint.dim();
    joint = joint.append(tape, &inputs, &action)?;
    let model_idx = inputs
        .into_iter()
        .chain(before_u..before_u + policy.action_dim())
        .collect();
    Ok((joint, model_idx))
}

/// The joint belief over `(x, u)` (observation coordinates) with the
/// policy's exact moments; with `reading_noise` (the tape constant `R`)
/// that of the policy reading `y = x + e`: its action moments at `N(m, S +
/// R)` and `cov(x, u) = S (S + R)^-1 cov(y, u)`.
fn exact_policy_joint(
    tape: &mut Tape,
    features: &Features,
    policy: &mm::MmPolicy,
    b: &Belief,
    reading_noise: Option<Var>,
) -> Result<Belief> {
    let Some(noise) = reading_noise else {
        return exact_policy_joint_noiseless(tape, features, policy, b);
    };
    let d = features.state_dim();
    let f = policy.action_dim();
    let s_y = tape.add(b.cov, noise)?;
    let read = exact_policy_joint_noiseless(tape, features, policy, &Belief { mean: b.mean, cov: s_y })?;
    let m_u = tape.cols(read.mean, d, f)?;
    let c_yu = tape.block(read.cov, 0, d, d, f)?;
    let s_u = tape.block(read.cov, d, d, f, f)?;
    let gain = tape.spd_solve(s_y, c_yu)?;
    let c_xu = tape.matmul(b.cov, gain)?;
    let c_ux = tape.transpose(c_xu)?;
    let top = tape.hcat(&[b.cov, c_xu])?;
    let bottom = tape.hcat(&[c_ux, s_u])?;
    Ok(Belief {
        mean: tape.hcat(&[b.mean, m_u])?,
        cov: tape.vcat(&[top, bottom])?,
    })
}

/// [`exact_policy_joint`] for a policy that reads the state itself.
fn exact_policy_joint_noiseless(
    tape: &mut Tape,
    features: &Features,
    policy: &mm::MmPolicy,
    b: &Belief,
) -> Result<Belief> {
    let c = features.state_scaling();
    let d = c.len();
    let fdim = policy.action_dim();
    let (joint, _) = exact_policy_features(tape, features, policy, b)?;
    let before_u = joint.dim() - fdim;
    let idx: Vec<usize> = (0..d).chain(before_u..before_u + fdim).collect();
    let (mean, cov) = joint.marginal(tape, &idx)?;
    let back: Vec<f64> = c
        .iter()
        .map(|v| 1.0 / v)
        .chain(std::iter::repeat_n(1.0, fdim))
        .collect();
    rescaled(tape, &Belief { mean, cov }, &back)
}

/// `b` in the coordinates `y = k x` (`k` one factor per dimension): mean
/// times `k`, covariance times `k k^T`; `b` itself when every factor is 1.
pub(crate) fn rescaled(tape: &mut Tape, b: &Belief, k: &[f64]) -> Result<Belief> {
    if k.iter().all(|&v| v == 1.0) {
        return Ok(*b);
    }
    Scale::new(tape, k).apply(tape, b)
}
