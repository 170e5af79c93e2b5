//! Policy evaluation and improvement in prediction: the belief over the
//! state is propagated `T` steps through the policy and the learned model
//! on one tape, the expected rewards summed (SPEC section 7:
//! `J = sum_{t=1..T} E[r(x_t)]`), and one reverse sweep gives `dJ/dtheta`.
//!
//! Two propagators, chosen by [`PropagationConfig`]:
//! - the unscented transform (crate `ut`) works in observation coordinates,
//!   with the feature map on the tape inside the policy and model closures;
//! - moment matching (crate `mm`) works in the *scaled* state
//!   `x' = c * x` ([`Features::state_scaling`]), where the features are
//!   exactly `mm`'s `[x'_others, sin, cos]`: the SE-GP is re-expressed for
//!   targets `c * Delta` (`sf2`, `sn2` and the prior mean scaled by `c^2`,
//!   `c^2`, `c`: the same posterior in the new units), the policy is used
//!   as it is, and every belief is mapped back to `x` (`m / c`,
//!   `S / (c c^T)`) for the reward and the reported trajectory.

use ad_core::optim::{Adam, Control, Lbfgs, Progress};
use ad_core::{AdError, Mat, Tape, Var};
use policies::{AnyPolicy, Leaf, Policy, PolicyVars};
use std::cell::{Cell, OnceCell};

use ut::{Belief, Propagate, Reward, UtError, UtPropagator};

use crate::config::{MmPropagationConfig, OptimiserConfig, PlanningConfig, PropagationConfig, UtPropagationConfig};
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
        }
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

    /// `E[r]` under the state belief `b` (UT path: the belief over the
    /// features by the unscented transform when the reward acts on them).
    fn expected_reward_ut(&self, tape: &mut Tape, u: &UtPropagationConfig, b: &Belief) -> ut::Result<Var> {
        if self.reward_on_features() {
            let f = self.features;
            let tr = ut::unscented_transform(tape, b.mean, b.cov, &u.feature_ut, |t, pts| Ok(f.on_tape(t, pts)?))?;
            self.reward.expected(tape, &Belief::new(tape, tr.mean, tr.cov)?)
        } else {
            self.reward.expected(tape, b)
        }
    }

    /// `E[r]` for the moment-matching path: `scaled` is the belief over
    /// `x'`, `raw` the same over `x`. On features, their exact moments
    /// (SPEC 6.3, `mm::trig_moments`) over `x'`.
    fn expected_reward_mm(&self, tape: &mut Tape, scaled: &Belief, raw: &Belief) -> ut::Result<Var> {
        if !self.reward_on_features() {
            return self.reward.expected(tape, raw);
        }
        let f = self.features;
        let d = f.state_dim();
        let into = mm::MmError::into_ut;
        let mut joint = mm::Joint::new(tape, scaled).map_err(into)?;
        if !f.angles().is_empty() {
            let (m, s) = joint.marginal(tape, f.angles()).map_err(into)?;
            let trig = mm::trig_moments(tape, m, s).map_err(into)?;
            joint = joint.append(tape, f.angles(), &trig).map_err(into)?;
        }
        let idx: Vec<usize> = (0..d)
            .filter(|i| !f.angles().contains(i))
            .chain(d..d + 2 * f.angles().len())
            .collect();
        let (m, s) = joint.marginal(tape, &idx).map_err(into)?;
        self.reward.expected(tape, &Belief::new(tape, m, s)?)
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
    /// and the expected rewards `E[r(x_0)]..E[r(x_T)]`.
    fn rollout(
        &self,
        tape: &mut Tape,
        policy: &AnyPolicy,
        vars: &PolicyVars,
    ) -> ut::Result<(Var, Vec<Belief>, Vec<Var>)> {
        match self.propagation {
            PropagationConfig::Ut(u) => self.rollout_ut(tape, u, policy, vars),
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
        for t in 1..=p.horizon {
            scaled = prop.propagate(tape, &scaled).map_err(|e| e.at_step(t))?;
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
                        let shift = tape.constant(Mat::from_fn(1, 1, |_, _| -min_eigenvalue + tol * max_eigenvalue));
                        scaled.cov = tape.add_diag(scaled.cov, shift)?;
                        self.repairs.set(self.repairs.get() + 1);
                    }
                    other => return Err(other),
                }
            }
            let raw = to_raw(tape, &scaled)?;
            rewards.push(self.expected_reward_mm(tape, &scaled, &raw).map_err(|e| e.at_step(t))?);
            beliefs.push(raw);
        }
        let row = tape.hcat(&rewards[1..])?;
        let total = tape.sum(row)?;
        Ok((total, beliefs, rewards))
    }

    /// The unscented-transform rollout in observation coordinates.
    fn rollout_ut(
        &self,
        tape: &mut Tape,
        u: &UtPropagationConfig,
        policy: &AnyPolicy,
        vars: &PolicyVars,
    ) -> ut::Result<(Var, Vec<Belief>, Vec<Var>)> {
        let features = self.features;
        let model = self.model;
        let d = features.state_dim();
        let policy_fn = |t: &mut Tape, x: Var| -> ut::Result<Var> {
            let z = features.on_tape(t, x)?;
            policy.forward(t, vars, z).map_err(|e| UtError::external("policy", e))
        };
        let model_fn = |t: &mut Tape, xu: Var, _want_variance: bool| -> ut::Result<ut::Prediction> {
            let input = if features.is_identity() {
                xu
            } else {
                let (_, c) = t.shape(xu)?;
                let x = t.cols(xu, 0, d)?;
                let u = t.cols(xu, d, c - d)?;
                let z = features.on_tape(t, x)?;
                t.hcat(&[z, u])?
            };
            model.predict_on_tape(t, input)
        };
        let prop = UtPropagator::new(u.step, policy_fn, model_fn);
        let mut b = self.initial_belief(tape)?;
        let mut beliefs = vec![b];
        let mut rewards = vec![self.expected_reward_ut(tape, u, &b)?];
        for t in 1..=self.planning.horizon {
            b = prop.propagate(tape, &b).map_err(|e| e.at_step(t))?;
            let (m, s) = b.values(tape)?;
            ut::spectrum::check_belief(t, m.as_ref(), s.as_ref(), self.planning.rollout.psd_tolerance)?;
            rewards.push(self.expected_reward_ut(tape, u, &b).map_err(|e| e.at_step(t))?);
            beliefs.push(b);
        }
        let row = tape.hcat(&rewards[1..])?;
        let total = tape.sum(row)?;
        Ok((total, beliefs, rewards))
    }

    /// `J(theta)` and, when `grad` is given, `dJ/dtheta` into it.
    pub fn objective(
        &self,
        tape: &mut Tape,
        policy: &AnyPolicy,
        theta: &[f64],
        grad: Option<&mut [f64]>,
    ) -> Result<f64, ObjectiveError> {
        tape.clear();
        let leaf = if grad.is_some() { Leaf::Param } else { Leaf::Constant };
        let vars = policy.vars(tape, theta, leaf)?;
        let (total, _, _) = self.rollout(tape, policy, &vars)?;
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
        let (_, beliefs, rewards) = self.rollout(tape, policy, &vars)?;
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
    /// `observer(start, progress)` sees every optimiser iteration.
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
        let mut best: Option<(f64, Vec<f64>, usize, String)> = None;
        let mut iterations = 0;
        for (k, x0) in starts.iter().enumerate() {
            let fixed: &AnyPolicy = policy;
            // Minimise -J.
            let f = |theta: &[f64], g: &mut [f64]| -> Result<f64, ObjectiveError> {
                let j = self.objective(tape, fixed, theta, Some(&mut *g))?;
                g.iter_mut().for_each(|v| *v = -*v);
                Ok(-j)
            };
            let obs = |p: &Progress| observer(k, &Progress { value: -p.value, ..*p });
            let report = match &self.planning.optimiser {
                OptimiserConfig::Adam(c) => Adam::new(c.clone()).minimize_observed(f, x0, obs)?,
                OptimiserConfig::Lbfgs(c) => Lbfgs::new(c.clone()).minimize_observed(f, x0, obs)?,
            };
            iterations += report.iterations;
            let j = -report.value;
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
