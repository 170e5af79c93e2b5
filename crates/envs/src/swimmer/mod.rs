//! The swimmer: Gymnasium's MuJoCo `Swimmer-v5`, re-implemented from the
//! compiled model (maths.md 8.2, `testdata/gymnasium/swimmer_model.json`).
//!
//! The tree follows the physics: [`model`] holds the compiled constants,
//! the kinematics, the mass matrix and the bias forces; [`fluid`] MuJoCo's
//! inertia-box fluid model; [`limits`] the joint limits as MuJoCo's soft
//! constraints and the constrained solve; [`dynamics`] the acceleration and
//! MuJoCo's RK4 integrator. Against MuJoCo 4.0.1 (Gymnasium's recorded
//! trajectories) one control step agrees to about 1e-14, with or without
//! an active joint limit.

pub mod dynamics;
pub mod fluid;
pub mod limits;
pub mod model;

use serde::{Deserialize, Serialize};

use crate::EnvError;
use crate::env::{Bounds, Env, Episode, StepOutcome, check_action, check_observation_buffer, check_state};
use crate::seeding;
use dynamics::Dynamics;
use model::{Dofs, NQ, NU, TIMESTEP};

const ACTION_LOW: [f64; NU] = [-1.0; NU];
const ACTION_HIGH: [f64; NU] = [1.0; NU];

/// Settings of [`Swimmer`]; the defaults are Gymnasium's `Swimmer-v5`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SwimmerConfig {
    /// Weight of the forward velocity in the reward (default 1).
    pub forward_reward_weight: f64,
    /// Weight of the control cost `|a|^2` (default 1e-4).
    pub ctrl_cost_weight: f64,
    /// Half-width of the uniform reset noise on every `qpos` and `qvel`
    /// component (default 0.1).
    pub reset_noise_scale: f64,
    /// Leave `x` and `y` out of the observation (default `true`: the
    /// observation is `qpos[2..5] ++ qvel`, 8 numbers; with `false` it is
    /// `qpos ++ qvel`, 10).
    pub exclude_current_positions_from_observation: bool,
    /// Integrator steps of 0.01 s per control step (default 4: dt = 0.04 s).
    pub frame_skip: usize,
    /// Episodes are truncated after this many steps (default `Some(1000)`,
    /// Gymnasium's `max_episode_steps`); `None` (`"none"` in a config) for no limit.
    #[serde(with = "crate::config::step_limit")]
    pub max_episode_steps: Option<usize>,
}

impl Default for SwimmerConfig {
    fn default() -> Self {
        Self {
            forward_reward_weight: 1.0,
            ctrl_cost_weight: 1e-4,
            reset_noise_scale: 0.1,
            exclude_current_positions_from_observation: true,
            frame_skip: 4,
            max_episode_steps: Some(1000),
        }
    }
}

impl SwimmerConfig {
    /// Check every parameter's domain.
    pub fn validate(&self) -> Result<(), EnvError> {
        let finite = [
            ("forward_reward_weight", self.forward_reward_weight),
            ("ctrl_cost_weight", self.ctrl_cost_weight),
        ];
        for (name, value) in finite {
            if !value.is_finite() {
                return Err(EnvError::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite",
                });
            }
        }
        if !(self.reset_noise_scale.is_finite() && self.reset_noise_scale >= 0.0) {
            return Err(EnvError::InvalidParameter {
                name: "reset_noise_scale",
                value: self.reset_noise_scale,
                reason: "must be finite and non-negative",
            });
        }
        if self.frame_skip == 0 {
            return Err(EnvError::ZeroCount {
                what: "frame_skip",
                value: 0,
            });
        }
        if self.max_episode_steps == Some(0) {
            return Err(EnvError::ZeroCount {
                what: "max_episode_steps",
                value: 0,
            });
        }
        Ok(())
    }
}

/// Gymnasium's `Swimmer-v5`: three capsules linked by two actuated hinges,
/// swimming in the plane through a viscous fluid.
///
/// - State ([`Env::state`], 10 numbers): `qpos = (x, y, theta, theta_1,
///   theta_2)` then `qvel`, the torso's position and heading and the two
///   joint angles (limited to +-100 degrees), and their rates.
/// - Observation: `qpos[2..5] ++ qvel` (8 numbers; see
///   [`SwimmerConfig::exclude_current_positions_from_observation`]).
/// - Action: two controls in `[-1, 1]` (clipped, as MuJoCo clamps `ctrl` to
///   `ctrlrange`), torques `150 * a` on the hinges.
/// - Reward: `w_f (x_after - x_before) / dt - w_c |a|^2`, the control cost
///   on the action as given (Gymnasium does not clip it either); never
///   terminates; truncated after 1000 steps.
/// - Reset: `qpos` and `qvel` uniform in `[-0.1, 0.1)` around zero, drawn
///   from the seeded generator (not numpy's stream: the states differ from
///   Gymnasium's for the same seed, their distribution does not).
/// - Dynamics: exactly the compiled MuJoCo model (see the module
///   documentation and [`model`], [`fluid`], [`limits`]), advanced by
///   `frame_skip = 4` steps of MuJoCo's RK4 at 0.01 s.
///
/// ```
/// use envs::{Env, Swimmer};
///
/// let mut env = Swimmer::new();
/// let obs = env.reset(0).unwrap();
/// assert_eq!(obs.len(), 8);
/// let step = env.step(&[1.0, -1.0]).unwrap();
/// assert!(step.reward.is_finite() && !step.terminated);
/// assert!((env.dt() - 0.04).abs() < 1e-15);
/// ```
#[derive(Debug, Clone)]
pub struct Swimmer {
    config: SwimmerConfig,
    dynamics: Dynamics,
    /// `qpos ++ qvel`.
    state: [f64; 2 * NQ],
    episode: Episode,
    limit_active: bool,
}

impl Default for Swimmer {
    fn default() -> Self {
        Self::new()
    }
}

impl Swimmer {
    /// Gymnasium's `Swimmer-v5` (default config).
    pub fn new() -> Self {
        Self::build(SwimmerConfig::default())
    }

    /// A swimmer with the given settings (checked).
    pub fn with_config(config: SwimmerConfig) -> Result<Self, EnvError> {
        config.validate()?;
        Ok(Self::build(config))
    }

    fn build(config: SwimmerConfig) -> Self {
        Self {
            config,
            dynamics: Dynamics::swimmer(),
            state: [0.0; 2 * NQ],
            episode: Episode::new(),
            limit_active: false,
        }
    }

    /// The settings.
    pub fn config(&self) -> &SwimmerConfig {
        &self.config
    }

    /// Joint positions `(x, y, theta, theta_1, theta_2)`.
    pub fn qpos(&self) -> &[f64] {
        &self.state[..NQ]
    }

    /// Joint velocities.
    pub fn qvel(&self) -> &[f64] {
        &self.state[NQ..]
    }

    /// Whether a joint-limit constraint was active at any integrator stage
    /// of the last step (the steps where MuJoCo's constraint solver acts).
    pub fn limit_was_active(&self) -> bool {
        self.limit_active
    }

    fn observe(&self, observation: &mut [f64]) {
        let skip = if self.config.exclude_current_positions_from_observation {
            2
        } else {
            0
        };
        observation.copy_from_slice(&self.state[skip..]);
    }

    fn observation(&self) -> Vec<f64> {
        let mut o = vec![0.0; self.obs_dim()];
        self.observe(&mut o);
        o
    }
}

impl Env for Swimmer {
    fn obs_dim(&self) -> usize {
        if self.config.exclude_current_positions_from_observation {
            2 * NQ - 2
        } else {
            2 * NQ
        }
    }

    fn action_dim(&self) -> usize {
        NU
    }

    fn state_dim(&self) -> usize {
        2 * NQ
    }

    fn action_bounds(&self) -> Bounds<'_> {
        Bounds {
            low: &ACTION_LOW,
            high: &ACTION_HIGH,
        }
    }

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        None
    }

    fn dt(&self) -> f64 {
        TIMESTEP * self.config.frame_skip as f64
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        let mut rng = seeding::reset_rng(seed);
        let s = self.config.reset_noise_scale;
        for x in self.state.iter_mut() {
            *x = seeding::uniform(&mut rng, -s, s);
        }
        self.limit_active = false;
        self.episode.begin();
        Ok(self.observation())
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(state, 2 * NQ)?;
        self.state.copy_from_slice(state);
        self.limit_active = false;
        self.episode.begin();
        Ok(self.observation())
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        check_action(action, NU)?;
        check_observation_buffer(observation, self.obs_dim())?;
        self.episode.check_running()?;
        let ctrl = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        let mut q = Dofs::from_column_slice(&self.state[..NQ]);
        let mut v = Dofs::from_column_slice(&self.state[NQ..]);
        let x_before = q[0];
        let mut limited = false;
        let step = self.episode.steps() + 1;
        for _ in 0..self.config.frame_skip {
            limited |= self
                .dynamics
                .rk4_step(&mut q, &mut v, &ctrl, TIMESTEP)
                .map_err(|e| EnvError::NotPositiveDefinite { what: e.what, step })?;
        }
        if let Some(index) = q.iter().chain(&v).position(|x| !x.is_finite()) {
            return Err(EnvError::SimulationDiverged { step, index });
        }
        self.state[..NQ].copy_from_slice(q.as_slice());
        self.state[NQ..].copy_from_slice(v.as_slice());
        self.limit_active = limited;
        let velocity = (q[0] - x_before) / self.dt();
        let ctrl_cost = self.config.ctrl_cost_weight * (action[0] * action[0] + action[1] * action[1]);
        let reward = self.config.forward_reward_weight * velocity - ctrl_cost;
        let truncated = self.episode.record(false, self.config.max_episode_steps);
        self.observe(observation);
        Ok(StepOutcome {
            reward,
            terminated: false,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reset_is_seeded_and_in_range() {
        let mut env = Swimmer::new();
        let a = env.reset(3).unwrap();
        assert_eq!(env.reset(3).unwrap(), a);
        assert!(env.state().iter().all(|x| (-0.1..0.1).contains(x)));
        assert_eq!(a, env.state()[2..].to_vec());
        assert_ne!(env.reset(4).unwrap(), a);
    }

    #[test]
    fn full_observation_option() {
        let config = SwimmerConfig {
            exclude_current_positions_from_observation: false,
            ..Default::default()
        };
        let mut env = Swimmer::with_config(config).unwrap();
        assert_eq!(env.obs_dim(), 10);
        let obs = env.reset(0).unwrap();
        assert_eq!(obs, env.state());
    }

    #[test]
    fn truncates_at_1000_and_checks_input() {
        let mut env = Swimmer::new();
        assert_eq!(env.step(&[0.0, 0.0]), Err(EnvError::NotReset));
        env.reset(0).unwrap();
        let before = env.state().to_vec();
        assert!(matches!(
            env.step(&[0.0, f64::NAN]),
            Err(EnvError::NonFiniteAction { index: 1, .. })
        ));
        assert!(matches!(
            env.step(&[0.0]),
            Err(EnvError::ActionLength { expected: 2, found: 1 })
        ));
        assert_eq!(env.state(), &before[..]);
        for i in 1..=1000 {
            let s = env.step(&[0.0, 0.0]).unwrap();
            assert_eq!(s.truncated, i == 1000);
        }
        assert!(env.step(&[0.0, 0.0]).is_err());
    }

    #[test]
    fn actions_are_clipped_but_costed_as_given() {
        let mut a = Swimmer::new();
        let mut b = Swimmer::new();
        a.reset(1).unwrap();
        b.reset(1).unwrap();
        let sa = a.step(&[3.0, -2.0]).unwrap();
        let sb = b.step(&[1.0, -1.0]).unwrap();
        assert_eq!(sa.observation, sb.observation);
        let cost = |u: [f64; 2]| 1e-4 * (u[0] * u[0] + u[1] * u[1]);
        assert!((sb.reward - sa.reward - (cost([3.0, -2.0]) - cost([1.0, -1.0]))).abs() < 1e-12);
    }

    #[test]
    fn bad_configs_are_rejected() {
        for config in [
            SwimmerConfig {
                frame_skip: 0,
                ..Default::default()
            },
            SwimmerConfig {
                reset_noise_scale: -1.0,
                ..Default::default()
            },
            SwimmerConfig {
                ctrl_cost_weight: f64::NAN,
                ..Default::default()
            },
        ] {
            assert!(Swimmer::with_config(config).is_err());
        }
    }

    #[test]
    fn huge_velocities_diverge_with_an_error_and_leave_the_state() {
        let mut env = Swimmer::new();
        let mut s = [0.0; 10];
        s[7] = 1e200;
        env.reset_to(&s).unwrap();
        let r = env.step(&[0.0, 0.0]);
        // The first stage's acceleration overflows, the next stage's angles
        // are NaN and so is their mass matrix: an error, not a NaN state.
        assert_eq!(
            r,
            Err(EnvError::NotPositiveDefinite {
                what: "mass matrix",
                step: 1
            })
        );
        assert_eq!(env.state(), &s[..]);
    }
}
