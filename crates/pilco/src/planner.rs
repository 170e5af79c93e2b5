//! Policy evaluation and improvement in prediction: the belief over the
//! state is propagated `T` steps through the policy and the learned model
//! on one tape, the expected rewards summed (SPEC section 7:
//! `J = sum_{t=1..T} E[r(x_t)]`), and one reverse sweep gives `dJ/dtheta`.

use ad_core::optim::{Adam, Control, Lbfgs, Progress};
use ad_core::{AdError, Mat, Tape, Var};
use policies::{AnyPolicy, Leaf, Policy, PolicyVars};
use ut::{Belief, Propagate, Reward, UtError, UtPropagator};

use crate::config::{OptimiserConfig, PlanningConfig, PropagationConfig};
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
}

/// Everything the predicted objective needs.
pub struct Planner<'a> {
    /// Horizon, initial belief, optimiser.
    pub planning: &'a PlanningConfig,
    /// Propagation settings.
    pub propagation: &'a PropagationConfig,
    /// Observation features.
    pub features: &'a Features,
    /// The reward (in state or feature coordinates).
    pub reward: &'a Reward,
    /// The learned model.
    pub model: &'a DynamicsModel,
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

    fn expected_reward(&self, tape: &mut Tape, b: &Belief) -> ut::Result<Var> {
        if self.reward_on_features() {
            let PropagationConfig::Ut(u) = self.propagation;
            let f = self.features;
            let tr = ut::unscented_transform(tape, b.mean, b.cov, &u.feature_ut, |t, pts| Ok(f.on_tape(t, pts)?))?;
            self.reward.expected(tape, &Belief::new(tape, tr.mean, tr.cov)?)
        } else {
            self.reward.expected(tape, b)
        }
    }

    /// Records the `T`-step prediction of `policy` (with `vars` on `tape`)
    /// and returns `J` and the beliefs `x_0..x_T`.
    fn rollout(
        &self,
        tape: &mut Tape,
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
        let PropagationConfig::Ut(u) = self.propagation;
        let prop = UtPropagator::new(u.step, policy_fn, model_fn);
        let mut b = self.initial_belief(tape)?;
        let mut beliefs = vec![b];
        let mut rewards = vec![self.expected_reward(tape, &b)?];
        for t in 1..=self.planning.horizon {
            b = prop.propagate(tape, &b).map_err(|e| e.at_step(t))?;
            let (m, s) = b.values(tape)?;
            ut::spectrum::check_belief(t, m.as_ref(), s.as_ref(), self.planning.rollout.psd_tolerance)?;
            rewards.push(self.expected_reward(tape, &b).map_err(|e| e.at_step(t))?);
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
        })
    }
}
