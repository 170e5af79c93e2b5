//! Policy evaluation and improvement in prediction: the belief over the
//! state is propagated `T` steps through the policy and the learned model
//! on one tape, the expected rewards summed (maths.md section 7:
//! `J = sum_{t=1..T} E[r(x_t)]`, minus
//! [`PlanningConfig::action_cost`] times `sum_{t=0..T-1} E[|u_t|^2]` when
//! that is set), and one reverse sweep gives `dJ/dtheta`.
//!
//! Two propagators, chosen by [`PropagationConfig`]:
//! - the unscented transform (crate `ut`) works in observation coordinates,
//!   with the feature map on the tape inside the policy and model closures;
//!   its policy stage is sigma points through the policy or, with
//!   [`PolicyMoments::Exact`], the policy's exact moments (crate `mm`, in
//!   the scaled state below) followed by the UT model stage
//!   ([`ut::model_stage`]);
//! - moment matching (crate `mm`) works in the *scaled* state
//!   `x' = c * x` ([`Features::state_scaling`]), where the features are
//!   exactly `mm`'s `[x'_others, sin, cos]`: the SE-GP is re-expressed for
//!   targets `c * Delta` (`sf2`, `sn2` and the prior mean scaled by `c^2`,
//!   `c^2`, `c`: the same posterior in the new units), the policy is used
//!   as it is, and every belief is mapped back to `x` (`m / c`,
//!   `S / (c c^T)`) for the reward and the reported trajectory.

use ad_core::optim::{Adam, Control, Lbfgs, Progress};
use ad_core::{AdError, Mat, Tape, Var};
use envs::derive_seed;
use policies::{AnyPolicy, Leaf, Policy, PolicyVars};
use std::cell::{Cell, OnceCell};

use ut::{Belief, Reward, UtError};

use crate::config::{
    MmPropagationConfig, ModelStageSpace, OptimiserConfig, PlanningConfig, PolicyMoments, PropagationConfig,
    RewardFeatures, UtPropagationConfig,
};
use crate::features::Features;
use crate::model::DynamicsModel;

/// The predicted trajectory of a policy, `t = 0..T`.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictedTrajectory {
    /// `m_t` (`D` values each).
    pub means: Vec<Vec<f64>>,
    /// `S_t` (`D x D`).
    pub covs: Vec<Mat<f64>>,
    /// `E[r(x_t)]` (`r(x_0)` included at index 0 for reference).
    pub rewards: Vec<f64>,
    /// Condition number of every `S_t`.
    pub condition_numbers: Vec<f64>,
}

/// What a policy optimisation reports.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanReport {
    /// The best predicted `J`.
    pub predicted_return: f64,
    /// Optimiser iterations (all restarts).
    pub iterations: usize,
    /// Which start won (0: the warm start from the current policy).
    pub best_start: usize,
    /// Why the winning optimisation stopped.
    pub stop: String,
    /// Predicted covariances that needed the minimal repair of
    /// [`MmPropagationConfig::repair_tolerance`] during the optimisation
    /// (always 0 with the unscented transform).
    pub repairs: usize,
}

/// Everything the predicted objective needs.
pub struct Planner<'a> {
    planning: &'a PlanningConfig,
    propagation: &'a PropagationConfig,
    features: &'a Features,
    reward: &'a Reward,
    model: &'a DynamicsModel,
    /// The SE-GP in scaled-state units for moment matching, built on first use.
    mm_model: OnceCell<mm::SeGpModel>,
    /// Predicted covariances repaired so far (moment matching only).
    repairs: Cell<usize>,
    /// Base seed of the rotations of [`UtPropagationConfig::rotate_points`].
    rotation_seed: u64,
}

/// A failure of the objective, kept apart from optimiser errors.
#[derive(Debug, thiserror::Error)]
pub enum ObjectiveError {
    /// From the tape or the optimiser.
    #[error(transparent)]
    Ad(#[from] AdError),
    /// From the propagation.
    #[error(transparent)]
    Ut(#[from] UtError),
    /// From the policy.
    #[error(transparent)]
    Policy(#[from] policies::PolicyError),
}

impl<'a> Planner<'a> {
    /// A planner for `model` under these settings (`reward` in state or
    /// feature coordinates).
    pub fn new(
        planning: &'a PlanningConfig,
        propagation: &'a PropagationConfig,
        features: &'a Features,
        reward: &'a Reward,
        model: &'a DynamicsModel,
    ) -> Self {
        Self {
            planning,
            propagation,
            features,
            reward,
            model,
            mm_model: OnceCell::new(),
            repairs: Cell::new(0),
            rotation_seed: 0,
        }
    }

    /// The planner with another base seed for the random rotations of the
    /// sigma points ([`UtPropagationConfig::rotate_points`]; default 0).
    pub fn with_rotation_seed(mut self, seed: u64) -> Self {
        self.rotation_seed = seed;
        self
    }
}

impl Planner<'_> {
    fn initial_belief(&self, tape: &mut Tape) -> ut::Result<Belief> {
        let d = self.planning.initial_mean.len();
        let m0 = Mat::from_fn(1, d, |_, j| self.planning.initial_mean[j]);
        let s0 = Mat::from_fn(d, d, |i, j| self.planning.initial_cov[i][j]);
        Belief::constant(tape, m0.as_ref(), s0.as_ref())
    }

    /// Whether the reward acts on the features rather than the state.
    fn reward_on_features(&self) -> bool {
        self.features.dim() != self.features.state_dim()
            && crate::config::reward_dim(self.reward) == Some(self.features.dim())
    }

    /// `E[r]` under the state belief `b` (UT path: when the reward acts on
    /// the features, their belief by exact moments or by the unscented
    /// transform, [`RewardFeatures`]).
    fn expected_reward_ut(&self, tape: &mut Tape, u: &UtPropagationConfig, b: &Belief) -> ut::Result<Var> {
        if !self.reward_on_features() {
            return self.reward.expected(tape, b);
        }
        match u.reward_features {
            RewardFeatures::Exact => {
                let scaled = rescaled(tape, b, &self.features.state_scaling())?;
                self.expected_reward_mm(tape, &scaled, b)
            }
            RewardFeatures::Unscented => {
                let f = self.features;
                let tr = ut::unscented_transform(tape, b.mean, b.cov, &u.feature_ut, |t, pts| Ok(f.on_tape(t, pts)?))?;
                self.reward.expected(tape, &Belief::new(tape, tr.mean, tr.cov)?)
            }
        }
    }

    /// `E[r]` for the moment-matching path: `scaled` is the belief over
    /// `x'`, `raw` the same over `x`. On features, their exact moments
    /// (maths.md 6.3, `mm::trig_moments`) over `x'`.
    fn expected_reward_mm(&self, tape: &mut Tape, scaled: &Belief, raw: &Belief) -> ut::Result<Var> {
        if !self.reward_on_features() {
            return self.reward.expected(tape, raw);
        }
        let (joint, idx) = self.feature_joint(tape, scaled)?;
        let (m, s) = joint.marginal(tape, &idx).map_err(mm::MmError::into_ut)?;
        self.reward.expected(tape, &Belief::new(tape, m, s)?)
    }

    /// The joint Gaussian `[x', trig]` of a belief over the scaled state
    /// `x'` with the angles' `(sin, cos)` by their exact moments (maths.md 6.3),
    /// and the indices of the features `z = [x'_others, sin, cos]` in it.
    fn feature_joint(&self, tape: &mut Tape, scaled: &Belief) -> ut::Result<(mm::Joint, Vec<usize>)> {
        let f = self.features;
        let d = f.state_dim();
        let into = mm::MmError::into_ut;
        let mut joint = mm::Joint::new(tape, scaled).map_err(into)?;
        if !f.angles().is_empty() {
            let (m, s) = joint.marginal(tape, f.angles()).map_err(into)?;
            let trig = mm::trig_moments(tape, m, s).map_err(into)?;
            joint = joint.append(tape, f.angles(), &trig).map_err(into)?;
        }
        let idx = (0..d)
            .filter(|i| !f.angles().contains(i))
            .chain(d..d + 2 * f.angles().len())
            .collect();
        Ok((joint, idx))
    }

    /// The joint Gaussian `[x', trig, u]` from the state belief `b` with the
    /// policy's exact moments ([`PolicyMoments::Exact`]): in the scaled
    /// state `x' = c x`, angles as `(sin, cos)` by their exact moments, the
    /// policy's moments at the marginal of its features. Returns the joint
    /// and the indices of the model's inputs in it (the features `z` of the
    /// state, then `u`).
    fn exact_policy_features(
        &self,
        tape: &mut Tape,
        policy: &mm::MmPolicy,
        b: &Belief,
    ) -> ut::Result<(mm::Joint, Vec<usize>)> {
        let into = mm::MmError::into_ut;
        let scaled = rescaled(tape, b, &self.features.state_scaling())?;
        let (mut joint, inputs) = self.feature_joint(tape, &scaled)?;
        let (m, s) = joint.marginal(tape, &inputs).map_err(into)?;
        let action = policy.moments(tape, m, s).map_err(into)?;
        let before_u = joint.dim();
        joint = joint.append(tape, &inputs, &action).map_err(into)?;
        let model_idx = inputs
            .into_iter()
            .chain(before_u..before_u + policy.action_dim())
            .collect();
        Ok((joint, model_idx))
    }

    /// The joint belief over `(x, u)` (observation coordinates) from
    /// [`Self::exact_policy_features`]; with
    /// [`PlanningConfig::policy_observation_noise`] that of the policy
    /// reading `y = x + e`: its action moments at `N(m, S + R)` and
    /// `cov(x, u) = S (S + R)^-1 cov(y, u)`, `reading_noise` the tape
    /// constant `R` ([`Self::reading_noise`], one per rollout).
    fn exact_policy_joint(
        &self,
        tape: &mut Tape,
        policy: &mm::MmPolicy,
        b: &Belief,
        reading_noise: Option<Var>,
    ) -> ut::Result<Belief> {
        let Some(noise) = reading_noise else {
            return self.exact_policy_joint_noiseless(tape, policy, b);
        };
        let d = self.planning.policy_observation_noise.len();
        let f = policy.action_dim();
        let s_y = tape.add(b.cov, noise)?;
        let read = self.exact_policy_joint_noiseless(tape, policy, &Belief { mean: b.mean, cov: s_y })?;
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

    /// `R = diag(planning.policy_observation_noise)` on the tape, or `None`
    /// when the policy reads the state itself.
    fn reading_noise(&self, tape: &mut Tape) -> Option<Var> {
        let r = &self.planning.policy_observation_noise;
        (!r.is_empty()).then(|| tape.constant(Mat::from_fn(r.len(), r.len(), |i, j| if i == j { r[i] } else { 0.0 })))
    }

    /// [`exact_policy_joint`](Self::exact_policy_joint) for a policy that
    /// reads the state itself.
    fn exact_policy_joint_noiseless(&self, tape: &mut Tape, policy: &mm::MmPolicy, b: &Belief) -> ut::Result<Belief> {
        let c = self.features.state_scaling();
        let d = c.len();
        let fdim = policy.action_dim();
        let (joint, _) = self.exact_policy_features(tape, policy, b)?;
        let before_u = joint.dim() - fdim;
        let idx: Vec<usize> = (0..d).chain(before_u..before_u + fdim).collect();
        let (mean, cov) = joint.marginal(tape, &idx).map_err(mm::MmError::into_ut)?;
        let back: Vec<f64> = c
            .iter()
            .map(|v| 1.0 / v)
            .chain(std::iter::repeat_n(1.0, fdim))
            .collect();
        rescaled(tape, &Belief { mean, cov }, &back)
    }

    /// One step with the exact policy stage and the UT model stage in the
    /// model's own input space ([`ModelStageSpace::Features`]): sigma points
    /// of the Gaussian over `[z, u]` (PILCO's Gaussian over the features)
    /// straight into the model; `cov(x, Delta)` by the joint's linear
    /// regression `cov(x', [z, u]) S_zu^-1 cov([z, u], Delta)`, as moment
    /// matching forms it. Returns the successor and `(m_u, S_u)`.
    fn feature_space_step(
        &self,
        tape: &mut Tape,
        u: &UtPropagationConfig,
        policy: &mm::MmPolicy,
        b: &Belief,
        draw: Option<ut::PointDraw<'_>>,
    ) -> ut::Result<(Belief, (Var, Var))> {
        let c = self.features.state_scaling();
        let d = c.len();
        let fdim = policy.action_dim();
        let into = mm::MmError::into_ut;
        let (joint, model_idx) = self.exact_policy_features(tape, policy, b)?;
        let (mz, sz) = joint.marginal(tape, &model_idx).map_err(into)?;
        let sz = self.repaired_model_input_cov(tape, u, sz)?;
        let model = |t: &mut Tape, x: Var, want_variance: bool| self.model.predict_on_tape(t, x, want_variance);
        let delta = ut::model_moments(tape, &Belief { mean: mz, cov: sz }, d, &u.step, &model, draw)?;
        let (m_d, s_d, c_zd) = (delta.mean, delta.cov, delta.cross);
        let v = tape.spd_solve(sz, c_zd)?;
        // cov(x', Delta), then rows divided by c for cov(x, Delta).
        let cross = joint.cross(tape, 0..d, &model_idx, v).map_err(into)?;
        let inv = tape.constant(Mat::from_fn(d, d, |i, _| 1.0 / c[i]));
        let cross = tape.mul(cross, inv)?;
        let mean = tape.add(b.mean, m_d)?;
        let cov = ut::sym_sum(tape, &[(b.cov, 1.0), (s_d, 1.0), (cross, 2.0)])?;
        let before_u = joint.dim() - fdim;
        let (m_u, s_u) = joint
            .marginal(tape, &(before_u..before_u + fdim).collect::<Vec<_>>())
            .map_err(into)?;
        Ok((Belief { mean, cov }, (m_u, s_u)))
    }

    /// `S_zu` itself, or with the documented minimal repair of
    /// [`UtPropagationConfig::repair_tolerance`] when rounding made it
    /// slightly indefinite (counted in [`PlanReport::repairs`]).
    fn repaired_model_input_cov(&self, tape: &mut Tape, u: &UtPropagationConfig, sz: Var) -> ut::Result<Var> {
        let tol = self.planning.rollout.psd_tolerance;
        let s = ut::spectrum::spectrum(tape.value(sz)?).map_err(|_| {
            UtError::external(
                MODEL_INPUTS,
                IndefiniteModelInputs {
                    min: f64::NAN,
                    max: f64::NAN,
                },
            )
        })?;
        let scale = s.max.abs().max(1e-300);
        if s.min >= tol * scale {
            return Ok(sz);
        }
        if s.min < -u.repair_tolerance * scale {
            return Err(UtError::external(
                MODEL_INPUTS,
                IndefiniteModelInputs { min: s.min, max: s.max },
            ));
        }
        Ok(self.shift_to_psd(tape, sz, s.min, tol * scale)?)
    }

    /// The documented minimal repair shared by both propagators: `cov +
    /// (-min_eigenvalue + floor) I`, the shift a constant (no gradient flows
    /// through it), counted in [`PlanReport::repairs`].
    fn shift_to_psd(&self, tape: &mut Tape, cov: Var, min_eigenvalue: f64, floor: f64) -> ad_core::Result<Var> {
        let shift = tape.constant(Mat::from_fn(1, 1, |_, _| -min_eigenvalue + floor));
        self.repairs.set(self.repairs.get() + 1);
        tape.add_diag(cov, shift)
    }

    /// The SE-GP of the run in scaled-state units (module docs).
    fn mm_model(&self) -> ut::Result<&mm::SeGpModel> {
        if let Some(m) = self.mm_model.get() {
            return Ok(m);
        }
        let DynamicsModel::SeGp(gp) = self.model else {
            return Err(UtError::external(
                "moment matching",
                mm::MmError::Unsupported {
                    what: "a deep-kernel model (moment matching needs the SE-GP model)".into(),
                },
            ));
        };
        let into = mm::MmError::into_ut;
        let raw = mm::SeGpModel::try_from(gp).map_err(into)?;
        let c = self.features.state_scaling();
        let y = Mat::from_fn(raw.len(), raw.num_outputs(), |i, a| raw.targets()[(i, a)] * c[a]);
        let sf2: Vec<f64> = raw.signal_variance().iter().zip(&c).map(|(v, c)| v * c * c).collect();
        let sn2: Vec<f64> = raw.noise_variance().iter().zip(&c).map(|(v, c)| v * c * c).collect();
        let mean: Vec<f64> = raw.prior_mean().iter().zip(&c).map(|(v, c)| v * c).collect();
        let scaled = mm::SeGpModel::with_prior_mean(raw.inputs(), y.as_ref(), raw.lengthscales(), &sf2, &sn2, &mean)
            .map_err(into)?;
        Ok(self.mm_model.get_or_init(|| scaled))
    }

    /// Records the `T`-step prediction of `policy` (with `vars` on `tape`)
    /// and returns `J`, the beliefs `x_0..x_T` (observation coordinates)
    /// and the expected rewards `E[r(x_0)]..E[r(x_T)]`. `draw = Some(k)`
    /// turns the model stage's points by the rotations of evaluation `k`
    /// ([`UtPropagationConfig::rotate_points`]) or draws a random point set
    /// for it (`ut::PointSet::RandomSymmetric`; with `None` a random set
    /// takes draw 0, the same at every call).
    fn rollout(
        &self,
        tape: &mut Tape,
        policy: &AnyPolicy,
        vars: &PolicyVars,
        draw: Option<u64>,
    ) -> ut::Result<(Var, Vec<Belief>, Vec<Var>)> {
        match self.propagation {
            PropagationConfig::Ut(u) => {
                let reading_noise = self.reading_noise(tape);
                let noisy = self.rollout_ut(tape, u, policy, vars, draw, reading_noise)?;
                let share = self.planning.noisy_reading_share;
                if reading_noise.is_none() || share >= 1.0 {
                    return Ok(noisy);
                }
                // The rest of the objective from the policy reading the
                // state itself, the same points and draws.
                let (clean, ..) = self.rollout_ut(tape, u, policy, vars, draw, None)?;
                let (total, beliefs, rewards) = noisy;
                let a = tape.scale(total, share)?;
                let b = tape.scale(clean, 1.0 - share)?;
                Ok((tape.add(a, b)?, beliefs, rewards))
            }
            PropagationConfig::MomentMatching(m) => self.rollout_mm(tape, m, policy, vars),
        }
    }

    /// The moment-matching rollout in the scaled state (module docs).
    fn rollout_mm(
        &self,
        tape: &mut Tape,
        config: &MmPropagationConfig,
        policy: &AnyPolicy,
        vars: &PolicyVars,
    ) -> ut::Result<(Var, Vec<Belief>, Vec<Var>)> {
        let model = self.mm_model()?;
        let mmc = mm::MmConfig {
            angles: self.features.angles().to_vec(),
            psd_tolerance: config.psd_tolerance,
            ..mm::MmConfig::default()
        };
        let prop = mm::MmPropagator::build(tape, model, policy, vars, &mmc).map_err(mm::MmError::into_ut)?;
        let c = self.features.state_scaling();
        let d = c.len();
        let identity = c.iter().all(|&v| v == 1.0);
        let inv_row = Mat::from_fn(1, d, |_, j| 1.0 / c[j]);
        let inv_outer = Mat::from_fn(d, d, |i, j| 1.0 / (c[i] * c[j]));
        let (inv_row, inv_outer) = (tape.constant(inv_row), tape.constant(inv_outer));
        let to_raw = |tape: &mut Tape, b: &Belief| -> ut::Result<Belief> {
            if identity {
                return Ok(*b);
            }
            let mean = tape.mul(b.mean, inv_row)?;
            let cov = tape.mul(b.cov, inv_outer)?;
            Ok(Belief { mean, cov })
        };
        let p = self.planning;
        let m0 = Mat::from_fn(1, d, |_, j| p.initial_mean[j] * c[j]);
        let s0 = Mat::from_fn(d, d, |i, j| p.initial_cov[i][j] * c[i] * c[j]);
        let mut scaled = Belief::constant(tape, m0.as_ref(), s0.as_ref())?;
        let raw = to_raw(tape, &scaled)?;
        let mut beliefs = vec![raw];
        let mut rewards = vec![self.expected_reward_mm(tape, &scaled, &raw)?];
        let mut energies = Vec::new();
        for t in 1..=p.horizon {
            let step = prop
                .step(tape, &scaled)
                .map_err(|e| mm::MmError::into_ut(e).at_step(t))?;
            if p.action_cost > 0.0 {
                energies.push(expected_squared_norm(tape, step.action.mean, step.action.cov)?);
            }
            scaled = step.next;
            // Checked in the scaled units, where the coordinates are of one
            // magnitude: the relative test would otherwise compare the
            // rounding of a 1e-6 velocity variance with a 1e-3 position one.
            let (m, s) = scaled.values(tape)?;
            let tol = p.rollout.psd_tolerance;
            if let Err(e) = ut::spectrum::check_belief(t, m.as_ref(), s.as_ref(), tol) {
                match e {
                    UtError::NotPsd {
                        min_eigenvalue,
                        max_eigenvalue,
                        ..
                    } if min_eigenvalue >= -config.repair_tolerance * max_eigenvalue.abs() => {
                        scaled.cov = self.shift_to_psd(tape, scaled.cov, min_eigenvalue, tol * max_eigenvalue)?;
                    }
                    other => return Err(other),
                }
            }
            let raw = to_raw(tape, &scaled)?;
            rewards.push(self.expected_reward_mm(tape, &scaled, &raw).map_err(|e| e.at_step(t))?);
            beliefs.push(raw);
        }
        let total = self.objective_total(tape, &rewards[1..], &energies)?;
        Ok((total, beliefs, rewards))
    }

    /// The unscented-transform rollout in observation coordinates, the
    /// policy reading the state with `reading_noise` (the tape constant of
    /// [`Self::reading_noise`]) or, with `None`, the state itself.
    fn rollout_ut(
        &self,
        tape: &mut Tape,
        u: &UtPropagationConfig,
        policy: &AnyPolicy,
        vars: &PolicyVars,
        draw: Option<u64>,
        reading_noise: Option<Var>,
    ) -> ut::Result<(Var, Vec<Belief>, Vec<Var>)> {
        let features = self.features;
        let model = self.model;
        let d = features.state_dim();
        let policy_fn = |t: &mut Tape, x: Var| -> ut::Result<Var> {
            let z = features.on_tape(t, x)?;
            policy.forward(t, vars, z).map_err(|e| UtError::external("policy", e))
        };
        let model_fn = |t: &mut Tape, xu: Var, want_variance: bool| -> ut::Result<ut::Prediction> {
            let input = if features.is_identity() {
                xu
            } else {
                let (_, c) = t.shape(xu)?;
                let x = t.cols(xu, 0, d)?;
                let u = t.cols(xu, d, c - d)?;
                let z = features.on_tape(t, x)?;
                t.hcat(&[z, u])?
            };
            model.predict_on_tape(t, input, want_variance)
        };
        let exact_policy = match u.policy_moments {
            PolicyMoments::Exact => Some(mm::MmPolicy::from_any(policy, vars).map_err(mm::MmError::into_ut)?),
            PolicyMoments::Unscented => None,
        };
        let costly = self.planning.action_cost > 0.0;
        // The dimension of the model stage's points: the Gaussian over the
        // model's inputs `[z, u]`, over `(x, u)`, or over `x` alone for the
        // single stage.
        let f = policy.action_dim();
        let turned_dim = match (&exact_policy, u.model_stage, u.step.scheme) {
            (Some(_), ModelStageSpace::Features, _) => self.features.dim() + f,
            (None, _, ut::Scheme::SingleStage) => d,
            _ => d + f,
        };
        // The random draw of step `t`'s model-stage points: a rotation of a
        // fixed set when turning, the draws of N(0, I) of a random set (draw
        // 0, the same at every call, outside the optimisation).
        let points = |t: usize| -> Option<DrawnPoints> {
            let k = if u.step.model_points.is_random() {
                Some(draw.unwrap_or(0))
            } else {
                draw
            }?;
            let seed = derive_seed(derive_seed(self.rotation_seed, k), t as u64);
            Some(match u.step.model_points {
                ut::PointSet::RandomSymmetric { pairs } => {
                    DrawnPoints::Gaussian(crate::rotation::standard_normal_draws(seed, pairs, turned_dim))
                }
                _ => DrawnPoints::Rotation(crate::rotation::random_rotation(seed, turned_dim)),
            })
        };
        // One step from `b` (step `t`): the successor and, when the
        // objective charges for actions, `E[|u|^2]` of the action taken at `b`.
        let step = |tape: &mut Tape, b: &Belief, t: usize| -> ut::Result<(Belief, Option<Var>)> {
            let (next, action) = match &exact_policy {
                Some(pol) if u.model_stage == ModelStageSpace::Features => {
                    let r = points(t);
                    let (next, action) =
                        self.feature_space_step(tape, u, pol, b, r.as_ref().map(DrawnPoints::as_draw))?;
                    (next, Some(action))
                }
                Some(pol) => {
                    let joint = self.exact_policy_joint(tape, pol, b, reading_noise)?;
                    let r = points(t);
                    let next = ut::model_stage(
                        tape,
                        b,
                        &joint,
                        &u.step,
                        &model_fn,
                        r.as_ref().map(DrawnPoints::as_draw),
                    )?
                    .next;
                    let action = if costly {
                        // The action charged: the one taken on the reading,
                        // or on the state itself when the reading noise is
                        // only to shape the trajectory (without a reading
                        // noise `joint` already is the state's).
                        let charged = if reading_noise.is_some() && self.planning.action_cost_on_state {
                            self.exact_policy_joint_noiseless(tape, pol, b)?
                        } else {
                            joint
                        };
                        let (_, e) = tape.shape(charged.mean)?;
                        let m = tape.cols(charged.mean, d, e - d)?;
                        let s = tape.block(charged.cov, d, d, e - d, e - d)?;
                        Some((m, s))
                    } else {
                        None
                    };
                    (next, action)
                }
                None => {
                    let r = points(t);
                    let detail = ut::ut_step_turned(
                        tape,
                        b,
                        &u.step,
                        &policy_fn,
                        &model_fn,
                        r.as_ref().map(DrawnPoints::as_draw),
                    )?;
                    // Every scheme forms the action belief from its own points.
                    let action = detail.action_mean.zip(detail.action_cov);
                    (detail.next, action)
                }
            };
            let energy = match action {
                Some((m, s)) if costly => Some(expected_squared_norm(tape, m, s)?),
                _ => None,
            };
            Ok((next, energy))
        };
        let mut b = self.initial_belief(tape)?;
        let mut beliefs = vec![b];
        let mut rewards = vec![self.expected_reward_ut(tape, u, &b)?];
        let mut energies = Vec::new();
        for t in 1..=self.planning.horizon {
            let (next, energy) = step(tape, &b, t).map_err(|e| e.at_step(t))?;
            b = next;
            energies.extend(energy);
            let (m, s) = b.values(tape)?;
            ut::spectrum::check_belief(t, m.as_ref(), s.as_ref(), self.planning.rollout.psd_tolerance)?;
            rewards.push(self.expected_reward_ut(tape, u, &b).map_err(|e| e.at_step(t))?);
            beliefs.push(b);
        }
        let total = self.objective_total(tape, &rewards[1..], &energies)?;
        Ok((total, beliefs, rewards))
    }

    /// `J = sum E[r] - action_cost sum E[|u|^2]` ([`PlanningConfig::action_cost`]).
    fn objective_total(&self, tape: &mut Tape, rewards: &[Var], energies: &[Var]) -> ut::Result<Var> {
        let row = tape.hcat(rewards)?;
        let total = tape.sum(row)?;
        if energies.is_empty() {
            return Ok(total);
        }
        let row = tape.hcat(energies)?;
        let energy = tape.sum(row)?;
        let charged = tape.scale(energy, -self.planning.action_cost)?;
        Ok(tape.add(total, charged)?)
    }

    /// `J(theta)` and, when `grad` is given, `dJ/dtheta` into it (with the
    /// unturned sigma points).
    pub fn objective(
        &self,
        tape: &mut Tape,
        policy: &AnyPolicy,
        theta: &[f64],
        grad: Option<&mut [f64]>,
    ) -> Result<f64, ObjectiveError> {
        self.objective_turned(tape, policy, theta, grad, None)
    }

    /// [`objective`](Self::objective) with the model stage's points turned
    /// (or, for a random set, drawn) by evaluation `draw` (one per prediction step, from
    /// the planner's rotation seed), as [`optimise`](Self::optimise) draws
    /// them when [`UtPropagationConfig::rotate_points`] is on (evaluations
    /// `1, 2, ...`); `None` is [`objective`](Self::objective). Moment
    /// matching has no points and ignores `draw`.
    pub fn objective_turned(
        &self,
        tape: &mut Tape,
        policy: &AnyPolicy,
        theta: &[f64],
        grad: Option<&mut [f64]>,
        draw: Option<u64>,
    ) -> Result<f64, ObjectiveError> {
        tape.clear();
        let leaf = if grad.is_some() { Leaf::Param } else { Leaf::Constant };
        let vars = policy.vars(tape, theta, leaf)?;
        let (total, _, _) = self.rollout(tape, policy, &vars, draw)?;
        let j = tape.scalar_value(total)?;
        if let Some(g) = grad {
            tape.backward(total)?;
            policy.grad_into(tape, &vars, g)?;
        }
        Ok(j)
    }

    /// The predicted trajectory of the current policy (no gradient).
    pub fn predict(&self, tape: &mut Tape, policy: &AnyPolicy) -> Result<PredictedTrajectory, ObjectiveError> {
        tape.clear();
        let vars = policy.vars(tape, &policy.params(), Leaf::Constant)?;
        let (_, beliefs, rewards) = self.rollout(tape, policy, &vars, None)?;
        let mut out = PredictedTrajectory {
            means: Vec::new(),
            covs: Vec::new(),
            rewards: Vec::new(),
            condition_numbers: Vec::new(),
        };
        for (b, r) in beliefs.iter().zip(&rewards) {
            let (m, s) = b.values(tape)?;
            out.means.push((0..m.ncols()).map(|j| m[(0, j)]).collect());
            out.condition_numbers
                .push(ut::spectrum::spectrum(s.as_ref()).map_or(f64::NAN, |sp| sp.condition_number));
            out.covs.push(s);
            out.rewards.push(tape.scalar_value(*r)?);
        }
        Ok(out)
    }

    /// Maximises `J` over the policy parameters from the current policy and
    /// from each policy in `restarts`; leaves the best in `policy`.
    /// `observer(start, progress)` sees every optimiser iteration. With
    /// [`UtPropagationConfig::rotate_points`] every evaluation turns the
    /// points afresh, with a random point set it draws them afresh (Adam
    /// keeps the iterate of the best value it saw under its draw), and the
    /// starts are compared by `J` with the unturned points (a random set's
    /// draw 0).
    pub fn optimise(
        &self,
        tape: &mut Tape,
        policy: &mut AnyPolicy,
        restarts: &[Vec<f64>],
        mut observer: impl FnMut(usize, &Progress) -> Control,
    ) -> Result<PlanReport, ObjectiveError> {
        let starts: Vec<Vec<f64>> = std::iter::once(policy.params())
            .chain(restarts.iter().cloned())
            .collect();
        let rotate = matches!(self.propagation, PropagationConfig::Ut(u) if u.draws_points());
        let mut draws = 0u64;
        let mut best: Option<(f64, Vec<f64>, usize, String)> = None;
        let mut iterations = 0;
        for (k, x0) in starts.iter().enumerate() {
            let fixed: &AnyPolicy = policy;
            // Minimise -J.
            let f = |theta: &[f64], g: &mut [f64]| -> Result<f64, ObjectiveError> {
                let draw = rotate.then(|| {
                    draws += 1;
                    draws
                });
                let j = self.objective_turned(tape, fixed, theta, Some(&mut *g), draw)?;
                g.iter_mut().for_each(|v| *v = -*v);
                Ok(-j)
            };
            let obs = |p: &Progress| observer(k, &Progress { value: -p.value, ..*p });
            let report = match &self.planning.optimiser {
                OptimiserConfig::Adam(c) => Adam::new(c.clone()).minimize_observed(f, x0, obs)?,
                OptimiserConfig::Lbfgs(c) => Lbfgs::new(c.clone()).minimize_observed(f, x0, obs)?,
            };
            iterations += report.iterations;
            let j = if rotate {
                self.objective(tape, fixed, &report.x, None)?
            } else {
                -report.value
            };
            if best.as_ref().is_none_or(|(bj, ..)| j > *bj) {
                best = Some((j, report.x, k, report.stop.to_string()));
            }
        }
        let (j, theta, best_start, stop) = best.expect("at least the warm start ran");
        policy.set_params(&theta)?;
        Ok(PlanReport {
            predicted_return: j,
            iterations,
            best_start,
            stop,
            repairs: self.repairs.get(),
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

/// What [`Planner::repaired_model_input_cov`] names in its errors.
const MODEL_INPUTS: &str = "the Gaussian over the model inputs [z, u]";

/// The Gaussian over the model inputs is indefinite beyond the repair
/// tolerance (NaN eigenvalues: the eigensolver did not converge).
#[derive(Debug, thiserror::Error)]
#[error(
    "not positive semi-definite beyond propagation.repair_tolerance (smallest eigenvalue {min:e}, largest {max:e})"
)]
struct IndefiniteModelInputs {
    min: f64,
    max: f64,
}

/// `b` in the coordinates `y = k x` (`k` one factor per dimension): mean
/// times `k`, covariance times `k k^T`; `b` itself when every factor is 1.
fn rescaled(tape: &mut Tape, b: &Belief, k: &[f64]) -> ut::Result<Belief> {
    if k.iter().all(|&v| v == 1.0) {
        return Ok(*b);
    }
    let d = k.len();
    let row = tape.constant(Mat::from_fn(1, d, |_, j| k[j]));
    let outer = tape.constant(Mat::from_fn(d, d, |i, j| k[i] * k[j]));
    let mean = tape.mul(b.mean, row)?;
    let cov = tape.mul(b.cov, outer)?;
    Ok(Belief { mean, cov })
}

/// `E[|u|^2] = |m|^2 + tr S` for `u ~ N(m, S)`.
fn expected_squared_norm(tape: &mut Tape, mean: Var, cov: Var) -> ut::Result<Var> {
    let m2 = tape.dot(mean, mean)?;
    let tr = tape.trace(cov)?;
    Ok(tape.add(m2, tr)?)
}
