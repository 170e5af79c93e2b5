//! The run configuration, read from TOML with every unknown key rejected.
//!
//! Each component's own crate owns its config struct (`envs::EnvConfig`,
//! `gp::GpConfig`, `policies::PolicyConfig`, `ut::RewardConfig`,
//! `ad_core::optim::{AdamConfig, LbfgsConfig}`); this module puts them
//! together. Choices are tagged tables (`kind = ...`) whose variants carry
//! only their own settings: the UT's policy stage is sigma points with
//! their parameters or the exact moments, its model stage the state's
//! points or the feature-space points with their repair tolerance. Every
//! part has one set of defaults (its `Default`, which a left-out key or
//! table takes; [`RunConfig::default`] is all of them) and checks its own
//! values; [`RunConfig::validate`] then checks the pairings no single part
//! can see (moment matching needs an SE-GP and sine squashing, a reading
//! noise needs the exact policy stage, dimensions must agree).
//! `configs/` holds the shipped files; [`RunConfig::mountain_car_dkl`] is
//! the one `pilco run` runs without `--config`.

use serde::{Deserialize, Serialize};

use ad_core::optim::OptimizerConfig;

use crate::error::{PilcoError, Result};

/// Everything a run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Base seed: every random draw of the run derives from it and the
    /// iteration number, so the same config and seed give the same numbers.
    #[serde(default)]
    pub seed: u64,
    /// The system and its disturbances (default: mountain car, action repeat 5).
    #[serde(default = "default_env")]
    pub env: envs::EnvConfig,
    /// Episodes, iteration budget and the success test.
    #[serde(default)]
    pub task: TaskConfig,
    /// How observations are fed to the policy and the model.
    #[serde(default)]
    pub features: FeatureConfig,
    /// The dynamics model.
    #[serde(default)]
    pub model: ModelConfig,
    /// How the belief is propagated through policy and model.
    #[serde(default)]
    pub propagation: PropagationConfig,
    /// The controller.
    #[serde(default = "default_policy")]
    pub policy: policies::PolicyConfig,
    /// The reward the policy maximises in prediction (not the environment's).
    #[serde(default = "default_reward")]
    pub reward: ut::RewardConfig,
    /// Policy optimisation.
    #[serde(default)]
    pub planning: PlanningConfig,
    /// What the run logs besides its run-directory files.
    #[serde(default)]
    pub logging: LoggingConfig,
}

/// What a run logs besides its run-directory files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggingConfig {
    /// TensorBoard event files in the run directory
    /// ([`crate::tensorboard`]): per iteration the real and predicted
    /// return, the model objective, the data size, the predicted
    /// covariance's largest condition number and the repairs; per policy
    /// optimiser step its objective.
    #[serde(default = "yes")]
    pub tensorboard: bool,
}

fn yes() -> bool {
    true
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self { tensorboard: true }
    }
}

/// A 25-basis RBF policy, sine-squashed (so that the policy's moments have
/// the closed form the mountain-car default uses).
fn default_policy() -> policies::PolicyConfig {
    policies::PolicyConfig::Rbf(policies::RbfConfig {
        num_basis: 25,
        squash: policies::Squash::Sin,
        ..policies::RbfConfig::default()
    })
}

/// The thesis's mountain-car reward (4-2): target `[0.5, 0]` with decay
/// rate `a = 0.5` on the position and none on the velocity, i.e.
/// `W = diag(1/a^2, 0) = diag(4, 0)`. (Read literally as `W = diag(0.5, 0)`
/// the reward is nearly flat over the track, `exp(-0.25) = 0.78` at the
/// start, and the policy settles for rocking in the valley: measured 2 of
/// 10 seeds solved against 7 of 10 with `diag(4, 0)`; see docs/results.md.)
fn default_reward() -> ut::RewardConfig {
    ut::RewardConfig::Exponential {
        target: vec![0.5, 0.0],
        weight: vec![vec![4.0, 0.0], vec![0.0, 0.0]],
    }
}

/// Mountain car with each action held for 5 steps (so 40 decisions span
/// 200 steps of the system, enough to swing out and up).
fn default_env() -> envs::EnvConfig {
    envs::EnvConfig {
        system: envs::SystemConfig::default(),
        disturbances: envs::Disturbances {
            action_repeat: 5,
            ..envs::Disturbances::default()
        },
    }
}

impl Default for RunConfig {
    /// Every part's own default (what a config of no keys gives): the
    /// default system (mountain car, action repeat 5), DKL-PILCO with the
    /// thesis's network and the two-stage UT, a 25-basis RBF policy.
    fn default() -> Self {
        Self {
            seed: 0,
            env: default_env(),
            task: TaskConfig::default(),
            features: FeatureConfig::default(),
            model: ModelConfig::default(),
            propagation: PropagationConfig::default(),
            policy: default_policy(),
            reward: default_reward(),
            planning: PlanningConfig::default(),
            logging: LoggingConfig::default(),
        }
    }
}

/// The text of `configs/mountain_car_dkl.toml`, DKL-PILCO's mountain-car
/// setup: what `pilco run` runs without `--config`.
pub const MOUNTAIN_CAR_DKL: &str = include_str!("../../../configs/mountain_car_dkl.toml");

impl RunConfig {
    /// The planning horizon: `planning.horizon`, or the trial's length.
    pub fn horizon(&self) -> usize {
        self.planning.horizon.unwrap_or(self.task.episode_steps)
    }

    /// The success test of the run: `task.success`, or the system's own
    /// ([`SuccessConfig::of_system`]).
    pub fn success_test(&self) -> SuccessConfig {
        self.task
            .success
            .clone()
            .unwrap_or_else(|| SuccessConfig::of_system(&self.env.system))
    }

    /// DKL-PILCO's mountain-car setup, [`MOUNTAIN_CAR_DKL`] parsed.
    pub fn mountain_car_dkl() -> Self {
        Self::from_toml(MOUNTAIN_CAR_DKL, "configs/mountain_car_dkl.toml")
            .expect("the shipped mountain-car config parses (a test checks it)")
    }
}

/// Episodes and the iteration budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Random-action trials before the first model (`J`, default 1).
    pub initial_rollouts: usize,
    /// Steps of each random trial (default 30).
    pub random_rollout_steps: usize,
    /// Steps of each policy trial on the system (default 40).
    pub episode_steps: usize,
    /// Learning iterations after the random trials (default 4).
    pub iterations: usize,
    /// Stop as soon as a trial succeeds (default false: spend the budget).
    pub stop_on_success: bool,
    /// What counts as solving the task (`[task.success]`; left out, the
    /// system's own test, [`RunConfig::success_test`]: reaching the goal
    /// where termination is the goal, a trial without termination where
    /// termination is a failure, none where the system never terminates).
    /// A run resolves it and writes it into its `config.toml`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub success: Option<SuccessConfig>,
    /// Once a trial has succeeded, keep the policy that succeeded when a
    /// newly optimised one then fails its own trial (default false): the
    /// failed trial's data is kept, the next optimisation warm-starts from
    /// the kept policy, and a run whose last trial fails ends with the last
    /// policy that succeeded. A guard against a model that flatters a policy
    /// it has no data for; it uses no trial beyond the loop's own.
    pub keep_successful_policy: bool,
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self {
            initial_rollouts: 1,
            random_rollout_steps: 30,
            episode_steps: 40,
            iterations: 4,
            stop_on_success: false,
            success: None,
            keep_successful_policy: false,
        }
    }
}

impl TaskConfig {
    /// Whether a run with these iterations' `metrics` (the random trials
    /// first) is finished: the iteration budget spent, or a learned trial
    /// succeeded when the run stops on success.
    pub fn finished(&self, metrics: &[crate::IterationMetrics]) -> bool {
        metrics.len() > self.iterations || (self.stop_on_success && metrics.iter().skip(1).any(|m| m.success))
    }

    /// Checks the counts and the success test (`d` observation
    /// coordinates).
    fn validate(&self, d: usize) -> Result<()> {
        if self.initial_rollouts == 0 {
            return Err(PilcoError::value(
                "task.initial_rollouts",
                "must be at least 1 (the first model needs data)",
            ));
        }
        if self.random_rollout_steps < 2 {
            return Err(PilcoError::value("task.random_rollout_steps", "must be at least 2"));
        }
        if self.episode_steps == 0 {
            return Err(PilcoError::value("task.episode_steps", "must be at least 1"));
        }
        match &self.success {
            Some(test) => test.validate(d),
            None => Ok(()),
        }
    }
}

/// What counts as solving the task (`kind = "terminated" |
/// "not_terminated" | "return_at_least" | "in_box" | "cart_pole_upright" |
/// "pendulum_upright" | "none"`). The observations judged are those after
/// each step of the trial (the reset's is not judged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SuccessConfig {
    /// The system terminated the episode: its goal, where termination is
    /// the goal (mountain car).
    Terminated {},
    /// The trial ended without the system terminating it: where
    /// termination is a failure (a pole that fell), success is a whole
    /// trial without it.
    NotTerminated {},
    /// The trial's return (the environment's own reward, summed) reached
    /// `value`.
    ReturnAtLeast {
        /// The least return that counts.
        value: f64,
    },
    /// The observation coordinates `coordinates` stay within `[low, high]`
    /// for the last `last_steps` steps (an end may be infinite: `inf`,
    /// `-inf`).
    InBox {
        /// Observation indices, each below the observation's length.
        coordinates: Vec<usize>,
        /// Lower ends, one per coordinate.
        low: Vec<f64>,
        /// Upper ends, one per coordinate.
        high: Vec<f64>,
        /// How many final steps must all be inside.
        last_steps: usize,
    },
    /// Cart-pole: the pole tip stays within `max_distance` of the upright
    /// target `(0, l)` for the last `last_steps` steps. Observations are
    /// `(x, dx, dth, th)`.
    CartPoleUpright {
        /// Pole length `l` (m).
        pole_length: f64,
        /// Largest tip distance (m).
        max_distance: f64,
        /// How many final steps must all satisfy it.
        last_steps: usize,
    },
    /// Pendulum: `|angle| < max_angle` (upright is 0) for the last
    /// `last_steps` steps. Observations are `(cos th, sin th, dth)`.
    PendulumUpright {
        /// Largest angle from upright (rad).
        max_angle: f64,
        /// How many final steps must all satisfy it.
        last_steps: usize,
    },
    /// No success test: no trial counts as solved (`task.stop_on_success`
    /// and `task.keep_successful_policy` then never act).
    None {},
}

impl SuccessConfig {
    /// The system's own test: [`SuccessConfig::Terminated`] where
    /// termination is its goal, [`SuccessConfig::NotTerminated`] where it
    /// is a failure, [`SuccessConfig::None`] where it never terminates.
    pub fn of_system(system: &envs::SystemConfig) -> Self {
        match system.termination() {
            envs::Termination::Goal => SuccessConfig::Terminated {},
            envs::Termination::Failure => SuccessConfig::NotTerminated {},
            envs::Termination::Never => SuccessConfig::None {},
        }
    }

    /// Checks the test's values against `d` observation coordinates.
    fn validate(&self, d: usize) -> Result<()> {
        const KEY: &str = "task.success";
        match self {
            SuccessConfig::Terminated {} | SuccessConfig::NotTerminated {} | SuccessConfig::None {} => Ok(()),
            SuccessConfig::ReturnAtLeast { value } => {
                if value.is_finite() {
                    Ok(())
                } else {
                    Err(PilcoError::value(
                        "task.success.value",
                        format!("is {value}; it must be finite"),
                    ))
                }
            }
            SuccessConfig::InBox {
                coordinates,
                low,
                high,
                last_steps,
            } => {
                if coordinates.is_empty() || low.len() != coordinates.len() || high.len() != coordinates.len() {
                    return Err(PilcoError::value(
                        KEY,
                        format!(
                            "has {} coordinates, {} lower and {} upper ends; it needs at least one coordinate and one of each end per coordinate",
                            coordinates.len(),
                            low.len(),
                            high.len()
                        ),
                    ));
                }
                if let Some(&i) = coordinates.iter().find(|&&i| i >= d) {
                    return Err(PilcoError::value(
                        "task.success.coordinates",
                        format!("names coordinate {i}; the observation has {d} (indices 0 to {})", d - 1),
                    ));
                }
                if let Some(k) = (0..low.len()).find(|&k| low[k].is_nan() || high[k].is_nan() || low[k] > high[k]) {
                    return Err(PilcoError::value(
                        KEY,
                        format!(
                            "coordinate {}: the box [{}, {}] is empty or not a number",
                            coordinates[k], low[k], high[k]
                        ),
                    ));
                }
                if *last_steps == 0 {
                    return Err(PilcoError::value("task.success.last_steps", "must be at least 1"));
                }
                Ok(())
            }
            SuccessConfig::CartPoleUpright {
                pole_length,
                max_distance,
                last_steps,
            } => {
                if d != 4 {
                    return Err(PilcoError::value(
                        KEY,
                        format!(
                            "is \"cart_pole_upright\", which reads (x, dx, dth, th); the observation has {d} coordinates"
                        ),
                    ));
                }
                if !(*pole_length > 0.0) || !(*max_distance > 0.0) || *last_steps == 0 {
                    return Err(PilcoError::value(
                        KEY,
                        "pole_length and max_distance must be positive, last_steps at least 1",
                    ));
                }
                Ok(())
            }
            SuccessConfig::PendulumUpright { max_angle, last_steps } => {
                if d != 3 {
                    return Err(PilcoError::value(
                        KEY,
                        format!(
                            "is \"pendulum_upright\", which reads (cos th, sin th, dth); the observation has {d} coordinates"
                        ),
                    ));
                }
                if !(*max_angle > 0.0) || *last_steps == 0 {
                    return Err(PilcoError::value(
                        KEY,
                        "max_angle must be positive, last_steps at least 1",
                    ));
                }
                Ok(())
            }
        }
    }
}

/// How observations become the inputs of policy and model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureConfig {
    /// Observation indices that are angles: the policy and the model see
    /// `(sin, cos)` of each instead of the angle (maths.md 6.3), appended after
    /// the other observations. The model still predicts the difference of
    /// the raw observation. Default: none.
    pub angles: Vec<usize>,
    /// Typical magnitude of each non-angle observation (default empty:
    /// all 1): the policy and the model see `x_i / scale_i`, so that
    /// lengthscales of order one fit every coordinate (mountain car:
    /// position ~0.5, velocity ~0.03).
    pub scale: Vec<f64>,
    /// Spread of the RBF centres at initialisation, in scaled feature units:
    /// centres are drawn from `N(z(m0), centre_spread^2 I)` (default 1).
    pub centre_spread: f64,
}

impl Default for FeatureConfig {
    /// No angles, every scale 1, centres spread one scaled unit.
    fn default() -> Self {
        Self {
            angles: Vec::new(),
            scale: Vec::new(),
            centre_spread: 1.0,
        }
    }
}

impl FeatureConfig {
    /// Checks the scales and the angle indices against the state dimension
    /// `d`.
    fn validate(&self, d: usize) -> Result<()> {
        if !self.scale.is_empty() && self.scale.len() != d {
            return Err(PilcoError::value(
                "features.scale",
                format!(
                    "has {} values; give one per observation ({d}) or none",
                    self.scale.len()
                ),
            ));
        }
        if self.scale.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return Err(PilcoError::value(
                "features.scale",
                "every scale must be positive and finite",
            ));
        }
        if !(self.centre_spread > 0.0 && self.centre_spread.is_finite()) {
            return Err(PilcoError::value(
                "features.centre_spread",
                "must be positive and finite",
            ));
        }
        if let Some(&bad) = self.angles.iter().find(|&&a| a >= d) {
            return Err(PilcoError::value(
                "features.angles",
                format!("index {bad} is outside the {d}-dimensional state"),
            ));
        }
        Ok(())
    }
}

/// The dynamics model (`kind = "se_gp" | "dkl"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModelConfig {
    /// One SE-ARD GP per state dimension (classic PILCO).
    SeGp(SeGpModelConfig),
    /// One deep-kernel GP per state dimension (DKL-PILCO, maths.md 3).
    Dkl(DklModelConfig),
}

/// Settings of the deep-kernel dynamics model.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DklModelConfig {
    /// The deep-kernel settings (network, kernel, training; `dkl::DklConfig`).
    pub dkl: dkl::DklConfig,
    /// Keep at most this many of the most recent transitions (default all).
    pub max_points: Option<usize>,
}

impl Default for ModelConfig {
    /// The deep kernel of DKL-PILCO with the thesis's network.
    fn default() -> Self {
        ModelConfig::Dkl(DklModelConfig::default())
    }
}

impl ModelConfig {
    /// Checks the model's own settings.
    fn validate(&self) -> Result<()> {
        let max_points = match self {
            ModelConfig::SeGp(m) => {
                m.gp.validate()
                    .map_err(|e| PilcoError::value("model.gp", e.to_string()))?;
                m.max_points
            }
            ModelConfig::Dkl(m) => {
                m.dkl
                    .validate()
                    .map_err(|e| PilcoError::value("model.dkl", e.to_string()))?;
                m.max_points
            }
        };
        if max_points == Some(0) {
            return Err(PilcoError::value("model.max_points", "must be at least 1 when set"));
        }
        Ok(())
    }
}

/// Settings of the SE-GP dynamics model.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SeGpModelConfig {
    /// The GP settings of every output (`gp::GpConfig`'s defaults; the
    /// kernel must be the SE kernel for moment matching). Standardise
    /// inputs and targets (`[model.gp.standardize]`) when the coordinates
    /// or the differences differ in magnitude.
    pub gp: gp::GpConfig,
    /// Keep at most this many of the most recent transitions (default
    /// `None`: all).
    pub max_points: Option<usize>,
}

/// How beliefs are propagated (`kind = "ut" | "moment_matching"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PropagationConfig {
    /// The unscented transform (maths.md 4.1): a policy stage and a model
    /// stage, each chosen by its own table.
    Ut(UtPropagationConfig),
    /// PILCO's exact moment matching (maths.md 6, crate `mm`): needs the SE-GP
    /// model and an RBF or linear policy with sine squashing or none.
    MomentMatching(MmPropagationConfig),
}

impl Default for PropagationConfig {
    fn default() -> Self {
        PropagationConfig::Ut(UtPropagationConfig::default())
    }
}

/// Settings of moment-matching propagation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MmPropagationConfig {
    /// Relative tolerance of the check that the joint state-action
    /// covariance is positive semi-definite (default `1e-9`).
    pub psd_tolerance: f64,
    /// The documented minimal repair of a predicted state covariance that
    /// rounding made slightly indefinite: when its smallest eigenvalue is
    /// below `-planning.rollout.psd_tolerance * largest` but not below
    /// `-repair_tolerance * largest`, the constant `(-smallest +
    /// psd_tolerance * largest) I` is added (no gradient flows through the
    /// shift) and the repair is counted in the plan report; below that it
    /// is an error naming the step. Default `1e-2`; 0 turns repairs off.
    /// (Moment matching's variance `sf2 - tr(Ky^-1 Q)` cancels: with `Ky`'s
    /// condition number at 1e6 a 1e-4 variance keeps about four digits.)
    pub repair_tolerance: f64,
}

impl Default for MmPropagationConfig {
    fn default() -> Self {
        Self {
            psd_tolerance: 1e-9,
            repair_tolerance: 1e-2,
        }
    }
}

impl MmPropagationConfig {
    /// Checks the tolerances.
    pub fn validate(&self) -> Result<()> {
        if !(self.psd_tolerance >= 0.0 && self.psd_tolerance.is_finite()) {
            return Err(PilcoError::value(
                "propagation.psd_tolerance",
                "must be finite and non-negative",
            ));
        }
        check_repair_tolerance("propagation.repair_tolerance", self.repair_tolerance)
    }
}

/// A belief's covariance (rows of equal length, checked by the caller) must
/// be finite, symmetric to rounding and positive semi-definite: it must
/// factorise under the project's jitter policy
/// ([`ad_core::linalg::JitterPolicy`]), as its sigma points and moments
/// will need. A zero variance (a coordinate the reset fixes) passes.
fn check_belief_covariance(key: &str, rows: &[Vec<f64>]) -> Result<()> {
    let d = rows.len();
    for (i, row) in rows.iter().enumerate() {
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(PilcoError::value(
                key,
                format!("entry ({i}, {j}) is {}; it must be finite", row[j]),
            ));
        }
    }
    let scale = rows.iter().flatten().fold(0.0_f64, |m, v| m.max(v.abs()));
    for i in 0..d {
        for j in 0..i {
            if (rows[i][j] - rows[j][i]).abs() > 1e-12 * scale {
                return Err(PilcoError::value(
                    key,
                    format!(
                        "is not symmetric: entry ({i}, {j}) is {} and entry ({j}, {i}) is {}",
                        rows[i][j], rows[j][i]
                    ),
                ));
            }
        }
    }
    if rows.iter().enumerate().any(|(i, r)| r[i] < 0.0) || scale == 0.0 {
        return Err(PilcoError::value(
            key,
            "must have non-negative variances on its diagonal, not all zero",
        ));
    }
    let a = ad_core::Mat::from_fn(d, d, |i, j| rows[i][j]);
    let mut l = ad_core::Mat::zeros(d, d);
    ad_core::linalg::cholesky_into(
        &mut l,
        a.as_ref(),
        &ad_core::linalg::JitterPolicy::default(),
        &mut ad_core::linalg::Scratch::default(),
        faer::Par::Seq,
        "initial belief",
    )
    .map_err(|_| {
        PilcoError::value(
            key,
            "is not positive semi-definite (its Cholesky factorisation fails even with the jitter policy's largest jitter)",
        )
    })?;
    Ok(())
}

/// How many resets [`RunConfig::resolve`] samples: the sample
/// variance of a uniform reset is then within about 15% of its own (one
/// standard error for 100 draws).
pub const BELIEF_RESETS: u64 = 100;

/// The mean and covariance of the first observations of `n` resets of
/// `env` (seeds `0..n`), each variance at least its floor.
fn belief_of_resets(env: &mut dyn envs::Env, n: u64) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
    let d = env.obs_dim();
    let mut obs = Vec::with_capacity(n as usize);
    for seed in 0..n {
        obs.push(env.reset(seed)?);
    }
    let mean: Vec<f64> = (0..d)
        .map(|j| obs.iter().map(|o| o[j]).sum::<f64>() / n as f64)
        .collect();
    let mut cov = vec![vec![0.0; d]; d];
    for o in &obs {
        for i in 0..d {
            for j in 0..=i {
                cov[i][j] += (o[i] - mean[i]) * (o[j] - mean[j]) / (n as f64 - 1.0);
            }
        }
    }
    let bounds = env.system_observation_bounds();
    for i in 0..d {
        let half_width = bounds
            .map(|b| 0.5 * (b.high[i] - b.low[i]))
            .filter(|h| h.is_finite() && *h > 0.0)
            .unwrap_or(1.0);
        cov[i][i] = cov[i][i].max((1e-2 * half_width).powi(2));
        for j in 0..i {
            cov[j][i] = cov[i][j];
        }
    }
    Ok((mean, cov))
}

/// A repair tolerance is a share of the largest eigenvalue in `[0, 1)`.
fn check_repair_tolerance(key: &str, tol: f64) -> Result<()> {
    if (0.0..1.0).contains(&tol) {
        Ok(())
    } else {
        Err(PilcoError::value(
            key,
            format!("is {tol}; it must be in [0, 1) (0: no repairs)"),
        ))
    }
}

/// Settings of UT propagation: how the policy stage forms the joint belief
/// over state and action, how the model stage carries it through the
/// dynamics model, and how the reward on features is taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UtPropagationConfig {
    /// The policy stage (`[propagation.policy_stage]`, default sigma
    /// points with `alpha = 1, beta = 0, kappa = 0`).
    pub policy_stage: PolicyStage,
    /// The model stage (`[propagation.model_stage]`, default the state's
    /// unscented points).
    pub model_stage: ModelStage,
    /// Add `diag(sum_i Wm_i v_i)`, the expected model variance (law of
    /// total variance), to the predicted covariance (default `true`;
    /// `false` with [`PolicyStage::ThesisAlgorithm3`] reproduces the
    /// thesis's (3-25)).
    pub model_variance: bool,
    /// How the belief over the state becomes a belief over the features
    /// (angles as `sin, cos`) when the reward acts on the features
    /// (`[propagation.reward_features]`, default [`RewardFeatures::Exact`]).
    pub reward_features: RewardFeatures,
}

impl Default for UtPropagationConfig {
    fn default() -> Self {
        Self {
            policy_stage: PolicyStage::default(),
            model_stage: ModelStage::default(),
            model_variance: true,
            reward_features: RewardFeatures::default(),
        }
    }
}

impl UtPropagationConfig {
    /// The UT with the policy stage by exact moments and the state's
    /// unscented points in the model stage.
    pub fn exact_policy() -> Self {
        Self {
            policy_stage: PolicyStage::Exact {},
            ..Self::default()
        }
    }

    /// The step settings crate `ut` takes (scheme, each stage's UT
    /// parameters, the model stage's point set, the model variance).
    pub fn step_config(&self) -> ut::StepConfig {
        let (scheme, policy_ut) = match self.policy_stage {
            PolicyStage::SigmaPoints(p) => (ut::Scheme::TwoStage, p),
            PolicyStage::Exact {} => (ut::Scheme::TwoStage, ut::UtParams::default()),
            PolicyStage::InModelStage {} => (ut::Scheme::SingleStage, ut::UtParams::default()),
            PolicyStage::ThesisAlgorithm3(p) => (ut::Scheme::ThesisAlgorithm3, p),
        };
        let points = self.model_stage.points();
        ut::StepConfig {
            scheme,
            policy_ut,
            model_ut: points.ut_params(),
            model_points: points.point_set(),
            model_variance: self.model_variance,
        }
    }

    /// Whether the model stage's points are drawn at random at every
    /// evaluation of the optimisation (turned, or a random set), so that
    /// the objective is random.
    pub fn draws_points(&self) -> bool {
        let points = self.model_stage.points();
        points.rotates() || points.point_set().is_random()
    }

    /// Checks each stage and the pairing of the two (the feature-space
    /// model stage needs the exact policy stage; the thesis's scheme is the
    /// unscented transform as printed).
    pub fn validate(&self) -> Result<()> {
        let step = self.step_config();
        step.validate()
            .map_err(|e| PilcoError::value("propagation", e.to_string()))?;
        if let RewardFeatures::Unscented(p) = &self.reward_features {
            p.validate("feature")
                .map_err(|e| PilcoError::value("propagation.reward_features", e.to_string()))?;
        }
        match (&self.policy_stage, &self.model_stage) {
            (PolicyStage::Exact {}, _) | (_, ModelStage::State(_)) => {}
            (_, ModelStage::Features(_)) => {
                return Err(PilcoError::value(
                    "propagation.model_stage",
                    "is \"features\", which needs the joint over the features from propagation.policy_stage.kind = \"exact\"",
                ));
            }
        }
        if let ModelStage::Features(f) = &self.model_stage {
            check_repair_tolerance("propagation.model_stage.repair_tolerance", f.repair_tolerance)?;
        }
        Ok(())
    }
}

/// The policy stage of the UT step: how `m_u`, `S_u` and `cov(x, u)` are
/// formed from the state belief (`kind = "sigma_points" | "exact" |
/// "in_model_stage" | "thesis_algorithm3"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PolicyStage {
    /// Sigma points of the state belief through the policy, with these UT
    /// parameters (thesis `[alpha2, beta2, kappa2]`; maths.md 4.1 step 1,
    /// the thesis's choice). The default.
    SigmaPoints(ut::UtParams),
    /// The policy's exact moments under the Gaussian (maths.md 6.1-6.3,
    /// crate `mm`: angles as `(sin, cos)`, RBF or linear policy, sine
    /// squashing or none); the model stage stays the unscented transform,
    /// so any model (the deep kernel included) can follow. With sigma
    /// points the optimiser only sees the policy at `2D + 1` states per
    /// step and the gradient reaches only the basis functions near them;
    /// the exact moments integrate over the whole belief.
    Exact {},
    /// No separate policy stage: the model stage's points are drawn over
    /// the state alone and the policy is evaluated at each (one transform
    /// through `x + mu([x, pi(x)])`, the single-stage scheme).
    InModelStage {},
    /// The thesis's Algorithm 3 as printed (equations (3-24) to (3-26),
    /// without the corrections of maths.md 4.2), for the reproduction
    /// study only: needs `model_variance = false` and the unscented model
    /// points.
    ThesisAlgorithm3(ut::UtParams),
}

impl Default for PolicyStage {
    fn default() -> Self {
        PolicyStage::SigmaPoints(ut::UtParams::default())
    }
}

/// The space of the UT model stage's points (`kind = "state" |
/// "features"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ModelStage {
    /// The Gaussian over `(x, u)` (over `x` with
    /// [`PolicyStage::InModelStage`]); the feature map (angles to `sin,
    /// cos`) is applied to each point (maths.md 4.1). The default.
    State(StateModelStage),
    /// The Gaussian over the model's inputs `[z, u]` (the features as
    /// PILCO approximates them, jointly Gaussian, from the exact `(sin,
    /// cos)` moments), and `cov(x, Delta)` by linear regression through
    /// that Gaussian, as moment matching forms it. Needs
    /// [`PolicyStage::Exact`] (the joint over the features comes from it).
    Features(FeatureModelStage),
}

impl Default for ModelStage {
    fn default() -> Self {
        ModelStage::State(StateModelStage::default())
    }
}

impl ModelStage {
    /// The stage's point set.
    pub fn points(&self) -> StagePoints {
        match self {
            ModelStage::State(s) => s.points,
            ModelStage::Features(f) => f.points,
        }
    }
}

/// The model stage on the state's points.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StateModelStage {
    /// The points (`[propagation.model_stage.points]`, default the
    /// unscented set with `alpha = 1, beta = 0, kappa = 0`).
    pub points: StagePoints,
}

/// The model stage in the model's own input space.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureModelStage {
    /// The points of the Gaussian over `[z, u]` (default the unscented
    /// set).
    pub points: StagePoints,
    /// The documented minimal repair of the Gaussian over the model inputs
    /// `[z, u]` when rounding made it slightly indefinite (smallest
    /// eigenvalue below `-planning.rollout.psd_tolerance * largest` but not
    /// below `-repair_tolerance * largest`): `(-smallest + psd_tolerance *
    /// largest) I` is added (no gradient flows through the shift) and the
    /// repair is counted in the plan report (`covariance_repairs` of the
    /// metrics); below that it is an error naming the step. Default
    /// `1e-2`; 0 turns repairs off. (That covariance is near-singular by
    /// construction: five features `(x, dx, dth, sin th, cos th)` of four
    /// states, and an action close to a function of them.)
    pub repair_tolerance: f64,
}

impl Default for FeatureModelStage {
    fn default() -> Self {
        Self {
            points: StagePoints::default(),
            repair_tolerance: 1e-2,
        }
    }
}

/// The model stage's points (`kind = "unscented" | "gauss_hermite" |
/// "random_symmetric"`; crate `ut`'s [`ut::PointSet`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum StagePoints {
    /// The scaled unscented transform's `2N + 1` sigma points (maths.md 4).
    /// The default.
    Unscented(UnscentedPoints),
    /// The Gauss-Hermite product rule with `points_per_dim` (3 or 5) nodes
    /// per dimension (exact to degree 5 or 9; all weights positive).
    GaussHermite {
        /// Nodes per dimension: 3 or 5.
        points_per_dim: usize,
        /// Turn the rule by a fresh random rotation at every evaluation of
        /// the optimisation (see [`UnscentedPoints::rotate`]).
        #[serde(default)]
        rotate: bool,
    },
    /// `2 pairs` points from `pairs` draws of `N(0, I)` made afresh at
    /// every evaluation of the optimisation, antithetic and whitened (the
    /// first two moments exact at every draw; `pairs` at least the
    /// dimension). Needs the Adam optimiser (the objective is random).
    RandomSymmetric {
        /// Number of draws of `N(0, I)`, each giving a pair `+-xi`.
        pairs: usize,
    },
}

impl Default for StagePoints {
    fn default() -> Self {
        StagePoints::Unscented(UnscentedPoints::default())
    }
}

impl StagePoints {
    /// The UT parameters of the set (the defaults for the other rules,
    /// which do not use them).
    pub fn ut_params(&self) -> ut::UtParams {
        match self {
            StagePoints::Unscented(u) => ut::UtParams::new(u.alpha, u.beta, u.kappa),
            _ => ut::UtParams::default(),
        }
    }

    /// The set as crate `ut` takes it.
    pub fn point_set(&self) -> ut::PointSet {
        match *self {
            StagePoints::Unscented(_) => ut::PointSet::Unscented,
            StagePoints::GaussHermite { points_per_dim, .. } => ut::PointSet::GaussHermite { points_per_dim },
            StagePoints::RandomSymmetric { pairs } => ut::PointSet::RandomSymmetric { pairs },
        }
    }

    /// Whether a fixed set is turned at every evaluation.
    pub fn rotates(&self) -> bool {
        match self {
            StagePoints::Unscented(u) => u.rotate,
            StagePoints::GaussHermite { rotate, .. } => *rotate,
            StagePoints::RandomSymmetric { .. } => false,
        }
    }
}

/// The unscented model-stage points: the UT parameters (thesis `[alpha1,
/// beta1, kappa1]`) and whether the set is turned.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UnscentedPoints {
    /// Spread of the points around the mean (default 1).
    pub alpha: f64,
    /// Prior knowledge of the distribution; enters only `Wc_0` (default 0).
    pub beta: f64,
    /// Secondary scaling; `N + kappa` must be positive (default 0).
    pub kappa: f64,
    /// Turn the points by a fresh random rotation (Haar-distributed, one
    /// per prediction step) at every evaluation of the policy
    /// optimisation: the points keep the Gaussian's mean and covariance,
    /// but the optimiser cannot fit the policy to one orientation of the
    /// few points (a policy so fitted squeezes the predicted belief in the
    /// directions the points miss). Predictions outside the optimisation
    /// ([`crate::Planner::predict`]) and the comparison of the restarts use
    /// the unturned points; a sigma-point policy stage is not turned.
    /// Default `false`; needs the Adam optimiser (the objective becomes
    /// random, which a line search cannot take).
    pub rotate: bool,
}

impl Default for UnscentedPoints {
    fn default() -> Self {
        let p = ut::UtParams::default();
        Self {
            alpha: p.alpha,
            beta: p.beta,
            kappa: p.kappa,
            rotate: false,
        }
    }
}

/// How the expected reward on features is computed from a Gaussian belief
/// over the state (`kind = "exact" | "unscented"`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RewardFeatures {
    /// The exact mean and covariance of `(x_others, sin th, cos th)` under
    /// the Gaussian (maths.md 6.3, the moments moment matching uses), then
    /// the reward's closed form on that Gaussian. The default: with a wide
    /// angle belief the unscented transform puts single sigma points near
    /// the upright angle and reports reward the belief does not hold,
    /// while the exact moments shrink `E[cos th]` by `exp(-s2 / 2)`.
    Exact {},
    /// The unscented transform of the belief through the feature map, with
    /// these UT parameters.
    Unscented(ut::UtParams),
}

impl Default for RewardFeatures {
    fn default() -> Self {
        RewardFeatures::Exact {}
    }
}

/// Policy optimisation through the predicted trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanningConfig {
    /// Planning horizon `T` in decisions (default: the trial's length,
    /// `task.episode_steps`, filled in by [`RunConfig::resolve`] and
    /// written into the run's `config.toml`): the policy is planned over
    /// the trial it will run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizon: Option<usize>,
    /// Mean of the initial-state belief, in observation coordinates
    /// (default empty: the mean of the system's resets,
    /// [`RunConfig::resolve`]).
    pub initial_mean: Vec<f64>,
    /// Its covariance, row by row (default empty: the covariance of the
    /// system's resets, each variance at least its floor,
    /// [`RunConfig::resolve`]).
    pub initial_cov: Vec<Vec<f64>>,
    /// The optimiser of the policy parameters (default Adam with
    /// `ad_core::optim::AdamConfig`'s defaults).
    pub optimiser: OptimizerConfig,
    /// Extra optimisations from random initial policies; the best is kept
    /// (default 0).
    pub restarts: usize,
    /// Settings of the predicted rollout.
    pub rollout: RolloutConfig,
    /// Weight `c` of the expected squared action in the objective (default
    /// 0): `J = sum_{t=1..T} E[r(x_t)] - c sum_{t=0..T-1} E[|u_t|^2]`, with
    /// `E[|u|^2] = |m_u|^2 + tr S_u` from the policy stage. Environments
    /// that charge for energy (Gymnasium's mountain car: `0.1 a^2` a step)
    /// reward policies that do not saturate when they need not.
    pub action_cost: f64,
    /// The weight `c` once a trial has succeeded (default: `action_cost`
    /// throughout). A policy that first has to find the goal learns sooner
    /// with a small charge; once one trial has reached it a larger one
    /// trades the time it takes for the energy the environment charges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solved_action_cost: Option<f64>,
    /// A noisy reading of the state by the predicted policy
    /// (`[planning.reading_noise]`; default none: the policy reads the
    /// state itself). Needs the UT propagation with the exact policy stage
    /// and the state's model stage.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reading_noise: Option<ReadingNoise>,
}

/// The predicted policy reads `y = x + e`, `e ~ N(0, diag(r))` independent
/// of `x`: its action moments are those at `N(m, S + R)` and `cov(x, u) = S
/// (S + R)^-1 cov(y, u)` (the part of `y` that is `x`, by Gaussian
/// conditioning). The optimiser then prefers policies whose action does not
/// hinge on a precise reading of a coordinate, which is what keeps a
/// policy's return under observation noise. The real trials are not
/// disturbed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReadingNoise {
    /// The variances `r`, one per state coordinate (observation units;
    /// empty: no noise until a trial has succeeded).
    pub variances: Vec<f64>,
    /// The variances once a trial has succeeded (default: `variances`
    /// throughout). The policies that are kept come from the optimisations
    /// after the first success; a larger reading noise there hardens them
    /// against observation noise without slowing the search for the goal
    /// before it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solved_variances: Option<Vec<f64>>,
    /// Charge the action cost on the action the policy takes on the state
    /// itself (its moments at `N(m, S)`) instead of on the noisy reading
    /// (default false). The reading noise then shapes the predicted
    /// trajectory only: the spread of the action it adds, which the real
    /// trials (read without noise) never pay for, no longer counts as
    /// energy.
    pub charge_on_state: bool,
}

impl ReadingNoise {
    /// Checks the variances against the state dimension `d`.
    fn validate(&self, d: usize) -> Result<()> {
        let phases = [
            ("planning.reading_noise.variances", Some(&self.variances)),
            (
                "planning.reading_noise.solved_variances",
                self.solved_variances.as_ref(),
            ),
        ];
        for (key, r) in phases {
            let Some(r) = r.filter(|r| !r.is_empty()) else {
                continue;
            };
            if r.len() != d || r.iter().any(|v| !(*v >= 0.0 && v.is_finite())) {
                return Err(PilcoError::value(
                    key,
                    format!("is {r:?}; it must be {d} finite, non-negative variances (one per state coordinate)"),
                ));
            }
        }
        if self.variances.is_empty() && self.solved_variances.as_ref().is_none_or(|r| r.is_empty()) {
            return Err(PilcoError::value(
                "planning.reading_noise",
                "gives no variances: set variances or solved_variances (or leave the table out for a policy reading the state)",
            ));
        }
        Ok(())
    }
}

/// Settings of the predicted rollout (`[planning.rollout]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RolloutConfig {
    /// Relative tolerance of the check that every predicted state
    /// covariance is positive semi-definite: its smallest eigenvalue must
    /// be at least `-psd_tolerance * largest` (default `1e-9`, a few
    /// thousand units of rounding of a sum of a handful of terms).
    pub psd_tolerance: f64,
}

impl Default for RolloutConfig {
    fn default() -> Self {
        Self { psd_tolerance: 1e-9 }
    }
}

impl PlanningConfig {
    /// The action cost of the next optimisation, given whether any trial
    /// so far succeeded.
    pub fn action_cost_now(&self, solved: bool) -> f64 {
        match (solved, self.solved_action_cost) {
            (true, Some(c)) => c,
            _ => self.action_cost,
        }
    }

    /// The settings of the next optimisation, given whether any trial so
    /// far succeeded: the solved phase's action cost and reading noise
    /// where they are given.
    pub fn for_phase(&self, solved: bool) -> Self {
        let mut now = self.clone();
        now.action_cost = self.action_cost_now(solved);
        if solved
            && let Some(noise) = &mut now.reading_noise
            && let Some(r) = &noise.solved_variances
        {
            noise.variances = r.clone();
        }
        now
    }

    /// The reading-noise variances of this phase (empty: the policy reads
    /// the state itself).
    pub fn reading_variances(&self) -> &[f64] {
        self.reading_noise.as_ref().map_or(&[], |n| &n.variances[..])
    }

    /// Whether the action is charged on the state itself rather than on a
    /// noisy reading.
    pub fn charge_on_state(&self) -> bool {
        self.reading_noise.as_ref().is_some_and(|n| n.charge_on_state)
    }

    /// These settings with the policy reading the state itself (no
    /// [`Self::reading_noise`] in either phase): the closed loop as the
    /// real trials run it, for predictions set against them.
    pub fn reading_the_state(&self) -> Self {
        Self {
            reading_noise: None,
            ..self.clone()
        }
    }

    /// Checks every value (the belief's dimension is the state's).
    fn validate(&self) -> Result<()> {
        if self.horizon == Some(0) {
            return Err(PilcoError::value("planning.horizon", "must be at least 1"));
        }
        let costs = [
            ("planning.action_cost", Some(self.action_cost)),
            ("planning.solved_action_cost", self.solved_action_cost),
        ];
        for (key, c) in costs {
            if let Some(c) = c
                && !(c >= 0.0 && c.is_finite())
            {
                return Err(PilcoError::value(
                    key,
                    format!("is {c}; it must be finite and non-negative"),
                ));
            }
        }
        let d = self.initial_mean.len();
        if d == 0 && self.initial_cov.is_empty() {
            // Derived from the system's resets when the run starts
            // (`RunConfig::resolve`), and checked then.
            return self.validate_optimiser_and_rollout();
        }
        if d == 0 {
            return Err(PilcoError::value(
                "planning.initial_mean",
                "is empty while planning.initial_cov is given: give both, or neither (the mean and covariance of the system's resets)",
            ));
        }
        if self.initial_cov.len() != d || self.initial_cov.iter().any(|r| r.len() != d) {
            return Err(PilcoError::value(
                "planning.initial_cov",
                format!("must be {d} rows of {d} values, matching planning.initial_mean"),
            ));
        }
        if let Some(i) = self.initial_mean.iter().position(|v| !v.is_finite()) {
            return Err(PilcoError::value(
                "planning.initial_mean",
                format!(
                    "entry {i} is {}; the belief's mean must be finite",
                    self.initial_mean[i]
                ),
            ));
        }
        check_belief_covariance("planning.initial_cov", &self.initial_cov)?;
        self.validate_optimiser_and_rollout()
    }

    /// The checks that do not need the state dimension.
    fn validate_optimiser_and_rollout(&self) -> Result<()> {
        self.optimiser
            .validate()
            .map_err(|e| PilcoError::value("planning.optimiser", e.to_string()))?;
        let tol = self.rollout.psd_tolerance;
        if !(tol >= 0.0 && tol.is_finite()) {
            return Err(PilcoError::value(
                "planning.rollout.psd_tolerance",
                format!("must be finite and non-negative, got {tol}"),
            ));
        }
        Ok(())
    }
}

impl Default for PlanningConfig {
    fn default() -> Self {
        Self {
            horizon: None,
            initial_mean: Vec::new(),
            initial_cov: Vec::new(),
            optimiser: OptimizerConfig::Adam(ad_core::optim::AdamConfig::default()),
            restarts: 0,
            rollout: RolloutConfig::default(),
            action_cost: 0.0,
            solved_action_cost: None,
            reading_noise: None,
        }
    }
}

impl RunConfig {
    /// Parses TOML; `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let config: RunConfig = crate::error::parse_toml(text, origin)?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and parses a TOML file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(PilcoError::io(path))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The config as TOML (what a run directory records).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| PilcoError::value("<config>", e.to_string()))
    }

    /// Checks every part (each part's own `validate`), then the pairings
    /// between parts that no single part can see.
    pub fn validate(&self) -> Result<()> {
        // Built to be checked (for a Gymnasium system this starts Python);
        // its observation length is the state dimension the other parts
        // are checked against.
        let d = self
            .env
            .build()
            .map_err(|e| PilcoError::value("env", e.to_string()))?
            .obs_dim();
        self.planning.validate()?;
        let given = self.planning.initial_mean.len();
        if given != 0 && given != d {
            return Err(PilcoError::value(
                "planning.initial_mean",
                format!("has {given} values; the environment's observations have {d}"),
            ));
        }
        self.task.validate(d)?;
        self.features.validate(d)?;
        self.model.validate()?;
        match &self.propagation {
            PropagationConfig::Ut(u) => u.validate()?,
            PropagationConfig::MomentMatching(m) => m.validate()?,
        }
        self.policy
            .validate()
            .map_err(|e| PilcoError::value("policy", e.to_string()))?;
        let reward = self
            .reward
            .build()
            .map_err(|e| PilcoError::value("reward", e.to_string()))?;
        self.check_pairings()?;
        if let Some(noise) = &self.planning.reading_noise {
            noise.validate(d)?;
        }
        let feature_dim = d + self.features.angles.len();
        if reward_dim(&reward) != Some(feature_dim) && reward_dim(&reward) != Some(d) {
            return Err(PilcoError::value(
                "reward",
                format!(
                    "acts on {} dimensions; the state has {d} (and {feature_dim} with the angle features)",
                    reward_dim(&reward).map_or("an unknown number of".to_string(), |k| k.to_string())
                ),
            ));
        }
        Ok(())
    }

    /// Fills what the config left to the system: a planning horizon left
    /// out is the trial's length (`task.episode_steps`); a belief left out
    /// (`planning.initial_mean` and `planning.initial_cov` empty) comes
    /// from the system's own resets. Then checks the belief again.
    ///
    /// The belief is the sample mean and covariance of the first
    /// observations of [`BELIEF_RESETS`] resets of `env` (reset seeds `0,
    /// 1, ...`, the same for every run seed: a property of the system), with
    /// each variance raised to at least its floor, `(1e-2 h_i)^2` for a
    /// coordinate whose observation box has half-width `h_i`, `1e-4` where
    /// the box is unbounded: a reset that fixes a coordinate (mountain car
    /// starts at rest) then still gives a positive definite belief, a
    /// hundredth of the coordinate's range wide.
    pub fn resolve(&mut self, env: &mut dyn envs::Env) -> Result<()> {
        let d = env.obs_dim();
        if self.planning.horizon.is_none() {
            self.planning.horizon = Some(self.task.episode_steps);
        }
        if self.planning.initial_mean.is_empty() && self.planning.initial_cov.is_empty() {
            let (mean, cov) = belief_of_resets(env, BELIEF_RESETS)?;
            self.planning.initial_mean = mean;
            self.planning.initial_cov = cov;
        }
        if self.planning.initial_mean.len() != d {
            return Err(PilcoError::value(
                "planning.initial_mean",
                format!(
                    "has {} values; the environment's observations have {d}",
                    self.planning.initial_mean.len()
                ),
            ));
        }
        self.planning.validate()
    }

    /// The rules between parts: what each propagation needs of the model,
    /// the policy and the optimiser, and what a reading noise needs of the
    /// propagation.
    fn check_pairings(&self) -> Result<()> {
        match &self.propagation {
            PropagationConfig::Ut(u) => {
                if u.draws_points() && !matches!(self.planning.optimiser, OptimizerConfig::Adam(_)) {
                    return Err(PilcoError::value(
                        "propagation.model_stage.points",
                        "are random (turned or redrawn at every evaluation), which L-BFGS's line search cannot take: needs planning.optimiser.kind = \"adam\"",
                    ));
                }
                if u.policy_stage == (PolicyStage::Exact {}) {
                    self.check_policy_has_moments("propagation.policy_stage.kind = \"exact\"")?;
                }
            }
            PropagationConfig::MomentMatching(_) => self.check_moment_matching_pairing()?,
        }
        let exact_state_stage = matches!(&self.propagation, PropagationConfig::Ut(u)
            if u.policy_stage == (PolicyStage::Exact {}) && matches!(u.model_stage, ModelStage::State(_)));
        if self.planning.reading_noise.is_some() && !exact_state_stage {
            return Err(PilcoError::value(
                "planning.reading_noise",
                "needs [propagation] kind = \"ut\" with policy_stage.kind = \"exact\" and model_stage.kind = \"state\"",
            ));
        }
        Ok(())
    }
}

impl RunConfig {
    /// Moment matching has closed forms only for an SE-kernel GP, an RBF or
    /// linear policy, and sine squashing (maths.md 6): any other pairing is a
    /// config error saying what to change.
    fn check_moment_matching_pairing(&self) -> Result<()> {
        const WHY: &str = "propagation.kind = \"moment_matching\"";
        match &self.model {
            ModelConfig::SeGp(m) if m.gp.kernel == gp::KernelKind::SquaredExponential => {}
            ModelConfig::SeGp(m) => {
                return Err(PilcoError::value(
                    "model.gp.kernel",
                    format!(
                        "is {:?}; {WHY} has closed forms only for the SE kernel (use \"se\", or propagation.kind = \"ut\")",
                        m.gp.kernel
                    ),
                ));
            }
            ModelConfig::Dkl(_) => {
                return Err(PilcoError::value(
                    "model.kind",
                    format!(
                        "is \"dkl\"; {WHY} needs model.kind = \"se_gp\" (a deep kernel has no closed-form moments: use propagation.kind = \"ut\")"
                    ),
                ));
            }
        }
        self.check_policy_has_moments(WHY)
    }

    /// The policy's exact moments exist for an RBF or linear policy with
    /// sine squashing or none (maths.md 6.1, 6.2); `why` names the setting that
    /// needs them.
    fn check_policy_has_moments(&self, why: &str) -> Result<()> {
        let squash = match &self.policy {
            policies::PolicyConfig::Rbf(r) => r.squash,
            policies::PolicyConfig::Linear(l) => l.squash,
            policies::PolicyConfig::Mlp(_) => {
                return Err(PilcoError::value(
                    "policy.kind",
                    format!("is \"mlp\"; {why} needs the \"rbf\" or the \"linear\" policy"),
                ));
            }
        };
        if squash == policies::Squash::Tanh {
            return Err(PilcoError::value(
                "policy.squash",
                format!("is \"tanh\"; {why} needs \"sin\" (PILCO's gSin) or \"none\""),
            ));
        }
        Ok(())
    }
}

/// The dimension a reward acts on, when all its terms agree.
pub(crate) fn reward_dim(r: &ut::Reward) -> Option<usize> {
    match r {
        ut::Reward::Exponential(e) => Some(e.dim()),
        ut::Reward::Linear(l) => Some(l.dim()),
        ut::Reward::Sum(terms) => {
            let dims: Vec<Option<usize>> = terms.iter().map(|(_, t)| reward_dim(t)).collect();
            match dims.first() {
                Some(&first) if dims.iter().all(|&d| d == first) => first,
                _ => None,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Asserts that `text` is rejected with a message naming `planning.{key}`
    /// and containing `phrase`.
    fn assert_rejects_planning_key(text: &str, key: &str, phrase: &str) {
        let err = RunConfig::from_toml(text, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains(&format!("planning.{key}")) && err.contains(phrase),
            "{err}"
        );
    }

    #[test]
    fn default_round_trips_through_toml() {
        let c = RunConfig::default();
        c.validate().unwrap();
        let text = c.to_toml().unwrap();
        let back = RunConfig::from_toml(&text, "<test>").unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn unknown_keys_are_rejected_with_their_name() {
        let err = RunConfig::from_toml("seed = 1\nbogus = 2\n", "x.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("bogus") && msg.contains("x.toml"), "{msg}");
        let err = RunConfig::from_toml("[planning]\nhorizonn = 3\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("horizonn"), "{err}");
    }

    #[test]
    fn moment_matching_pairings_are_checked() {
        let mm = "[propagation]\nkind = \"moment_matching\"\n";
        // The default model is the deep kernel: not allowed.
        let err = RunConfig::from_toml(mm, "x.toml").unwrap_err().to_string();
        assert!(err.contains("model.kind") && err.contains("se_gp"), "{err}");
        let se = format!("{mm}[model]\nkind = \"se_gp\"\n");
        // tanh squashing: not allowed.
        let tanh = format!("{se}[policy]\nkind = \"rbf\"\nsquash = \"tanh\"\n");
        let err = RunConfig::from_toml(&tanh, "x.toml").unwrap_err().to_string();
        assert!(err.contains("policy.squash") && err.contains("sin"), "{err}");
        let ok = format!("{se}[policy]\nkind = \"rbf\"\nsquash = \"sin\"\n");
        RunConfig::from_toml(&ok, "x.toml").unwrap();
        let mlp = format!("{se}[policy]\nkind = \"mlp\"\n");
        let err = RunConfig::from_toml(&mlp, "x.toml").unwrap_err().to_string();
        assert!(err.contains("policy.kind"), "{err}");
    }

    /// The UT with the exact policy stage, as TOML.
    const EXACT: &str = "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"exact\" }\n";

    #[test]
    fn exact_policy_moments_need_a_policy_with_moments() {
        // tanh squashing: no closed form.
        let tanh = format!("{EXACT}[policy]\nkind = \"rbf\"\nsquash = \"tanh\"\n");
        let err = RunConfig::from_toml(&tanh, "x.toml").unwrap_err().to_string();
        assert!(err.contains("policy.squash") && err.contains("policy_stage"), "{err}");
        let ok = format!("{EXACT}[policy]\nkind = \"rbf\"\nsquash = \"sin\"\n");
        RunConfig::from_toml(&ok, "x.toml").unwrap();
    }

    #[test]
    fn the_feature_model_stage_needs_the_exact_policy_stage() {
        let sigma = "[propagation]\nkind = \"ut\"\nmodel_stage = { kind = \"features\" }\n";
        let err = RunConfig::from_toml(sigma, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.model_stage") && err.contains("exact"),
            "{err}"
        );
        let text = format!("{EXACT}model_stage = {{ kind = \"features\", repair_tolerance = 0.05 }}\n");
        let c = RunConfig::from_toml(&text, "x.toml").unwrap();
        let PropagationConfig::Ut(u) = &c.propagation else {
            panic!("not ut")
        };
        assert_eq!(
            u.model_stage,
            ModelStage::Features(FeatureModelStage {
                repair_tolerance: 0.05,
                ..FeatureModelStage::default()
            })
        );
        let bad = text.replace("0.05", "1.5");
        let err = RunConfig::from_toml(&bad, "x.toml").unwrap_err().to_string();
        assert!(err.contains("propagation.model_stage.repair_tolerance"), "{err}");
        // The repair tolerance belongs to the feature-space stage alone.
        let state = format!("{EXACT}model_stage = {{ kind = \"state\", repair_tolerance = 0.05 }}\n");
        let err = RunConfig::from_toml(&state, "x.toml").unwrap_err().to_string();
        assert!(err.contains("repair_tolerance"), "{err}");
    }

    #[test]
    fn the_thesis_scheme_is_the_transform_as_printed() {
        let thesis = "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"thesis_algorithm3\" }\n";
        let err = RunConfig::from_toml(thesis, "x.toml").unwrap_err().to_string();
        assert!(err.contains("model_variance"), "{err}");
        let c = RunConfig::from_toml(&format!("{thesis}model_variance = false\n"), "x.toml").unwrap();
        let PropagationConfig::Ut(u) = &c.propagation else {
            panic!("not ut")
        };
        assert_eq!(u.step_config(), ut::StepConfig::thesis_algorithm3());
    }

    #[test]
    fn bad_values_name_the_key() {
        let err = RunConfig::from_toml("[planning]\nhorizon = 0\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("planning.horizon"), "{err}");
        let err = RunConfig::from_toml("[task]\ninitial_rollouts = 0\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("task.initial_rollouts"), "{err}");
        let mm = "[model]\nkind = \"se_gp\"\n[propagation]\nkind = \"moment_matching\"\nrepair_tolerance = 1.5\n[policy]\nkind = \"rbf\"\nsquash = \"sin\"\n";
        let err = RunConfig::from_toml(mm, "x.toml").unwrap_err();
        assert!(err.to_string().contains("propagation.repair_tolerance"), "{err}");
        let err = RunConfig::from_toml("[planning]\nsolved_action_cost = -0.1\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("planning.solved_action_cost"), "{err}");
    }

    #[test]
    fn a_gauss_hermite_model_stage_is_configurable() {
        let text = format!(
            "{EXACT}[propagation.model_stage]\nkind = \"state\"\npoints = {{ kind = \"gauss_hermite\", points_per_dim = 3 }}\n"
        );
        let c = RunConfig::from_toml(&text, "x.toml").unwrap();
        let PropagationConfig::Ut(u) = &c.propagation else {
            panic!("not ut")
        };
        assert_eq!(
            u.step_config().model_points,
            ut::PointSet::GaussHermite { points_per_dim: 3 }
        );
        let err = RunConfig::from_toml(&text.replace("= 3", "= 4"), "x.toml").unwrap_err();
        assert!(err.to_string().contains("propagation"), "{err}");
        assert!(err.to_string().contains("3 or 5 points per dimension"), "{err}");
        // The unscented parameters belong to the unscented set alone.
        let mixed = text.replace("points_per_dim = 3", "points_per_dim = 3, alpha = 0.5");
        let err = RunConfig::from_toml(&mixed, "x.toml").unwrap_err();
        assert!(err.to_string().contains("alpha"), "{err}");
    }

    #[test]
    fn rotated_points_need_adam() {
        let turned = format!(
            "{EXACT}[propagation.model_stage]\nkind = \"state\"\npoints = {{ kind = \"unscented\", rotate = true }}\n"
        );
        let c = RunConfig::from_toml(&turned, "x.toml").unwrap();
        assert!(matches!(&c.propagation, PropagationConfig::Ut(u) if u.draws_points()));
        let lbfgs = format!("{turned}[planning.optimiser]\nkind = \"lbfgs\"\n");
        let err = RunConfig::from_toml(&lbfgs, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.model_stage.points") && err.contains("adam"),
            "{err}"
        );
    }

    #[test]
    fn random_points_need_adam_and_cannot_be_turned() {
        let text = "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"in_model_stage\" }\n[propagation.model_stage]\nkind = \"state\"\npoints = { kind = \"random_symmetric\", pairs = 4 }\n";
        let c = RunConfig::from_toml(text, "x.toml").unwrap();
        assert!(matches!(&c.propagation, PropagationConfig::Ut(u) if u.draws_points()));
        let lbfgs = format!("{text}[planning.optimiser]\nkind = \"lbfgs\"\n");
        let err = RunConfig::from_toml(&lbfgs, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.model_stage.points") && err.contains("adam"),
            "{err}"
        );
        let turned = text.replace("pairs = 4", "pairs = 4, rotate = true");
        let err = RunConfig::from_toml(&turned, "x.toml").unwrap_err().to_string();
        assert!(err.contains("rotate"), "{err}");
        let err = RunConfig::from_toml(&text.replace("pairs = 4", "pairs = 0"), "x.toml").unwrap_err();
        assert!(err.to_string().contains("need 1 to 10000 pairs"), "{err}");
    }

    #[test]
    fn the_reading_noise_is_checked() {
        let noisy = |table: &str| format!("{EXACT}[planning.reading_noise]\n{table}\n");
        let c = RunConfig::from_toml(&noisy("variances = [0.01, 0.0]"), "x.toml").unwrap();
        assert_eq!(c.planning.reading_variances(), &[0.01, 0.0]);
        assert!(!c.planning.charge_on_state());
        // A config without it writes no key (run caches keyed by the TOML
        // stay valid); both phases' variances are checked alike.
        let plain = RunConfig::from_toml(EXACT, "x.toml").unwrap().to_toml().unwrap();
        assert!(!plain.contains("reading_noise"), "{plain}");
        for key in ["variances", "solved_variances"] {
            for bad in ["[0.01]", "[-0.1, 0.0]"] {
                assert_rejects_planning_key(
                    &noisy(&format!("{key} = {bad}")),
                    &format!("reading_noise.{key}"),
                    "2 finite",
                );
            }
        }
        let err = RunConfig::from_toml(&noisy("charge_on_state = true"), "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("planning.reading_noise") && err.contains("no variances"),
            "{err}"
        );
        for propagation in [
            "[propagation]\nkind = \"ut\"\n",
            "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"exact\" }\nmodel_stage = { kind = \"features\" }\n",
        ] {
            let text = format!("{propagation}[planning.reading_noise]\nvariances = [0.01, 0.0]\n");
            assert_rejects_planning_key(&text, "reading_noise", "policy_stage.kind = \"exact\"");
        }
    }

    #[test]
    fn a_reading_noise_in_the_solved_phase_alone_allows_the_state_s_charge() {
        let text = format!("{EXACT}[planning.reading_noise]\nsolved_variances = [0.02, 0.0]\ncharge_on_state = true\n");
        let c = RunConfig::from_toml(&text, "x.toml").unwrap();
        assert!(c.planning.reading_variances().is_empty());
        assert_eq!(c.planning.for_phase(true).reading_variances(), &[0.02, 0.0]);
        assert_eq!(RunConfig::from_toml(&c.to_toml().unwrap(), "y.toml").unwrap(), c);
    }

    #[test]
    fn each_phase_plans_with_its_own_cost_and_reading_noise() {
        let text = format!(
            "{EXACT}[planning]\naction_cost = 0.05\nsolved_action_cost = 0.4\n[planning.reading_noise]\nvariances = [0.01, 0.0]\nsolved_variances = [0.03, 0.0]\n"
        );
        let p = RunConfig::from_toml(&text, "x.toml").unwrap().planning;
        let before = p.for_phase(false);
        assert_eq!(
            (before.action_cost, before.reading_variances()),
            (0.05, &[0.01, 0.0][..])
        );
        let after = p.for_phase(true);
        assert_eq!((after.action_cost, after.reading_variances()), (0.4, &[0.03, 0.0][..]));
        // Without solved-phase settings both phases plan alike.
        let same = RunConfig::from_toml(
            &format!("{EXACT}[planning.reading_noise]\nvariances = [0.01, 0.0]\n"),
            "x.toml",
        )
        .unwrap()
        .planning;
        assert_eq!(same.for_phase(true), same.for_phase(false));
        // The closed loop reads the state in both phases.
        let read = p.reading_the_state();
        assert!(read.for_phase(false).reading_variances().is_empty());
        assert!(read.for_phase(true).reading_variances().is_empty());
    }

    #[test]
    fn the_solved_action_cost_applies_once_a_trial_succeeded() {
        let c = RunConfig::from_toml("[planning]\naction_cost = 0.05\nsolved_action_cost = 0.2\n", "x.toml").unwrap();
        assert_eq!(c.planning.action_cost_now(false), 0.05);
        assert_eq!(c.planning.action_cost_now(true), 0.2);
        let c = RunConfig::from_toml("[planning]\naction_cost = 0.05\n", "x.toml").unwrap();
        assert_eq!(c.planning.action_cost_now(true), 0.05);
    }

    #[test]
    fn no_keys_give_every_part_s_default() {
        assert_eq!(RunConfig::from_toml("", "x.toml").unwrap(), RunConfig::default());
        // An empty table, or a table naming only its kind, is that kind's
        // default: there is one set of defaults, not one per way of
        // leaving a key out.
        let same = [
            ("[task]\n[features]\n[planning]\n[planning.rollout]\n", ""),
            ("[model]\nkind = \"dkl\"\n[model.dkl]\n", ""),
            ("[propagation]\nkind = \"ut\"\n", ""),
            (
                "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"sigma_points\" }\nmodel_stage = { kind = \"state\", points = { kind = \"unscented\" } }\nreward_features = { kind = \"exact\" }\n",
                "",
            ),
            ("[planning.optimiser]\nkind = \"adam\"\n", ""),
            (
                "[model]\nkind = \"se_gp\"\n[model.gp]\n[model.gp.standardize]\n",
                "[model]\nkind = \"se_gp\"\n",
            ),
            (
                "[model]\nkind = \"se_gp\"\n[propagation]\nkind = \"moment_matching\"\n[policy]\nkind = \"rbf\"\nsquash = \"sin\"\n",
                "[model]\nkind = \"se_gp\"\n[propagation]\nkind = \"moment_matching\"\npsd_tolerance = 1e-9\nrepair_tolerance = 1e-2\n[policy]\nkind = \"rbf\"\nsquash = \"sin\"\n",
            ),
        ];
        for (a, b) in same {
            let (x, y) = (
                RunConfig::from_toml(a, "a.toml").unwrap(),
                RunConfig::from_toml(b, "b.toml").unwrap(),
            );
            assert_eq!(x, y, "{a:?} against {b:?}");
        }
    }

    #[test]
    fn every_tagged_table_rejects_keys_of_another_kind() {
        let tables = [
            "[task]\nsuccess = { kind = \"terminated\", bogus = 1 }\n",
            "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"exact\", bogus = 1 }\n",
            "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"in_model_stage\", alpha = 1.0 }\n",
            "[propagation]\nkind = \"ut\"\npolicy_stage = { kind = \"sigma_points\", bogus = 1 }\n",
            "[propagation]\nkind = \"ut\"\nreward_features = { kind = \"exact\", alpha = 1.0 }\n",
            "[propagation]\nkind = \"ut\"\nmodel_stage = { kind = \"state\", points = { kind = \"unscented\", pairs = 3 } }\n",
            "[propagation]\nkind = \"ut\"\nbogus = 1\n",
            "[propagation]\nkind = \"moment_matching\"\nbogus = 1\n",
            "[model]\nkind = \"dkl\"\nbogus = 1\n",
            "[planning.optimiser]\nkind = \"adam\"\nbogus = 1\n",
        ];
        for text in tables {
            let err = RunConfig::from_toml(text, "x.toml").unwrap_err().to_string();
            assert!(err.contains("unknown field"), "{text:?}: {err}");
        }
    }
    #[test]
    fn a_missing_success_test_is_the_system_s_own() {
        let c = RunConfig::from_toml("", "x.toml").unwrap();
        assert_eq!(c.task.success, None);
        assert_eq!(c.success_test(), SuccessConfig::Terminated {});
        let pendulum = "[env.system]\nkind = \"pendulum\"\n[planning]\ninitial_mean = [1.0, 0.0, 0.0]\n\
                        initial_cov = [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]]\n\
                        [reward]\nkind = \"exponential\"\ntarget = [1.0, 0.0, 0.0]\n\
                        weight = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]\n";
        let c = RunConfig::from_toml(pendulum, "x.toml").unwrap();
        assert_eq!(c.success_test(), SuccessConfig::None {});
        let named = RunConfig::from_toml("[task]\nsuccess = { kind = \"not_terminated\" }\n", "x.toml").unwrap();
        assert_eq!(named.success_test(), SuccessConfig::NotTerminated {});
    }

    #[test]
    fn a_success_test_naming_a_coordinate_the_system_lacks_is_refused() {
        let in_box = |coords: &str| {
            format!(
                "[task.success]\nkind = \"in_box\"\ncoordinates = {coords}\nlow = [0.4]\nhigh = [0.6]\nlast_steps = 3\n"
            )
        };
        RunConfig::from_toml(&in_box("[0]"), "x.toml").expect("the position is coordinate 0");
        let err = RunConfig::from_toml(&in_box("[2]"), "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("task.success.coordinates") && err.contains("coordinate 2"),
            "{err}"
        );
        let err = RunConfig::from_toml(&in_box("[0, 1]"), "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("task.success") && err.contains("one of each end"), "{err}");
        let cart_pole =
            "[task.success]\nkind = \"cart_pole_upright\"\npole_length = 0.5\nmax_distance = 0.1\nlast_steps = 5\n";
        let err = RunConfig::from_toml(cart_pole, "x.toml").unwrap_err().to_string();
        assert!(err.contains("task.success") && err.contains("2 coordinates"), "{err}");
        let err = RunConfig::from_toml("[task.success]\nkind = \"return_at_least\"\nvalue = nan\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("task.success.value"), "{err}");
    }

    #[test]
    fn a_belief_and_horizon_left_out_are_the_system_s_resets_and_the_trial_length() {
        let mut c = RunConfig::from_toml("", "x.toml").unwrap();
        assert!(c.planning.initial_mean.is_empty() && c.planning.initial_cov.is_empty());
        let mut env = c.env.build().unwrap();
        c.resolve(env.as_mut()).unwrap();
        let (m, s) = (&c.planning.initial_mean, &c.planning.initial_cov);
        // Mountain car's reset: position uniform on [-0.6, -0.4], at rest.
        assert!((m[0] + 0.5).abs() < 0.02 && m[1] == 0.0, "{m:?}");
        let uniform = 0.2_f64.powi(2) / 12.0;
        assert!((s[0][0] / uniform - 1.0).abs() < 0.3, "{s:?}");
        // The velocity is fixed: its variance is the floor, a hundredth of
        // the half-width 0.07 of its box, squared.
        assert_eq!(s[1][1], (1e-2 * 0.07_f64).powi(2));
        assert_eq!((s[0][1], s[1][0]), (0.0, 0.0));
        // The horizon left out is the trial's length.
        assert_eq!(c.planning.horizon, Some(c.task.episode_steps));
        // A belief given is kept.
        let before = c.clone();
        c.resolve(env.as_mut()).unwrap();
        assert_eq!(c, before);
    }

    #[test]
    fn a_belief_is_given_whole_or_not_at_all() {
        let err = RunConfig::from_toml("[planning]\ninitial_cov = [[0.01, 0.0], [0.0, 0.01]]\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("planning.initial_mean") && err.contains("both"), "{err}");
        let err = RunConfig::from_toml("[planning]\ninitial_mean = [0.0, 0.0, 0.0]\ninitial_cov = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("planning.initial_mean") && err.contains("observations have 2"),
            "{err}"
        );
    }

    #[test]
    fn the_initial_belief_must_be_finite_symmetric_and_positive_semi_definite() {
        let belief = |mean: &str, cov: &str| format!("[planning]\ninitial_mean = {mean}\ninitial_cov = {cov}\n");
        let ok = belief("[-0.5, 0.0]", "[[0.01, 0.0], [0.0, 0.0]]");
        RunConfig::from_toml(&ok, "x.toml").expect("a zero variance is a fixed coordinate, not an error");
        // (mean, covariance, the key named, a phrase of the message); the
        // last has variances 1 and 1 with covariance 2, an eigenvalue of -1.
        let bad = [
            ("[-0.5, nan]", "[[0.01, 0.0], [0.0, 1e-6]]", "initial_mean", "finite"),
            ("[-0.5, 0.0]", "[[nan, 0.0], [0.0, 1e-6]]", "initial_cov", "finite"),
            ("[-0.5, 0.0]", "[[inf, 0.0], [0.0, 1e-6]]", "initial_cov", "finite"),
            (
                "[-0.5, 0.0]",
                "[[0.01, 0.001], [0.0, 1e-6]]",
                "initial_cov",
                "symmetric",
            ),
            (
                "[-0.5, 0.0]",
                "[[0.01, 0.0], [0.0, -1e-6]]",
                "initial_cov",
                "non-negative",
            ),
            ("[-0.5, 0.0]", "[[0.0, 0.0], [0.0, 0.0]]", "initial_cov", "not all zero"),
            (
                "[-0.5, 0.0]",
                "[[1.0, 2.0], [2.0, 1.0]]",
                "initial_cov",
                "positive semi-definite",
            ),
        ];
        for (mean, cov, key, phrase) in bad {
            assert_rejects_planning_key(&belief(mean, cov), key, phrase);
        }
    }
}

#[cfg(test)]
mod shipped {
    use super::RunConfig;

    /// Every shipped config parses and validates. Validating a Gymnasium
    /// config starts its Python environment, so without `PILCO_PYTHON` (an
    /// interpreter with gymnasium, made by `.ci/python-env`) those are only
    /// parsed.
    #[test]
    fn shipped_configs_parse() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs");
        let python = std::env::var_os("PILCO_PYTHON").is_some();
        let mut seen = 0;
        for entry in std::fs::read_dir(dir).expect("configs directory") {
            let path = entry.expect("entry").path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).expect("readable");
                let parsed: RunConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                if python || !matches!(parsed.env.system, envs::SystemConfig::Gymnasium(_)) {
                    RunConfig::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                } else {
                    eprintln!("{}: parsed only (PILCO_PYTHON is not set)", path.display());
                }
                seen += 1;
            }
        }
        assert!(seen >= 7);
    }

    /// `pilco run` without a config runs the shipped mountain-car DKL config.
    #[test]
    fn the_run_without_a_config_is_the_shipped_mountain_car_config() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/mountain_car_dkl.toml");
        let shipped = RunConfig::from_file(std::path::Path::new(path)).expect("shipped config");
        assert_eq!(shipped, RunConfig::mountain_car_dkl());
    }
}
