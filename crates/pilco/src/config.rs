//! The run configuration, read from TOML with every unknown key rejected.
//!
//! Each component's own crate owns its config struct (`envs::EnvConfig`,
//! `gp::GpConfig`, `policies::PolicyConfig`, `ut::StepConfig`,
//! `ut::RewardConfig`, `ad_core::optim::{AdamConfig, LbfgsConfig}`); this
//! module puts them together and checks the pairings no single crate can
//! see (moment matching needs an SE-GP and sine squashing, dimensions must
//! agree, ...). [`RunConfig::default`] is DKL-PILCO's mountain-car setup,
//! the same as `configs/mountain_car_dkl.toml` (a test keeps them equal);
//! `configs/` holds the shipped files.

use serde::{Deserialize, Serialize};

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
    fn default() -> Self {
        Self {
            seed: 0,
            env: default_env(),
            // Keep the policy that succeeded (the mountain-car config).
            task: TaskConfig {
                keep_successful_policy: true,
                ..TaskConfig::default()
            },
            // RBF centres spread three scaled units (the mountain-car config).
            features: FeatureConfig {
                centre_spread: 3.0,
                ..FeatureConfig::default()
            },
            // The thesis's deep kernel trained on the full batch (the
            // measured mountain-car setting, docs/results.md).
            model: ModelConfig::Dkl(DklModelConfig {
                dkl: dkl::DklConfig {
                    training: dkl::TrainConfig {
                        full_batch: true,
                        ..dkl::TrainConfig::default()
                    },
                    ..dkl::DklConfig::default()
                },
                ..DklModelConfig::default()
            }),
            // The UT with the policy stage by exact moments, one restart,
            // the action cost and 300 Adam steps: the measured mountain-car
            // setup of `configs/mountain_car_dkl.toml` (docs/results.md).
            propagation: PropagationConfig::Ut(UtPropagationConfig {
                policy_moments: PolicyMoments::Exact,
                ..UtPropagationConfig::default()
            }),
            policy: default_policy(),
            reward: default_reward(),
            planning: PlanningConfig {
                // Twice the reset's position spread, and the same spread in
                // scaled units on the velocity (docs/results.md, mountain
                // car), for a policy that reads a noisy position and pays
                // for the action it takes on the state itself.
                initial_cov: vec![vec![2.0 * 0.2 * 0.2 / 12.0, 0.0], vec![0.0, 2.4e-5]],
                policy_observation_noise: vec![0.01, 0.0],
                action_cost_on_state: true,
                restarts: 1,
                action_cost: 0.05,
                solved_action_cost: Some(0.4),
                optimiser: OptimiserConfig::Adam(ad_core::optim::AdamConfig {
                    learning_rate: 0.05,
                    max_iters: 300,
                    ..ad_core::optim::AdamConfig::default()
                }),
                ..PlanningConfig::default()
            },
        }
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
    /// What counts as solving the task.
    pub success: SuccessConfig,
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
            success: SuccessConfig::Terminated,
            keep_successful_policy: false,
        }
    }
}

/// What counts as solving the task, per environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SuccessConfig {
    /// The episode terminated (mountain car: the goal was reached).
    Terminated,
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
    /// Typical magnitude of each non-angle observation (default: all 1):
    /// the policy and the model see `x_i / scale_i`, so that lengthscales
    /// of order one fit every coordinate (mountain car: position ~0.5,
    /// velocity ~0.03, the default). Empty means all ones.
    pub scale: Vec<f64>,
    /// Spread of the RBF centres at initialisation, in scaled feature units:
    /// centres are drawn from `N(z(m0), centre_spread^2 I)` (default 1).
    pub centre_spread: f64,
}

impl Default for FeatureConfig {
    /// Mountain car's scales: position 0.5, velocity 0.03.
    fn default() -> Self {
        Self {
            angles: Vec::new(),
            scale: vec![0.5, 0.03],
            centre_spread: 1.0,
        }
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

/// Settings of the SE-GP dynamics model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SeGpModelConfig {
    /// The GP settings of every output (kernel must be `se_ard` for moment
    /// matching).
    pub gp: gp::GpConfig,
    /// Keep at most this many of the most recent transitions (default
    /// `None`: all).
    pub max_points: Option<usize>,
}

impl Default for SeGpModelConfig {
    fn default() -> Self {
        let mut gp = gp::GpConfig::default();
        // Mountain-car differences are O(1e-3) in velocity: standardise.
        gp.standardize.inputs = true;
        gp.standardize.targets = true;
        Self { gp, max_points: None }
    }
}

/// How beliefs are propagated (`kind = "ut" | "moment_matching"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PropagationConfig {
    /// The unscented transform (maths.md 4.1); `step.scheme` picks two-stage
    /// (default), single-stage, or the thesis's uncorrected Algorithm 3.
    Ut(UtPropagationConfig),
    /// PILCO's exact moment matching (maths.md 6, crate `mm`): needs the SE-GP
    /// model and an RBF or linear policy with sine squashing or none.
    MomentMatching(MmPropagationConfig),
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

impl Default for PropagationConfig {
    fn default() -> Self {
        PropagationConfig::Ut(UtPropagationConfig::default())
    }
}

/// Settings of UT propagation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UtPropagationConfig {
    /// The step (scheme, UT parameters per stage, model variance).
    pub step: ut::StepConfig,
    /// How the belief over the state becomes a belief over the features
    /// (angles as `sin, cos`) when the reward acts on the features
    /// (default [`RewardFeatures::Exact`]).
    pub reward_features: RewardFeatures,
    /// The UT parameters for moving the belief into feature space when
    /// `reward_features = "unscented"`.
    pub feature_ut: ut::UtParams,
    /// How the policy stage of the two-stage step forms the joint belief
    /// over state and action (default [`PolicyMoments::Unscented`]).
    pub policy_moments: PolicyMoments,
    /// Where the model stage draws its sigma points (default
    /// [`ModelStageSpace::State`]).
    pub model_stage: ModelStageSpace,
    /// With `model_stage = "features"`: the documented minimal repair of
    /// the Gaussian over the model inputs `[z, u]` when rounding made it
    /// slightly indefinite (smallest eigenvalue below
    /// `-planning.rollout.psd_tolerance * largest` but not below
    /// `-repair_tolerance * largest`): `(-smallest + psd_tolerance *
    /// largest) I` is added (no gradient flows through the shift) and the
    /// repair is counted in the plan report (`covariance_repairs` of the
    /// metrics); below that it is an error naming the step. Default
    /// `1e-2`; 0 turns repairs off. (That covariance is near-singular by
    /// construction: five features `(x, dx, dth, sin th, cos th)` of four
    /// states, and an action close to a function of them.)
    pub repair_tolerance: f64,
    /// Turn the model stage's sigma points by a fresh random rotation
    /// (Haar-distributed, one per prediction step) at every evaluation of
    /// the policy optimisation: the points keep the Gaussian's mean and
    /// covariance, but the optimiser cannot fit the policy to one
    /// orientation of the few points (a policy so fitted squeezes the
    /// predicted belief in the directions the points miss). Predictions
    /// outside the optimisation ([`crate::Planner::predict`]) and the
    /// comparison of the restarts use the unturned points. The model
    /// stage's points are those of the Gaussian over `(x, u)`, or over `x`
    /// for the single-stage scheme; a sigma-point policy stage of the
    /// two-stage scheme is not turned. Default `false`; needs the Adam
    /// optimiser (the objective becomes random, which a line search cannot
    /// take). On mountain car (docs/results.md) it lowers the predicted
    /// condition number before the goal (35.0 instead of 40.8) at a final
    /// return of 94.8 instead of 95.6.
    pub rotate_points: bool,
}

impl Default for UtPropagationConfig {
    fn default() -> Self {
        Self {
            step: ut::StepConfig::default(),
            reward_features: RewardFeatures::default(),
            feature_ut: ut::UtParams::default(),
            policy_moments: PolicyMoments::default(),
            model_stage: ModelStageSpace::default(),
            repair_tolerance: 1e-2,
            rotate_points: false,
        }
    }
}

impl UtPropagationConfig {
    /// Whether the model stage's points are drawn at random at every
    /// evaluation of the optimisation (turned, or a random set), so that
    /// the objective is random.
    pub fn draws_points(&self) -> bool {
        self.rotate_points || self.step.model_points.is_random()
    }
}

/// The space of the UT model stage's sigma points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelStageSpace {
    /// The Gaussian over `(x, u)`; the feature map (angles to `sin, cos`)
    /// is applied to each sigma point (maths.md 4.1). The default.
    #[default]
    State,
    /// The Gaussian over the model's inputs `[z, u]` (the features as
    /// PILCO approximates them, jointly Gaussian, from the exact
    /// `(sin, cos)` moments), and `cov(x, Delta)` by linear regression
    /// through that Gaussian, as moment matching forms it. Needs
    /// `policy_moments = "exact"` (the joint over the features comes from
    /// it).
    Features,
}

/// The policy stage of the two-stage UT step: how `m_u`, `S_u` and
/// `cov(x, u)` are computed from the state belief.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyMoments {
    /// Sigma points through the policy (maths.md 4.1 step 1, the thesis's
    /// choice). The default.
    #[default]
    Unscented,
    /// The policy's exact moments under the Gaussian (maths.md 6.1-6.3, crate
    /// `mm`: angles as `(sin, cos)`, RBF or linear policy, sine squashing);
    /// the model stage stays the unscented transform, so any model (the
    /// deep kernel included) can follow. With sigma points the optimiser
    /// only sees the policy at `2D + 1` states per step and the gradient
    /// reaches only the basis functions near them; the exact moments
    /// integrate over the whole belief (on the cart-pole swing-up the
    /// sigma-point policy stage found no swing-up, see docs/results.md).
    /// Needs an RBF or linear policy with sine squashing or none.
    Exact,
}

/// How the expected reward on features is computed from a Gaussian belief
/// over the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardFeatures {
    /// The exact mean and covariance of `(x_others, sin th, cos th)` under
    /// the Gaussian (maths.md 6.3, the moments moment matching uses), then the
    /// reward's closed form on that Gaussian. The default: with a wide
    /// angle belief the unscented transform puts single sigma points near
    /// the upright angle and reports reward the belief does not hold (the
    /// cart-pole optimiser learned to widen the belief instead of swinging
    /// up), while the exact moments shrink `E[cos th]` by `exp(-s2 / 2)`.
    #[default]
    Exact,
    /// The unscented transform with [`UtPropagationConfig::feature_ut`].
    Unscented,
}

/// Policy optimisation through the predicted trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanningConfig {
    /// Planning horizon `T` in (outer) steps (default 40).
    pub horizon: usize,
    /// Mean of the initial-state belief, in observation coordinates
    /// (default mountain car: `[-0.5, 0]`).
    pub initial_mean: Vec<f64>,
    /// Its covariance, row by row (default `diag(0.2^2 / 12, 1e-6)`: the
    /// spread of the uniform reset).
    pub initial_cov: Vec<Vec<f64>>,
    /// The optimiser of the policy parameters.
    pub optimiser: OptimiserConfig,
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
    pub solved_action_cost: Option<f64>,
    /// Variances of a zero-mean Gaussian noise on the state the policy
    /// observes in the prediction, one per state coordinate (observation
    /// units; default none). The predicted policy acts on `y = x + e`,
    /// `e ~ N(0, diag(r))` independent of `x`: its action moments are those
    /// at `N(m, S + R)` and `cov(x, u) = S (S + R)^-1 cov(y, u)` (the part
    /// of `y` that is `x`, by Gaussian conditioning). The optimiser then
    /// prefers policies whose action does not hinge on a precise reading of
    /// a coordinate, which is what keeps a policy's return under
    /// observation noise. The real trials are not disturbed. Needs the UT
    /// propagation with `policy_moments = "exact"` and the state model
    /// stage.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub policy_observation_noise: Vec<f64>,
    /// The reading-noise variances once a trial has succeeded (default:
    /// [`Self::policy_observation_noise`] throughout). The policies that
    /// are kept come from the optimisations after the first success; a
    /// larger reading noise there hardens them against observation noise
    /// without slowing the search for the goal before it. Same rules as
    /// [`Self::policy_observation_noise`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solved_policy_observation_noise: Option<Vec<f64>>,
    /// With a reading noise ([`Self::policy_observation_noise`] or
    /// [`Self::solved_policy_observation_noise`]), charge the action cost on
    /// the action the policy takes on the state itself (its moments at
    /// `N(m, S)`) instead of on the noisy reading (default false). The
    /// reading noise then shapes the predicted trajectory only: the
    /// spread of the action it adds, which the real trials (read without
    /// noise) never pay for, no longer counts as energy.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub action_cost_on_state: bool,
    /// With a reading noise, the share `w` of the objective predicted with
    /// the noisy reading (default 1): `J = w J_noisy + (1 - w) J_state`,
    /// `J_state` the prediction of the policy reading the state itself.
    /// Below 1 the optimiser still pays for an action that hinges on a
    /// precise reading, and also for energy the undisturbed closed loop
    /// wastes. Each evaluation then predicts twice.
    #[serde(skip_serializing_if = "is_one")]
    pub noisy_reading_share: f64,
    /// The share once a trial has succeeded (default:
    /// [`Self::noisy_reading_share`] throughout).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solved_noisy_reading_share: Option<f64>,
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

/// Whether `x` is the default share 1 (left out of the written TOML).
fn is_one(x: &f64) -> bool {
    *x == 1.0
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
    /// far succeeded: the solved phase's action cost, reading noise and
    /// share where they are given.
    pub fn for_phase(&self, solved: bool) -> Self {
        let mut now = self.clone();
        now.action_cost = self.action_cost_now(solved);
        if solved && let Some(r) = &self.solved_policy_observation_noise {
            now.policy_observation_noise = r.clone();
        }
        if solved && let Some(w) = self.solved_noisy_reading_share {
            now.noisy_reading_share = w;
        }
        now
    }

    /// These settings with the policy reading the state itself (no
    /// [`Self::policy_observation_noise`] in either phase): the closed loop
    /// as the real trials run it, for predictions set against them.
    pub fn reading_the_state(&self) -> Self {
        Self {
            policy_observation_noise: Vec::new(),
            solved_policy_observation_noise: None,
            action_cost_on_state: false,
            noisy_reading_share: 1.0,
            solved_noisy_reading_share: None,
            ..self.clone()
        }
    }
}

impl Default for PlanningConfig {
    fn default() -> Self {
        Self {
            horizon: 40,
            initial_mean: vec![-0.5, 0.0],
            initial_cov: vec![vec![0.2 * 0.2 / 12.0, 0.0], vec![0.0, 1e-6]],
            optimiser: OptimiserConfig::default(),
            restarts: 0,
            rollout: RolloutConfig::default(),
            action_cost: 0.0,
            solved_action_cost: None,
            policy_observation_noise: Vec::new(),
            solved_policy_observation_noise: None,
            action_cost_on_state: false,
            noisy_reading_share: 1.0,
            solved_noisy_reading_share: None,
        }
    }
}

/// The optimiser of the policy (`kind = "adam" | "lbfgs"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum OptimiserConfig {
    /// Adam (the thesis's choice).
    Adam(ad_core::optim::AdamConfig),
    /// L-BFGS (PILCO's choice).
    Lbfgs(ad_core::optim::LbfgsConfig),
}

impl Default for OptimiserConfig {
    fn default() -> Self {
        OptimiserConfig::Adam(ad_core::optim::AdamConfig {
            learning_rate: 0.05,
            max_iters: 150,
            ..ad_core::optim::AdamConfig::default()
        })
    }
}

impl RunConfig {
    /// Parses TOML; `origin` names the file in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self> {
        let config: RunConfig = toml::from_str(text).map_err(|e| PilcoError::ConfigParse {
            path: origin.to_string(),
            message: e.to_string().trim_end().replace('\n', " "),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and parses a TOML file.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| PilcoError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// The config as TOML (what a run directory records).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| PilcoError::value("<config>", e.to_string()))
    }

    /// Checks every value and every pairing of components.
    pub fn validate(&self) -> Result<()> {
        self.env
            .validate()
            .map_err(|e| PilcoError::value("env", e.to_string()))?;
        let t = &self.task;
        if t.initial_rollouts == 0 {
            return Err(PilcoError::value(
                "task.initial_rollouts",
                "must be at least 1 (the first model needs data)",
            ));
        }
        if t.random_rollout_steps < 2 {
            return Err(PilcoError::value("task.random_rollout_steps", "must be at least 2"));
        }
        if t.episode_steps == 0 {
            return Err(PilcoError::value("task.episode_steps", "must be at least 1"));
        }
        match &t.success {
            SuccessConfig::Terminated => {}
            SuccessConfig::CartPoleUpright {
                pole_length,
                max_distance,
                last_steps,
            } => {
                if !(*pole_length > 0.0) || !(*max_distance > 0.0) || *last_steps == 0 {
                    return Err(PilcoError::value(
                        "task.success",
                        "pole_length and max_distance must be positive, last_steps at least 1",
                    ));
                }
            }
            SuccessConfig::PendulumUpright { max_angle, last_steps } => {
                if !(*max_angle > 0.0) || *last_steps == 0 {
                    return Err(PilcoError::value(
                        "task.success",
                        "max_angle must be positive, last_steps at least 1",
                    ));
                }
            }
        }
        let p = &self.planning;
        if p.horizon == 0 {
            return Err(PilcoError::value("planning.horizon", "must be at least 1"));
        }
        if !(p.action_cost >= 0.0 && p.action_cost.is_finite()) {
            return Err(PilcoError::value(
                "planning.action_cost",
                format!("is {}; it must be finite and non-negative", p.action_cost),
            ));
        }
        if let Some(c) = p.solved_action_cost
            && !(c >= 0.0 && c.is_finite())
        {
            return Err(PilcoError::value(
                "planning.solved_action_cost",
                format!("is {c}; it must be finite and non-negative"),
            ));
        }
        let d = p.initial_mean.len();
        if d == 0 || p.initial_cov.len() != d || p.initial_cov.iter().any(|r| r.len() != d) {
            return Err(PilcoError::value(
                "planning.initial_cov",
                format!("must be {d} rows of {d} values, matching planning.initial_mean"),
            ));
        }
        let exact_state_stage = matches!(&self.propagation, PropagationConfig::Ut(u)
            if u.policy_moments == PolicyMoments::Exact && u.model_stage == ModelStageSpace::State);
        let readings = [
            ("planning.policy_observation_noise", Some(&p.policy_observation_noise)),
            (
                "planning.solved_policy_observation_noise",
                p.solved_policy_observation_noise.as_ref(),
            ),
        ];
        for (key, r) in readings {
            let Some(r) = r.filter(|r| !r.is_empty()) else {
                continue;
            };
            if r.len() != d || r.iter().any(|v| !(*v >= 0.0 && v.is_finite())) {
                return Err(PilcoError::value(
                    key,
                    format!("is {r:?}; it must be {d} finite, non-negative variances (one per state coordinate)"),
                ));
            }
            if !exact_state_stage {
                return Err(PilcoError::value(
                    key,
                    "needs [propagation] kind = \"ut\", policy_moments = \"exact\" and model_stage = \"state\"",
                ));
            }
        }
        let any_reading_noise = readings.iter().any(|(_, r)| r.is_some_and(|r| !r.is_empty()));
        let shares = [
            ("planning.noisy_reading_share", Some(p.noisy_reading_share)),
            ("planning.solved_noisy_reading_share", p.solved_noisy_reading_share),
        ];
        for (key, w) in shares {
            let Some(w) = w else { continue };
            if !(0.0..=1.0).contains(&w) {
                return Err(PilcoError::value(key, format!("is {w}; it must be a share in [0, 1]")));
            }
            if w < 1.0 && !any_reading_noise {
                return Err(PilcoError::value(
                    key,
                    "has no effect without planning.policy_observation_noise (the policy then reads the state itself)",
                ));
            }
        }
        if p.action_cost_on_state && !any_reading_noise {
            return Err(PilcoError::value(
                "planning.action_cost_on_state",
                "has no effect without planning.policy_observation_noise (the policy then reads the state itself)",
            ));
        }
        let f = &self.features;
        if !f.scale.is_empty() && f.scale.len() != d {
            return Err(PilcoError::value(
                "features.scale",
                format!("has {} values; give one per observation ({d}) or none", f.scale.len()),
            ));
        }
        if f.scale.iter().any(|s| !(*s > 0.0 && s.is_finite())) {
            return Err(PilcoError::value(
                "features.scale",
                "every scale must be positive and finite",
            ));
        }
        if !(f.centre_spread > 0.0 && f.centre_spread.is_finite()) {
            return Err(PilcoError::value(
                "features.centre_spread",
                "must be positive and finite",
            ));
        }
        if let Some(&bad) = self.features.angles.iter().find(|&&a| a >= d) {
            return Err(PilcoError::value(
                "features.angles",
                format!("index {bad} is outside the {d}-dimensional state"),
            ));
        }
        match &p.optimiser {
            OptimiserConfig::Adam(a) => a
                .validate()
                .map_err(|e| PilcoError::value("planning.optimiser", e.to_string()))?,
            OptimiserConfig::Lbfgs(l) => l
                .validate()
                .map_err(|e| PilcoError::value("planning.optimiser", e.to_string()))?,
        }
        let tol = p.rollout.psd_tolerance;
        if !(tol >= 0.0 && tol.is_finite()) {
            return Err(PilcoError::value(
                "planning.rollout.psd_tolerance",
                format!("must be finite and non-negative, got {tol}"),
            ));
        }
        match &self.model {
            ModelConfig::SeGp(m) => {
                m.gp.validate()
                    .map_err(|e| PilcoError::value("model.gp", e.to_string()))?;
                if m.max_points == Some(0) {
                    return Err(PilcoError::value("model.max_points", "must be at least 1 when set"));
                }
            }
            ModelConfig::Dkl(m) => {
                m.dkl
                    .validate()
                    .map_err(|e| PilcoError::value("model.dkl", e.to_string()))?;
                if m.max_points == Some(0) {
                    return Err(PilcoError::value("model.max_points", "must be at least 1 when set"));
                }
            }
        }
        match &self.propagation {
            PropagationConfig::Ut(u) => {
                u.step
                    .validate()
                    .map_err(|e| PilcoError::value("propagation.step", e.to_string()))?;
                u.feature_ut
                    .validate("feature")
                    .map_err(|e| PilcoError::value("propagation.feature_ut", e.to_string()))?;
                if !(0.0..1.0).contains(&u.repair_tolerance) {
                    return Err(PilcoError::value(
                        "propagation.repair_tolerance",
                        "must be in [0, 1) (0: no repairs)",
                    ));
                }
                if u.step.model_points.is_random() && u.rotate_points {
                    return Err(PilcoError::value(
                        "propagation.rotate_points",
                        "turns a fixed point set; random_symmetric points are drawn afresh at every evaluation already: set rotate_points = false",
                    ));
                }
                if u.draws_points() && !matches!(self.planning.optimiser, OptimiserConfig::Adam(_)) {
                    let (key, what) = if u.rotate_points {
                        ("propagation.rotate_points", "makes the objective random")
                    } else {
                        (
                            "propagation.step.model_points",
                            "are random (redrawn at every evaluation)",
                        )
                    };
                    return Err(PilcoError::value(
                        key,
                        format!(
                            "{what}, which L-BFGS's line search cannot take: needs planning.optimiser.kind = \"adam\""
                        ),
                    ));
                }
                if u.policy_moments == PolicyMoments::Exact {
                    if u.step.scheme != ut::Scheme::TwoStage {
                        return Err(PilcoError::value(
                            "propagation.policy_moments",
                            "is \"exact\", which replaces the policy stage of the two-stage step: needs propagation.step.scheme = \"two_stage\"",
                        ));
                    }
                    self.check_policy_has_moments("propagation.policy_moments = \"exact\"")?;
                } else if u.model_stage == ModelStageSpace::Features {
                    return Err(PilcoError::value(
                        "propagation.model_stage",
                        "is \"features\", which needs the joint over the features from propagation.policy_moments = \"exact\"",
                    ));
                }
            }
            PropagationConfig::MomentMatching(m) => {
                if !(m.psd_tolerance >= 0.0 && m.psd_tolerance.is_finite()) {
                    return Err(PilcoError::value(
                        "propagation.psd_tolerance",
                        "must be finite and non-negative",
                    ));
                }
                if !(0.0..1.0).contains(&m.repair_tolerance) {
                    return Err(PilcoError::value(
                        "propagation.repair_tolerance",
                        "must be in [0, 1) (0: no repairs)",
                    ));
                }
                self.check_moment_matching_pairing()?;
            }
        }
        self.policy
            .validate()
            .map_err(|e| PilcoError::value("policy", e.to_string()))?;
        let reward = self
            .reward
            .build()
            .map_err(|e| PilcoError::value("reward", e.to_string()))?;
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

    #[test]
    fn exact_policy_moments_need_a_policy_with_moments_and_two_stages() {
        let exact = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\n";
        // tanh squashing: no closed form.
        let tanh = format!("{exact}[policy]\nkind = \"rbf\"\nsquash = \"tanh\"\n");
        let err = RunConfig::from_toml(&tanh, "x.toml").unwrap_err().to_string();
        assert!(err.contains("policy.squash") && err.contains("policy_moments"), "{err}");
        let ok = format!("{exact}[policy]\nkind = \"rbf\"\nsquash = \"sin\"\n");
        RunConfig::from_toml(&ok, "x.toml").unwrap();
        let single = ok.replace(
            "kind = \"ut\"\n",
            "kind = \"ut\"\nstep = { scheme = \"single_stage\" }\n",
        );
        let err = RunConfig::from_toml(&single, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.policy_moments") && err.contains("two_stage"),
            "{err}"
        );
    }

    #[test]
    fn bad_values_name_the_key() {
        let err = RunConfig::from_toml("[planning]\nhorizon = 0\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("planning.horizon"), "{err}");
        let err = RunConfig::from_toml("[task]\ninitial_rollouts = 0\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("task.initial_rollouts"), "{err}");
        let err = RunConfig::from_toml("[propagation]\nkind = \"ut\"\nrepair_tolerance = 1.5\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("propagation.repair_tolerance"), "{err}");
        let err = RunConfig::from_toml("[planning]\nsolved_action_cost = -0.1\n", "x.toml").unwrap_err();
        assert!(err.to_string().contains("planning.solved_action_cost"), "{err}");
    }

    #[test]
    fn a_gauss_hermite_model_stage_is_configurable() {
        let text = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\n[propagation.step]\nmodel_points = { kind = \"gauss_hermite\", points_per_dim = 3 }\n";
        let c = RunConfig::from_toml(text, "x.toml").unwrap();
        let PropagationConfig::Ut(u) = &c.propagation else {
            panic!("not ut")
        };
        assert_eq!(u.step.model_points, ut::PointSet::GaussHermite { points_per_dim: 3 });
        let err = RunConfig::from_toml(&text.replace("= 3", "= 4"), "x.toml").unwrap_err();
        assert!(err.to_string().contains("propagation.step"), "{err}");
        assert!(err.to_string().contains("3 or 5 points per dimension"), "{err}");
    }

    #[test]
    fn rotated_points_need_adam() {
        let exact = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\nrotate_points = true\n";
        let c = RunConfig::from_toml(exact, "x.toml").unwrap();
        assert!(matches!(&c.propagation, PropagationConfig::Ut(u) if u.rotate_points));
        let lbfgs = format!("{exact}[planning.optimiser]\nkind = \"lbfgs\"\n");
        let err = RunConfig::from_toml(&lbfgs, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.rotate_points") && err.contains("adam"),
            "{err}"
        );
    }

    #[test]
    fn policy_observation_noise_is_checked() {
        let exact = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\n";
        let c = RunConfig::from_toml(
            &format!("{exact}[planning]\npolicy_observation_noise = [0.01, 0.0]\n"),
            "x.toml",
        )
        .unwrap();
        assert_eq!(c.planning.policy_observation_noise, vec![0.01, 0.0]);
        // A config without it writes no key (run caches keyed by the TOML
        // stay valid); both phases' keys are checked alike.
        let plain = RunConfig::from_toml(exact, "x.toml").unwrap().to_toml().unwrap();
        for key in ["policy_observation_noise", "solved_policy_observation_noise"] {
            assert!(!plain.contains(key), "{plain}");
            for bad in ["[0.01]", "[-0.1, 0.0]"] {
                assert_rejects_planning_key(&format!("{exact}[planning]\n{key} = {bad}\n"), key, "2 finite");
            }
            let sigma = format!(
                "[propagation]\nkind = \"ut\"\npolicy_moments = \"unscented\"\n[planning]\n{key} = [0.01, 0.0]\n"
            );
            assert_rejects_planning_key(&sigma, key, "policy_moments = \"exact\"");
        }
        assert!(!plain.contains("action_cost_on_state"), "{plain}");
        let alone = format!("{exact}[planning]\naction_cost_on_state = true\n");
        let err = RunConfig::from_toml(&alone, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("planning.action_cost_on_state") && err.contains("policy_observation_noise"),
            "{err}"
        );
    }

    #[test]
    fn random_points_need_adam_and_are_not_turned() {
        let text = "[propagation]\nkind = \"ut\"\npolicy_moments = \"unscented\"\n[propagation.step]\nscheme = \"single_stage\"\nmodel_points = { kind = \"random_symmetric\", pairs = 4 }\n";
        let c = RunConfig::from_toml(text, "x.toml").unwrap();
        assert!(matches!(&c.propagation, PropagationConfig::Ut(u) if u.draws_points() && !u.rotate_points));
        let lbfgs = format!("{text}[planning.optimiser]\nkind = \"lbfgs\"\n");
        let err = RunConfig::from_toml(&lbfgs, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.step.model_points") && err.contains("adam"),
            "{err}"
        );
        let turned = text.replace("policy_moments", "rotate_points = true\npolicy_moments");
        let err = RunConfig::from_toml(&turned, "x.toml").unwrap_err().to_string();
        assert!(
            err.contains("propagation.rotate_points") && err.contains("drawn afresh"),
            "{err}"
        );
        let err = RunConfig::from_toml(&text.replace("pairs = 4", "pairs = 0"), "x.toml").unwrap_err();
        assert!(err.to_string().contains("need 1 to 10000 pairs"), "{err}");
    }

    #[test]
    fn a_reading_noise_in_the_solved_phase_alone_allows_the_state_s_charge() {
        let exact = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\n";
        // A reading noise in the solved phase alone is enough for the
        // state's charge.
        let text =
            format!("{exact}[planning]\nsolved_policy_observation_noise = [0.02, 0.0]\naction_cost_on_state = true\n");
        let c = RunConfig::from_toml(&text, "x.toml").unwrap();
        assert_eq!(c.planning.solved_policy_observation_noise, Some(vec![0.02, 0.0]));
        assert_eq!(RunConfig::from_toml(&c.to_toml().unwrap(), "y.toml").unwrap(), c);
    }

    #[test]
    fn the_noisy_reading_share_is_checked() {
        let exact = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\n";
        let plain = RunConfig::from_toml(exact, "x.toml").unwrap().to_toml().unwrap();
        let noisy = format!("{exact}[planning]\npolicy_observation_noise = [0.01, 0.0]\n");
        for key in ["noisy_reading_share", "solved_noisy_reading_share"] {
            assert!(!plain.contains(key), "{plain}");
            for bad in ["-0.1", "1.5", "nan"] {
                assert_rejects_planning_key(&format!("{noisy}{key} = {bad}\n"), key, "[0, 1]");
            }
            assert_rejects_planning_key(&format!("{exact}[planning]\n{key} = 0.5\n"), key, "no effect");
        }
        let phased = RunConfig::from_toml(&format!("{noisy}solved_noisy_reading_share = 0.5\n"), "x.toml").unwrap();
        assert_eq!(phased.planning.for_phase(false).noisy_reading_share, 1.0);
        assert_eq!(phased.planning.for_phase(true).noisy_reading_share, 0.5);
        let c = RunConfig::from_toml(&format!("{noisy}noisy_reading_share = 0.5\n"), "x.toml").unwrap();
        assert_eq!(c.planning.noisy_reading_share, 0.5);
        let mut read = c.clone();
        read.planning = c.planning.reading_the_state();
        read.validate().unwrap();
    }

    #[test]
    fn each_phase_plans_with_its_own_cost_and_reading_noise() {
        let exact = "[propagation]\nkind = \"ut\"\npolicy_moments = \"exact\"\n";
        let text = format!(
            "{exact}[planning]\naction_cost = 0.05\nsolved_action_cost = 0.4\npolicy_observation_noise = [0.01, 0.0]\nsolved_policy_observation_noise = [0.03, 0.0]\n"
        );
        let p = RunConfig::from_toml(&text, "x.toml").unwrap().planning;
        let before = p.for_phase(false);
        assert_eq!(
            (before.action_cost, before.policy_observation_noise.clone()),
            (0.05, vec![0.01, 0.0])
        );
        let after = p.for_phase(true);
        assert_eq!(
            (after.action_cost, after.policy_observation_noise.clone()),
            (0.4, vec![0.03, 0.0])
        );
        // Without solved-phase settings both phases plan alike.
        let same = RunConfig::from_toml(
            &format!("{exact}[planning]\npolicy_observation_noise = [0.01, 0.0]\n"),
            "x.toml",
        )
        .unwrap()
        .planning;
        assert_eq!(same.for_phase(true), same.for_phase(false));
        // The closed loop reads the state in both phases.
        let read = p.reading_the_state();
        assert!(read.for_phase(false).policy_observation_noise.is_empty());
        assert!(read.for_phase(true).policy_observation_noise.is_empty());
    }

    #[test]
    fn the_solved_action_cost_applies_once_a_trial_succeeded() {
        let c = RunConfig::from_toml("[planning]\naction_cost = 0.05\nsolved_action_cost = 0.2\n", "x.toml").unwrap();
        assert_eq!(c.planning.action_cost_now(false), 0.05);
        assert_eq!(c.planning.action_cost_now(true), 0.2);
        let c = RunConfig::from_toml("[planning]\naction_cost = 0.05\n", "x.toml").unwrap();
        assert_eq!(c.planning.action_cost_now(true), 0.05);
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

    /// `pilco run` without a config is the shipped mountain-car DKL config.
    #[test]
    fn the_default_is_the_shipped_mountain_car_config() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/mountain_car_dkl.toml");
        let shipped = RunConfig::from_file(std::path::Path::new(path)).expect("shipped config");
        assert_eq!(shipped, RunConfig::default());
    }
}
