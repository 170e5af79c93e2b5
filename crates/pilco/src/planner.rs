//! Policy evaluation and improvement in prediction: the belief over the
//! state is propagated `T` steps through the policy and the learned model
//! on one tape, the expected rewards summed (maths.md section 7:
//! `J = sum_{t=1..T} E[r(x_t)]`, minus
//! [`PlanningConfig::action_cost`] times `sum_{t=0..T-1} E[|u_t|^2]` when
//! that is set), and one reverse sweep gives `dJ/dtheta`.
//!
//! The planner builds the one propagator its [`PropagationConfig`] names
//! (the unscented transform, the policy's exact moments followed by the UT
//! model stage in the state or in the model's input space, or moment
//! matching; module `propagators`) and runs the horizon through the one
//! rollout loop [`ut::rollout_with`], which checks every predicted belief,
//! applies the counted minimal repair where the propagator allows it and
//! charges the actions. Moment matching works in the *scaled* state `x' = c
//! x` ([`Features::state_scaling`]), where the features are exactly `mm`'s
//! `[x'_others, sin, cos]`: the SE-GP is re-expressed for targets `c *
//! Delta` (`sf2`, `sn2` and the prior mean scaled by `c^2`, `c^2`, `c`: the
//! same posterior in the new units), the policy is used as it is, and every
//! belief is mapped back to `x` (`m / c`, `S / (c c^T)`) for the reward and
//! the reported trajectory.

use ad_core::optim::{Control, Progress};
use ad_core::{AdError, Mat, Tape, Var};
use policies::{AnyPolicy, Leaf, Policy, PolicyVars};
use std::cell::{Cell, OnceCell};

use ut::{Belief, Propagate, Reward, UtError};

use crate::config::{ModelStage, PlanningConfig, PolicyStage, PropagationConfig, RewardFeatures};
use crate::features::Features;
use crate::model::DynamicsModel;
use crate::propagators::{
    ExactPolicyStep, FeatureSpaceStep, MomentMatchingStep, PlanReward, PointDraws, SigmaPointStep,
};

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
    /// The best predicted `J` (`None` when no start evaluated it: every
    /// start failed at its first evaluation, and the policy is the one the
    /// optimisation started from).
    pub predicted_return: Option<f64>,
    /// Optimiser iterations (all restarts).
    pub iterations: usize,
    /// Which start won (0: the warm start from the current policy).
    pub best_start: usize,
    /// Why the winning optimisation stopped.
    pub stop: String,
    /// Predicted covariances that needed the minimal repair of
    /// [`crate::MmPropagationConfig::repair_tolerance`] during the optimisation
    /// (always 0 with the unscented transform).
    pub repairs: usize,
    /// The starts cut short by a failed evaluation of the objective (a
    /// covariance indefinite beyond its repair, a factorisation that fails
    /// under the jitter policy, a non-finite value), each as `start k:
    /// <error>`. A cut start offers the best iterate it evaluated; the
    /// optimisation goes on with the other starts.
    pub failures: Vec<String>,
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
    /// Base seed of the rotations of turned model-stage points
    /// ([`crate::UnscentedPoints::rotate`]) and of random point sets.
    rotation_seed: u64,
}

/// A failure of the objective, kept apart from optimiser errors; each
/// crate's error keeps its own type.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObjectiveError {
    /// From the tape or the optimiser.
    #[error(transparent)]
    Ad(#[from] AdError),
    /// From the unscented transform or the rollout's checks.
    #[error(transparent)]
    Ut(#[from] UtError),
    /// From moment matching.
    #[error(transparent)]
    Mm(#[from] mm::MmError),
    /// From the policy.
    #[error(transparent)]
    Policy(#[from] policies::PolicyError),
    /// The Gaussian over the model inputs `[z, u]` is indefinite beyond
    /// `propagation.model_stage.repair_tolerance` (NaN eigenvalues: the
    /// eigensolver did not converge).
    #[error(
        "the Gaussian over the model inputs [z, u] is not positive semi-definite beyond \
         propagation.model_stage.repair_tolerance (smallest eigenvalue {min:e}, largest {max:e})"
    )]
    IndefiniteModelInputs {
        /// Smallest eigenvalue.
        min: f64,
        /// Largest eigenvalue.
        max: f64,
    },
    /// `planning.horizon` is not set: the planner was given a config that
    /// [`crate::RunConfig::resolve`] has not filled in (a learner's config
    /// always has it).
    #[error("planning.horizon is not set: RunConfig::resolve fills it in from task.episode_steps")]
    UnresolvedHorizon,
    /// Any error raised while computing step `step` of the predicted
    /// trajectory.
    #[error("step {step}: {source}")]
    AtStep {
        /// The step, counted from 1.
        step: usize,
        /// What went wrong.
        #[source]
        source: Box<ObjectiveError>,
    },
}

impl ut::AtStep for ObjectiveError {
    fn at_step(self, step: usize) -> Self {
        match self {
            ObjectiveError::Ut(e) => ObjectiveError::Ut(e.at_step(step)),
            ObjectiveError::Mm(e) => ObjectiveError::Mm(e.at_step(step)),
            e @ ObjectiveError::AtStep { .. } => e,
            e => ObjectiveError::AtStep {
                step,
                source: Box::new(e),
            },
        }
    }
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
    /// model stage's points ([`crate::UnscentedPoints::rotate`]; default 0).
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

    /// The SE-GP of the run in scaled-state units (module docs).
    fn mm_model(&self) -> Result<&mm::SeGpModel, ObjectiveError> {
        if let Some(m) = self.mm_model.get() {
            return Ok(m);
        }
        let DynamicsModel::SeGp(gp) = self.model else {
            return Err(mm::MmError::Unsupported {
                what: "a deep-kernel model (moment matching needs the SE-GP model)".into(),
            }
            .into());
        };
        let raw = mm::SeGpModel::try_from(gp)?;
        let c = self.features.state_scaling();
        let y = Mat::from_fn(raw.len(), raw.num_outputs(), |i, a| raw.targets()[(i, a)] * c[a]);
        let sf2: Vec<f64> = raw.signal_variance().iter().zip(&c).map(|(v, c)| v * c * c).collect();
        let sn2: Vec<f64> = raw.noise_variance().iter().zip(&c).map(|(v, c)| v * c * c).collect();
        let mean: Vec<f64> = raw.prior_mean().iter().zip(&c).map(|(v, c)| v * c).collect();
        let scaled = mm::SeGpModel::with_prior_mean(raw.inputs(), y.as_ref(), raw.lengthscales(), &sf2, &sn2, &mean)?;
        Ok(self.mm_model.get_or_init(|| scaled))
    }

    /// The one propagator the configuration names, for `policy` with
    /// `vars` on `tape`: the policy reading the state with `reading_noise`
    /// (the tape constant `R`) or, with `None`, the state itself. `draw`
    /// turns or draws the model stage's points (see [`Self::rollout`]).
    fn propagator<'p>(
        &'p self,
        tape: &mut Tape,
        policy: &'p AnyPolicy,
        vars: &'p PolicyVars,
        draw: Option<u64>,
        reading_noise: Option<Var>,
    ) -> Result<Box<dyn Propagate<Error = ObjectiveError> + 'p>, ObjectiveError> {
        let u = match self.propagation {
            PropagationConfig::MomentMatching(config) => {
                let mmc = mm::MmConfig {
                    angles: self.features.angles().to_vec(),
                    psd_tolerance: config.psd_tolerance,
                    ..mm::MmConfig::default()
                };
                let propagator = mm::MmPropagator::build(tape, self.mm_model()?, policy, vars, &mmc)?;
                return Ok(Box::new(MomentMatchingStep::new(
                    tape,
                    propagator,
                    self.features.state_scaling(),
                )));
            }
            PropagationConfig::Ut(u) => u,
        };
        let d = self.features.state_dim();
        let f = policy.action_dim();
        let step = u.step_config();
        let points = u.model_stage.points();
        let draws = |dim| PointDraws {
            seed: self.rotation_seed,
            draw,
            points: points.point_set(),
            dim,
        };
        let costly = self.planning.action_cost > 0.0;
        Ok(match (u.policy_stage, u.model_stage) {
            (PolicyStage::Exact {}, ModelStage::Features(stage)) => Box::new(FeatureSpaceStep {
                step,
                repair_tolerance: stage.repair_tolerance,
                psd_tolerance: self.planning.rollout.psd_tolerance,
                features: self.features,
                model: self.model,
                policy: mm::MmPolicy::from_any(policy, vars)?,
                repairs: &self.repairs,
                draws: draws(self.features.dim() + f),
            }),
            (PolicyStage::Exact {}, ModelStage::State(_)) => Box::new(ExactPolicyStep {
                step,
                features: self.features,
                model: self.model,
                policy: mm::MmPolicy::from_any(policy, vars)?,
                reading_noise,
                charge_on_state: costly.then_some(self.planning.charge_on_state()),
                draws: draws(d + f),
            }),
            (stage, _) => Box::new(SigmaPointStep {
                step,
                features: self.features,
                model: self.model,
                policy,
                vars,
                draws: draws(if stage == (PolicyStage::InModelStage {}) {
                    d
                } else {
                    d + f
                }),
            }),
        })
    }

    /// `R = diag(planning.reading_noise.variances)` on the tape, or `None`
    /// when the policy reads the state itself.
    fn reading_noise(&self, tape: &mut Tape) -> Option<Var> {
        let r = self.planning.reading_variances();
        (!r.is_empty()).then(|| tape.constant(Mat::from_fn(r.len(), r.len(), |i, j| if i == j { r[i] } else { 0.0 })))
    }

    /// Records the `T`-step prediction of `policy` (with `vars` on `tape`)
    /// through the one propagator of the configuration and the one rollout
    /// loop ([`ut::rollout_with`]), and returns it (beliefs `x_0..x_T` in
    /// observation coordinates, `J` as its total). `draw = Some(k)` turns
    /// the model stage's points by the rotations of evaluation `k`
    /// ([`crate::UnscentedPoints::rotate`]) or draws a random point set for
    /// it ([`crate::StagePoints::RandomSymmetric`]; with `None` a random set
    /// takes draw 0, the same at every call).
    fn rollout(
        &self,
        tape: &mut Tape,
        policy: &AnyPolicy,
        vars: &PolicyVars,
        draw: Option<u64>,
    ) -> Result<ut::TapeRollout, ObjectiveError> {
        let (reward_mode, repair) = match self.propagation {
            PropagationConfig::Ut(u) => (u.reward_features, None),
            PropagationConfig::MomentMatching(m) => (RewardFeatures::Exact {}, Some(m.repair_tolerance)),
        };
        let reward = PlanReward::new(self.reward, self.features, reward_mode);
        let options = ut::RolloutOptions {
            psd_tolerance: self.planning.rollout.psd_tolerance,
            reward_variance: false,
            action_cost: self.planning.action_cost,
            repair_tolerance: repair,
            ..ut::RolloutOptions::default()
        };
        let reading_noise = match self.propagation {
            PropagationConfig::Ut(_) => self.reading_noise(tape),
            PropagationConfig::MomentMatching(_) => None,
        };
        let moments = |t: &mut Tape, b: &Belief| reward.moments(t, b);
        let init = self.initial_belief(tape)?;
        let propagator = self.propagator(tape, policy, vars, draw, reading_noise)?;
        let horizon = self.planning.horizon.ok_or(ObjectiveError::UnresolvedHorizon)?;
        let out = ut::rollout_with(tape, &*propagator, &init, horizon, moments, &options)?;
        self.repairs.set(self.repairs.get() + out.repairs);
        Ok(out)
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
    /// them when [`crate::UnscentedPoints::rotate`] is on (evaluations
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
        let total = self.rollout(tape, policy, &vars, draw)?.total;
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
        let traj = self.rollout(tape, policy, &vars, None)?.trajectory;
        let out = PredictedTrajectory {
            means: traj
                .means
                .iter()
                .map(|m| (0..m.ncols()).map(|j| m[(0, j)]).collect())
                .collect(),
            covs: traj.covs,
            rewards: traj.reward_means,
            condition_numbers: traj.condition_numbers,
        };
        Ok(out)
    }

    /// Maximises `J` over the policy parameters from the current policy and
    /// from each policy in `restarts`; leaves the best in `policy`.
    /// `observer(start, progress)` sees every optimiser iteration. With
    /// [`crate::UnscentedPoints::rotate`] every evaluation turns the
    /// points afresh, with a random point set it draws them afresh (Adam
    /// keeps the iterate of the best value it saw under its draw), and the
    /// starts are compared by `J` with the unturned points (a random set's
    /// draw 0).
    ///
    /// Numerical trouble does not end the optimisation: a start whose
    /// objective fails to evaluate stops there as at a non-finite value
    /// (the optimiser keeps the best point it saw), the failure is listed
    /// in [`PlanReport::failures`], and the other starts go on; when no
    /// start evaluated anything the policy is left as it was. The config was checked before the run, so what
    /// fails here is the numerics of one prediction, not the input.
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
        let mut failures = Vec::new();
        for (k, x0) in starts.iter().enumerate() {
            let fixed: &AnyPolicy = policy;
            // The first failed evaluation of this start. The optimiser sees
            // it as a non-finite value, which both optimisers already take
            // as the end of the start with the best point kept (at the
            // first evaluation: an error, and the start has nothing).
            let mut failure: Option<ObjectiveError> = None;
            // Minimise -J.
            let f = |theta: &[f64], g: &mut [f64]| -> Result<f64, ObjectiveError> {
                let draw = rotate.then(|| {
                    draws += 1;
                    draws
                });
                match self.objective_turned(tape, fixed, theta, Some(&mut *g), draw) {
                    Ok(j) => {
                        g.iter_mut().for_each(|v| *v = -*v);
                        Ok(-j)
                    }
                    Err(e) => {
                        failure.get_or_insert(e);
                        Ok(f64::NAN)
                    }
                }
            };
            let obs = |p: &Progress| observer(k, &Progress { value: -p.value, ..*p });
            let outcome = self.planning.optimiser.minimize_observed(f, x0, obs);
            let report = match (outcome, failure) {
                (Ok(report), None) => report,
                (Ok(report), Some(e)) => {
                    failures.push(format!("start {k}: {e}"));
                    report
                }
                // Failed at its first evaluation (the objective's error is
                // the cause), or the optimiser's own error.
                (Err(e), first) => {
                    failures.push(format!(
                        "start {k}: {}",
                        first.map_or_else(|| e.to_string(), |f| f.to_string())
                    ));
                    continue;
                }
            };
            iterations += report.iterations;
            let j = if rotate {
                match self.objective(tape, fixed, &report.x, None) {
                    Ok(j) => j,
                    Err(e) => {
                        failures.push(format!("start {k}, its result without the turned points: {e}"));
                        continue;
                    }
                }
            } else {
                -report.value
            };
            if best.as_ref().is_none_or(|(bj, ..)| j > *bj) {
                best = Some((j, report.x, k, report.stop.to_string()));
            }
        }
        let Some((j, theta, best_start, stop)) = best else {
            return Ok(PlanReport {
                predicted_return: None,
                iterations,
                best_start: 0,
                stop: "every start failed: the policy is the one the optimisation started from".into(),
                repairs: self.repairs.get(),
                failures,
            });
        };
        policy.set_params(&theta)?;
        Ok(PlanReport {
            predicted_return: Some(j),
            iterations,
            best_start,
            stop,
            repairs: self.repairs.get(),
            failures,
        })
    }
}
