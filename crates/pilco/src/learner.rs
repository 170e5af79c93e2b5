//! The outer loop (PILCO's Algorithm 2, thesis Algorithm 5):
//!
//! 1. `J` random-action trials on the system (iteration 0);
//! 2. then, per iteration: train the dynamics model on every transition so
//!    far, optimise the policy through the predicted belief, run it on the
//!    system for one trial and append the data;
//!
//! until the iteration budget is spent (or, if asked, the task is solved).
//! After every iteration the run directory (if any) receives the data, the
//! policy, the model and the metrics, each written atomically, and a
//! `state.json` saying which iteration comes next: [`Learner::resume`]
//! continues from there and, because every random draw is derived from the
//! base seed and the iteration number, reproduces the uninterrupted run.

use std::time::Instant;

use ad_core::Tape;
use ad_core::optim::{Control, Progress};
use envs::{Env, derive_seed};
use policies::{AnyPolicy, Policy};
use serde::{Deserialize, Serialize};

use crate::config::{PlanningConfig, RunConfig};
use crate::error::{PilcoError, Result, Stage};
use crate::features::Features;
use crate::metrics::IterationMetrics;
use crate::model::{DynamicsModel, ModelProgress};
use crate::planner::{PlanReport, Planner, PredictedTrajectory};
use crate::run_dir::RunDir;
use crate::success::succeeded;
use crate::tensorboard::EventWriter;

/// Seed streams, so that no two uses of the base seed collide.
mod stream {
    pub const RANDOM_TRIAL: u64 = 1_000;
    pub const EPISODE: u64 = 2_000;
    pub const MODEL: u64 = 3_000;
    pub const POLICY_INIT: u64 = 4_000;
    pub const RESTART: u64 = 5_000;
    pub const ROTATION: u64 = 6_000;
}

/// What the loop reports while it runs (libraries do not print).
#[derive(Debug)]
pub enum Event<'a> {
    /// A stage of an iteration begins.
    Stage {
        /// The iteration.
        iteration: usize,
        /// The stage.
        stage: Stage,
    },
    /// One optimiser iteration of the policy (predicted `J` in `progress.value`).
    PolicyProgress {
        /// The learning iteration.
        iteration: usize,
        /// Which start (0 is the warm start).
        start: usize,
        /// Optimiser progress.
        progress: &'a Progress,
    },
    /// An iteration finished; its files are written.
    Iteration(&'a IterationMetrics),
}

/// `state.json`: where a resumed run picks up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoopState {
    next_iteration: usize,
}

/// A model-training observer the learner keeps (thread-safe, owned).
type SharedModelObserver = Box<dyn Fn(&ModelProgress) + Send + Sync>;

/// A learning run.
pub struct Learner {
    config: RunConfig,
    env: Box<dyn Env>,
    features: Features,
    reward: ut::Reward,
    policy: AnyPolicy,
    trials: Vec<envs::Trajectory>,
    metrics: Vec<IterationMetrics>,
    model: Option<DynamicsModel>,
    next_iteration: usize,
    run_dir: Option<RunDir>,
    tape: Tape,
    model_observer: Option<SharedModelObserver>,
    /// The TensorBoard event file (`logging.tensorboard`, with a run directory).
    events: Option<EventWriter>,
}

impl std::fmt::Debug for Learner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Learner")
            .field("next_iteration", &self.next_iteration)
            .field("trials", &self.trials.len())
            .finish()
    }
}

impl Learner {
    /// A new run of `config`, writing to `run_dir` if given (the resolved
    /// config is written there at once, with the values derived from the
    /// system filled in: the success test and, when left out, the planning
    /// belief, [`RunConfig::resolve`]).
    pub fn new(mut config: RunConfig, run_dir: Option<RunDir>) -> Result<Self> {
        config.validate()?;
        config.task.success = Some(config.success_test());
        let mut env = config.env.build()?;
        config.resolve(env.as_mut())?;
        let d = env.obs_dim();
        let features = Features::new(d, &config.features.angles, &config.features.scale);
        let reward = config.reward.build()?;
        let policy = initial_policy(
            &config,
            &features,
            env.as_ref(),
            derive_seed(config.seed, stream::POLICY_INIT),
        )?;
        let learner = Self {
            config,
            env,
            features,
            reward,
            policy,
            trials: Vec::new(),
            metrics: Vec::new(),
            model: None,
            next_iteration: 0,
            run_dir: None,
            tape: Tape::new(),
            model_observer: None,
            events: None,
        };
        match run_dir {
            Some(dir) => learner.with_run_dir(dir),
            None => Ok(learner),
        }
    }

    /// This run, writing to `dir` from now on: its resolved config is
    /// written there at once. A program that makes the learner first and
    /// the directory after it writes nothing for a config that cannot run.
    pub fn with_run_dir(mut self, dir: RunDir) -> Result<Self> {
        dir.write_atomic("config.toml", self.config.to_toml()?.as_bytes())?;
        self.attach(dir)?;
        Ok(self)
    }

    /// Writes to `dir` from now on, with a new event file when the config
    /// logs to TensorBoard.
    fn attach(&mut self, dir: RunDir) -> Result<()> {
        if self.config.logging.tensorboard {
            self.events = Some(EventWriter::create(dir.path())?);
        }
        self.run_dir = Some(dir);
        Ok(())
    }

    /// Continues the run in `dir` from its last completed iteration.
    pub fn resume(dir: RunDir) -> Result<Self> {
        let text = dir.read_text("config.toml")?;
        let config = RunConfig::from_toml(&text, &dir.file("config.toml").display().to_string())?;
        let mut learner = Self::new(config, None)?;
        if dir.file("state.json").exists() {
            let state: LoopState = dir.read_json("state.json")?;
            learner.next_iteration = state.next_iteration;
            learner.trials = dir.read_json("data.json")?;
            learner.metrics = dir.read_json("metrics.json")?;
            let policy_text = dir.read_text("policy.json")?;
            learner.policy = AnyPolicy::from_json(&policy_text).map_err(|e| PilcoError::CorruptFile {
                path: dir.file("policy.json"),
                message: e.to_string(),
            })?;
            if learner.metrics.len() != learner.next_iteration {
                return Err(PilcoError::CorruptFile {
                    path: dir.file("state.json"),
                    message: format!(
                        "says {} iterations are done but metrics.json holds {}",
                        learner.next_iteration,
                        learner.metrics.len()
                    ),
                });
            }
            // The model the current policy was optimised with.
            if learner.next_iteration >= 2 {
                let name = format!("model_{:03}.json", learner.next_iteration - 1);
                let text = dir.read_text(&name)?;
                let model =
                    DynamicsModel::from_json(&learner.config.model, &text).map_err(|e| PilcoError::CorruptFile {
                        path: dir.file(&name),
                        message: e.to_string(),
                    })?;
                learner.model = Some(model);
            }
        }
        learner.attach(dir)?;
        Ok(learner)
    }

    /// The config of the run.
    pub fn config(&self) -> &RunConfig {
        &self.config
    }

    /// The metrics of the iterations done so far.
    pub fn metrics(&self) -> &[IterationMetrics] {
        &self.metrics
    }

    /// The current policy.
    pub fn policy(&self) -> &AnyPolicy {
        &self.policy
    }

    /// Every trial so far, random ones first.
    pub fn trials(&self) -> &[envs::Trajectory] {
        &self.trials
    }

    /// The last trained model (in a resumed run: the one saved by the last
    /// iteration), if any.
    pub fn model(&self) -> Option<&DynamicsModel> {
        self.model.as_ref()
    }

    /// [`model`](Self::model), or the evaluation error that names its
    /// absence (for what needs a model: predictions, the observation
    /// filter).
    pub fn trained_model(&self) -> Result<&DynamicsModel> {
        self.model.as_ref().ok_or_else(|| {
            PilcoError::at(
                self.metrics.len(),
                Stage::Evaluation,
                "the run has no trained model yet (run at least one learning iteration)",
            )
        })
    }

    /// Shows every model-training step to `observer` (from the training
    /// threads; the loop's own [`Event`] observer is not thread-safe, so
    /// model progress has this separate channel). Replaces any earlier one.
    pub fn set_model_observer(&mut self, observer: impl Fn(&ModelProgress) + Send + Sync + 'static) {
        self.model_observer = Some(Box::new(observer));
    }

    /// The run directory, if the run writes one.
    pub fn run_dir(&self) -> Option<&RunDir> {
        self.run_dir.as_ref()
    }

    /// The observation features.
    pub fn features(&self) -> &Features {
        &self.features
    }

    /// Whether the iteration budget is spent (or the task solved, when the
    /// config stops on success).
    pub fn finished(&self) -> bool {
        // One metrics entry per iteration done (`resume` checks it).
        self.config.task.finished(&self.metrics)
    }

    /// Runs iterations until the run is finished, or until `stop_after`
    /// iterations have been done in this call.
    pub fn run(&mut self, stop_after: Option<usize>, observer: &mut dyn FnMut(Event<'_>) -> Control) -> Result<()> {
        let mut done = 0;
        while !self.finished() && stop_after.is_none_or(|n| done < n) {
            self.iteration(observer)?;
            done += 1;
        }
        Ok(())
    }

    /// One iteration: the random trials (iteration 0) or model, policy, trial.
    pub fn iteration(&mut self, observer: &mut dyn FnMut(Event<'_>) -> Control) -> Result<&IterationMetrics> {
        let k = self.next_iteration;
        let start = Instant::now();
        let seed = self.config.seed;
        let mut model_seconds = 0.0;
        let mut policy_seconds = 0.0;
        let mut model_objective = None;
        let mut model_failure = None;
        let mut condition_number = None;
        // The policy this iteration's trial ran, when the loop went back to
        // the previous one after it.
        let mut tried = None;
        // The plan report is `None` for the random trials.
        let (trial, plan) = if k == 0 {
            observer(Event::Stage {
                iteration: 0,
                stage: Stage::Interaction,
            });
            let mut last = None;
            for j in 0..self.config.task.initial_rollouts {
                let t = envs::random_rollout(
                    self.env.as_mut(),
                    self.config.task.random_rollout_steps,
                    derive_seed(seed, stream::RANDOM_TRIAL + j as u64),
                )
                .map_err(|e| PilcoError::at(0, Stage::Interaction, e))?;
                self.trials.push(t.clone());
                last = Some(t);
            }
            let trial = last.ok_or_else(|| PilcoError::value("task.initial_rollouts", "must be at least 1"))?;
            (trial, None)
        } else {
            observer(Event::Stage {
                iteration: k,
                stage: Stage::ModelTraining,
            });
            let t0 = Instant::now();
            let (x, y) = self
                .training_data()
                .map_err(|e| PilcoError::at(k, Stage::ModelTraining, e))?;
            let silent = |_: &ModelProgress| {};
            let observe: &(dyn Fn(&ModelProgress) + Sync) = match &self.model_observer {
                Some(o) => o.as_ref(),
                None => &silent,
            };
            let trained = DynamicsModel::train_observed(
                &self.config.model,
                &x,
                &y,
                derive_seed(seed, stream::MODEL + k as u64),
                observe,
            );
            model_seconds = t0.elapsed().as_secs_f64();
            // The config was checked before the run began, so a training
            // that fails is numerical trouble (a factorisation beyond the
            // jitter policy, a non-finite objective): the run goes on with
            // the previous model, or without optimising the policy when
            // there is none yet, and the metrics say why.
            let model = match trained {
                Ok((model, report)) => {
                    model_objective = Some(report.objectives.iter().sum());
                    Some(model)
                }
                Err(e) => {
                    model_failure = Some(e.to_string());
                    self.model.take()
                }
            };
            // Kept only when the loop may go back to it.
            let previous = self.config.task.keep_successful_policy.then(|| self.policy.clone());
            let report = match model {
                Some(model) => {
                    observer(Event::Stage {
                        iteration: k,
                        stage: Stage::PolicyOptimisation,
                    });
                    let t1 = Instant::now();
                    let report = self.optimise_policy(&model, k, observer)?;
                    policy_seconds = t1.elapsed().as_secs_f64();
                    // The prediction of the policy about to run, for its
                    // conditioning (a failed prediction is no reason to
                    // stop: the metric is left out).
                    condition_number = self.predict(&model).ok().and_then(|p| {
                        p.condition_numbers
                            .into_iter()
                            .filter(|c| c.is_finite())
                            .reduce(f64::max)
                    });
                    self.model = Some(model);
                    Some(report)
                }
                None => None,
            };
            observer(Event::Stage {
                iteration: k,
                stage: Stage::Interaction,
            });
            let trial = self
                .run_policy(
                    derive_seed(seed, stream::EPISODE + k as u64),
                    self.config.task.episode_steps,
                )
                .map_err(|e| PilcoError::at(k, Stage::Interaction, e))?;
            self.trials.push(trial.clone());
            if let Some(previous) = previous.filter(|_| self.keeps_previous_policy(&trial)) {
                tried = Some(std::mem::replace(&mut self.policy, previous));
            }
            (trial, report)
        };
        let steps: usize = self.trials.iter().map(|t| t.len()).sum();
        let metrics = IterationMetrics {
            iteration: k,
            trials: self.trials.len(),
            random_trials: self.config.task.initial_rollouts,
            data_size: steps,
            interaction_steps: steps,
            interaction_seconds: steps as f64 * self.env.dt(),
            real_return: trial.total_reward(),
            predicted_return: plan.as_ref().and_then(|p| p.predicted_return),
            success: k > 0 && succeeded(&self.config.success_test(), &trial),
            model_seconds,
            policy_seconds,
            seconds: start.elapsed().as_secs_f64(),
            covariance_repairs: plan.as_ref().map_or(0, |p| p.repairs),
            policy_iterations: plan.as_ref().map_or(0, |p| p.iterations),
            policy_best_start: plan.as_ref().map(|p| p.best_start),
            kept_previous_policy: tried.is_some(),
            policy_failures: plan.as_ref().map(|p| p.failures.clone()).unwrap_or_default(),
            policy_stop: plan.map(|p| p.stop).unwrap_or_default(),
            model_objective,
            condition_number,
            model_failure,
        };
        self.log_iteration(&metrics)?;
        self.metrics.push(metrics);
        self.next_iteration = k + 1;
        self.save(k, tried.as_ref())?;
        let last = self
            .metrics
            .last()
            .ok_or_else(|| PilcoError::at(k, Stage::Interaction, "no metrics"))?;
        observer(Event::Iteration(last));
        Ok(last)
    }

    /// An iteration's scalars in the event file, if there is one.
    fn log_iteration(&mut self, m: &IterationMetrics) -> Result<()> {
        let Some(w) = self.events.as_mut() else { return Ok(()) };
        let step = m.iteration as i64;
        let optional = [
            ("return/predicted", m.predicted_return),
            ("model/objective", m.model_objective),
            ("covariance/condition_number", m.condition_number),
        ];
        w.scalar("return/real", step, m.real_return)?;
        for (tag, v) in optional {
            if let Some(v) = v {
                w.scalar(tag, step, v)?;
            }
        }
        w.scalar("success", step, f64::from(u8::from(m.success)))?;
        w.scalar("data/size", step, m.data_size as f64)?;
        w.scalar("covariance/repairs", step, m.covariance_repairs as f64)?;
        w.scalar("policy/iterations", step, m.policy_iterations as f64)?;
        w.scalar("time/iteration_seconds", step, m.seconds)?;
        w.flush()
    }

    /// Model inputs `[z(x), u]` and targets `Delta` from every trial.
    pub fn training_data(&self) -> Result<(ad_core::Mat<f64>, ad_core::Mat<f64>)> {
        training_data(&self.features, &self.trials)
    }

    /// The planner for a model.
    pub fn planner<'a>(&'a self, model: &'a DynamicsModel) -> Planner<'a> {
        self.planner_with(&self.config.planning, model)
    }

    /// [`planner`](Self::planner) with other planning settings.
    fn planner_with<'a>(&'a self, planning: &'a PlanningConfig, model: &'a DynamicsModel) -> Planner<'a> {
        Planner::new(planning, &self.config.propagation, &self.features, &self.reward, model)
    }

    /// The predicted trajectory of the current policy under `model`, the
    /// policy reading the state itself as in the real trials (a noisy
    /// reading, [`PlanningConfig::reading_noise`], shapes the
    /// optimisation only; [`PlanningConfig::reading_the_state`]).
    pub fn predict(&mut self, model: &DynamicsModel) -> Result<PredictedTrajectory> {
        let mut tape = std::mem::take(&mut self.tape);
        let planning = self.config.planning.reading_the_state();
        let out = self.planner_with(&planning, model).predict(&mut tape, &self.policy);
        self.tape = tape;
        out.map_err(|e| PilcoError::at(self.next_iteration, Stage::Evaluation, e))
    }

    fn optimise_policy(
        &mut self,
        model: &DynamicsModel,
        k: usize,
        observer: &mut dyn FnMut(Event<'_>) -> Control,
    ) -> Result<PlanReport> {
        let restarts: Vec<Vec<f64>> = (0..self.config.planning.restarts)
            .map(|r| {
                initial_policy(
                    &self.config,
                    &self.features,
                    self.env.as_ref(),
                    derive_seed(self.config.seed, stream::RESTART + (k * 100 + r) as u64),
                )
                .map(|p| p.params())
            })
            .collect::<Result<_>>()?;
        let mut tape = std::mem::take(&mut self.tape);
        let mut policy = self.policy.clone();
        let solved = self.metrics.iter().any(|m| m.success);
        let planning = self.config.planning.for_phase(solved);
        // Every optimiser step's objective, one series per iteration (the
        // starts one after another).
        let mut events = self.events.take();
        let tag = format!("policy/objective_iteration_{k:03}");
        let mut step = 0i64;
        let mut log_error = None;
        let result = self
            .planner_with(&planning, model)
            .with_rotation_seed(derive_seed(self.config.seed, stream::ROTATION + k as u64))
            .optimise(&mut tape, &mut policy, &restarts, |start, progress| {
                if let Some(w) = events.as_mut()
                    && let Err(e) = w.scalar(&tag, step, progress.value)
                {
                    log_error.get_or_insert(e);
                }
                step += 1;
                observer(Event::PolicyProgress {
                    iteration: k,
                    start,
                    progress,
                })
            });
        self.events = events;
        self.tape = tape;
        if let Some(e) = log_error {
            return Err(e);
        }
        let report = result.map_err(|e| PilcoError::at(k, Stage::PolicyOptimisation, e))?;
        self.policy = policy;
        Ok(report)
    }

    /// Runs the current policy on the system for one trial.
    pub fn run_policy(&mut self, seed: u64, steps: usize) -> std::result::Result<envs::Trajectory, PilcoError> {
        run_policy_on(self.env.as_mut(), &self.policy, &self.features, seed, steps)
    }

    /// Whether, after `trial` (just run by a newly optimised policy), the
    /// loop goes back to the previous policy: asked for, an earlier trial
    /// succeeded (so the previous policy is one that did), and this one failed.
    fn keeps_previous_policy(&self, trial: &envs::Trajectory) -> bool {
        let task = &self.config.task;
        task.keep_successful_policy
            && self.metrics.iter().any(|m| m.success)
            && !succeeded(&self.config.success_test(), trial)
    }

    /// Writes iteration `k`'s files: `policy.json` is the policy the loop
    /// carries on with, `policy_{k}.json` the one trial `k` ran (`tried`
    /// when the loop went back to the previous policy after it).
    fn save(&self, k: usize, tried: Option<&AnyPolicy>) -> Result<()> {
        let Some(dir) = &self.run_dir else { return Ok(()) };
        dir.write_json("data.json", &self.trials)?;
        let policy = self.policy.to_json()?;
        dir.write_atomic("policy.json", policy.as_bytes())?;
        let ran = match tried {
            Some(p) => p.to_json()?,
            None => policy,
        };
        dir.write_atomic(&format!("policy_{k:03}.json"), ran.as_bytes())?;
        if let Some(m) = self.model.as_ref().filter(|_| k > 0) {
            dir.write_atomic(&format!("model_{k:03}.json"), m.to_json()?.as_bytes())?;
        }
        dir.write_json("metrics.json", &self.metrics)?;
        dir.write_atomic("metrics.csv", IterationMetrics::to_csv(&self.metrics).as_bytes())?;
        // Last, so that a crash before it re-runs the whole iteration.
        dir.write_json(
            "state.json",
            &LoopState {
                next_iteration: self.next_iteration,
            },
        )
    }
}

/// Model inputs `[z(x), u]` (the observations through `features`) and
/// targets `Delta` of every transition of `trials`, trial after trial.
pub fn training_data(
    features: &Features,
    trials: &[envs::Trajectory],
) -> Result<(ad_core::Mat<f64>, ad_core::Mat<f64>)> {
    let set = envs::training_pairs(trials)?;
    let x = features.model_inputs(&set.inputs);
    let y = ad_core::Mat::from_fn(set.targets.rows, set.targets.cols, |i, j| {
        set.targets.data[i * set.targets.cols + j]
    });
    Ok((x, y))
}

/// Slack of [`run_policy_on`]'s clip, relative to a bound's size: a stored
/// state rounded to `f32` may lie this little beyond its `f64` bound
/// (mountain car's `float32(-1.2)`), and is no reading to correct.
const READING_SLACK: f64 = 1e-6;

/// Runs `policy` on `env` (a trial of `steps` steps from the reset of
/// `seed`), feeding it the features of each observation. A reading beyond
/// the system's own observation box
/// ([`Env::system_observation_bounds`]), which only a disturbed
/// observation gives, is clipped to the box first: the policy never acts
/// on a reading the system cannot give. An undisturbed trial is unchanged
/// by it.
pub fn run_policy_on(
    env: &mut dyn Env,
    policy: &AnyPolicy,
    features: &Features,
    seed: u64,
    steps: usize,
) -> Result<envs::Trajectory> {
    let mut z = Vec::with_capacity(features.dim());
    let mut failure = None;
    let slack = |v: f64| READING_SLACK * v.abs().max(1.0);
    let bounds: Option<Vec<(f64, f64)>> = env.system_observation_bounds().map(|b| {
        b.low
            .iter()
            .zip(b.high)
            .map(|(&lo, &hi)| (lo - slack(lo), hi + slack(hi)))
            .collect()
    });
    let mut reading = Vec::with_capacity(env.obs_dim());
    let mut act = |obs: &[f64], u: &mut [f64]| {
        let obs = match &bounds {
            Some(b) => {
                reading.clear();
                reading.extend(obs.iter().zip(b).map(|(&o, &(lo, hi))| o.clamp(lo, hi)));
                &reading[..]
            }
            None => obs,
        };
        features.apply(obs, &mut z);
        if let Err(e) = policy.act(&z, u) {
            failure.get_or_insert(e);
            u.fill(0.0);
        }
    };
    let trial = envs::rollout(env, &mut act, steps, seed)?;
    if let Some(e) = failure {
        return Err(PilcoError::Policy(e));
    }
    Ok(trial)
}

/// A freshly initialised policy for this config (centres from the initial
/// belief, mapped to feature space).
fn initial_policy(config: &RunConfig, features: &Features, env: &dyn Env, seed: u64) -> Result<AnyPolicy> {
    let (mean, _) = feature_belief(config, features)?;
    let spread = config.features.centre_spread;
    let dist = policies::StateDistribution::diagonal(mean.clone(), &vec![spread * spread; mean.len()])?;
    let bounds = env.action_bounds();
    // Symmetric limits: the largest magnitude of each bound.
    let a_max: Vec<f64> = bounds
        .low
        .iter()
        .zip(bounds.high)
        .map(|(l, h)| l.abs().max(h.abs()))
        .collect();
    Ok(config.policy.build(&a_max, &dist, seed)?)
}

/// The initial belief in feature coordinates (by the unscented transform
/// when there are angles).
fn feature_belief(config: &RunConfig, features: &Features) -> Result<(Vec<f64>, ad_core::Mat<f64>)> {
    let p = &config.planning;
    let d = p.initial_mean.len();
    let m0 = ad_core::Mat::from_fn(1, d, |_, j| p.initial_mean[j]);
    let s0 = ad_core::Mat::from_fn(d, d, |i, j| p.initial_cov[i][j]);
    if features.is_identity() {
        return Ok((p.initial_mean.clone(), s0));
    }
    let mut tape = Tape::new();
    let b = ut::Belief::constant(&mut tape, m0.as_ref(), s0.as_ref())?;
    let tr = ut::unscented_transform(&mut tape, b.mean, b.cov, &ut::UtParams::default(), |t, pts| {
        Ok(features.on_tape(t, pts)?)
    })?;
    let m = tape.value(tr.mean)?;
    let mean = (0..m.ncols()).map(|j| m[(0, j)]).collect();
    Ok((mean, tape.value(tr.cov)?.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ad_core::optim::OptimizerConfig;

    /// A small mountain-car run whose learned trials (3 decisions, 15
    /// system steps from the valley) cannot reach the goal.
    fn short_trials(keep: bool) -> RunConfig {
        let mut c = RunConfig {
            seed: 3,
            ..RunConfig::mountain_car_dkl()
        };
        c.task.iterations = 1;
        c.task.random_rollout_steps = 20;
        c.task.episode_steps = 3;
        c.task.keep_successful_policy = keep;
        c.planning.horizon = Some(4);
        if let OptimizerConfig::Adam(a) = &mut c.planning.optimiser {
            a.max_iters = 5;
        }
        c
    }

    /// Runs the random trial, pretends it succeeded, then one learned
    /// iteration; returns the policies before and after it and the learner.
    fn after_a_failure_following_a_success(keep: bool, dir: &std::path::Path) -> (AnyPolicy, Learner) {
        let run_dir = RunDir::create(dir).expect("run dir");
        let mut learner = Learner::new(short_trials(keep), Some(run_dir)).expect("learner");
        learner.iteration(&mut |_| Control::Continue).expect("random trial");
        learner.metrics[0].success = true;
        let before = learner.policy().clone();
        let m = learner.iteration(&mut |_| Control::Continue).expect("learned trial");
        assert!(!m.success, "a 3-decision trial cannot reach the goal");
        (before, learner)
    }

    #[test]
    fn a_failed_trial_after_a_success_goes_back_to_the_policy_that_succeeded() {
        let dir = tempfile::tempdir().unwrap();
        let (before, learner) = after_a_failure_following_a_success(true, dir.path());
        assert!(learner.metrics()[1].kept_previous_policy);
        assert_eq!(learner.policy(), &before);
        // policy.json carries on with the kept policy (a resumed run does
        // too); policy_001.json is the one trial 1 ran.
        let file = |name: &str| AnyPolicy::from_json(&std::fs::read_to_string(dir.path().join(name)).unwrap()).unwrap();
        assert_eq!(&file("policy.json"), &before);
        assert_ne!(file("policy_001.json"), before);
        let resumed = Learner::resume(RunDir::open(dir.path()).unwrap()).unwrap();
        assert_eq!(resumed.policy(), &before);
    }

    #[test]
    fn a_model_training_that_fails_keeps_the_previous_model_and_the_run_goes_on() {
        let dir = tempfile::tempdir().unwrap();
        let mut c = short_trials(false);
        c.task.iterations = 3;
        let mut learner = Learner::new(c, Some(RunDir::create(dir.path()).unwrap())).unwrap();
        learner.iteration(&mut |_| Control::Continue).expect("random trial");
        learner
            .iteration(&mut |_| Control::Continue)
            .expect("first learned iteration");
        let trained = learner.model().expect("a model").to_json().unwrap();
        // A non-finite value in the data: every later training fails.
        learner.trials[0].actions[0][0] = f64::NAN;
        let m = learner
            .iteration(&mut |_| Control::Continue)
            .expect("the run goes on")
            .clone();
        let why = m.model_failure.as_deref().expect("the failure is recorded");
        assert!(!why.is_empty());
        assert_eq!(m.model_objective, None);
        assert!(
            m.predicted_return.is_some(),
            "the policy was optimised with the previous model"
        );
        assert_eq!(learner.model().expect("a model").to_json().unwrap(), trained);
        assert_eq!(learner.trials().len(), 3, "the trial ran");
        // With no previous model, the current policy runs again unchanged.
        let mut fresh = Learner::new(short_trials(false), None).unwrap();
        fresh.iteration(&mut |_| Control::Continue).expect("random trial");
        fresh.trials[0].actions[0][0] = f64::NAN;
        let before = fresh.policy().clone();
        let m = fresh
            .iteration(&mut |_| Control::Continue)
            .expect("the run goes on")
            .clone();
        assert!(m.model_failure.is_some());
        assert_eq!((m.predicted_return, m.policy_best_start), (None, None));
        assert_eq!(fresh.policy(), &before);
        assert!(fresh.model().is_none());
    }

    #[test]
    fn without_the_option_the_loop_keeps_the_new_policy() {
        let dir = tempfile::tempdir().unwrap();
        let (before, learner) = after_a_failure_following_a_success(false, dir.path());
        assert!(!learner.metrics()[1].kept_previous_policy);
        assert_ne!(learner.policy(), &before);
    }
}
