//! Mountain car with a continuous force, exactly Gymnasium's
//! `MountainCarContinuous-v0` (maths.md 8.1).

use serde::{Deserialize, Serialize};

use crate::EnvError;
use crate::env::{Bounds, Env, Episode, StepOutcome, check_action, check_observation_buffer};
use crate::seeding;

const MIN_ACTION: f64 = -1.0;
const MAX_ACTION: f64 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const GOAL_VELOCITY: f64 = 0.0;
const POWER: f64 = 0.0015;

const ACTION_LOW: [f64; 1] = [MIN_ACTION];
const ACTION_HIGH: [f64; 1] = [MAX_ACTION];
const OBS_LOW: [f64; 2] = [MIN_POSITION, -MAX_SPEED];
const OBS_HIGH: [f64; 2] = [MAX_POSITION, MAX_SPEED];

/// Settings of [`MountainCar`]; the defaults are Gymnasium's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MountainCarConfig {
    /// Round the stored state to `f32` after every step, as Gymnasium does
    /// (default `true`). The rounding is part of the system Gymnasium
    /// simulates: with it the trajectories match Gymnasium's bit for bit.
    /// With `false` the system is the same equations in pure `f64`, and the
    /// observation is the `f64` state (also at reset).
    pub round_state_to_f32: bool,
    /// Episodes are truncated after this many steps (default `Some(999)`,
    /// Gymnasium's `max_episode_steps`); `None` (`"none"` in a config) for no limit.
    #[serde(with = "crate::config::step_limit")]
    pub max_episode_steps: Option<usize>,
}

impl Default for MountainCarConfig {
    fn default() -> Self {
        Self {
            round_state_to_f32: true,
            max_episode_steps: Some(999),
        }
    }
}

/// Gymnasium's `MountainCarContinuous-v0`: a car in a valley, state
/// `(position, velocity)`, one force in `[-1, 1]`.
///
/// One step, in `f64`, with `force = min(max(action, -1), 1)`:
///
/// ```text
/// velocity += force * 0.0015 - 0.0025 * cos(3 * position)
/// velocity  = clip(velocity, -0.07, 0.07)
/// position += velocity
/// position  = clip(position, -1.2, 0.6)
/// if position == -1.2 and velocity < 0: velocity = 0
/// terminated = position >= 0.45 and velocity >= 0
/// reward = -0.1 * action^2 + (100 if terminated else 0)    (unclipped action)
/// state = (f32(position), f32(velocity))                   (if rounding is on)
/// ```
///
/// The termination test and the wall reset see the unrounded values, as in
/// Gymnasium. The observation is the stored state; at reset, the state is
/// kept in `f64` (position uniform in `[-0.6, -0.4)`, velocity 0) and the
/// observation is its `f32` rounding. Episodes truncate after 999 steps.
/// There is no physical time: [`Env::dt`] is 1 (one step).
#[derive(Debug, Clone)]
pub struct MountainCar {
    config: MountainCarConfig,
    state: [f64; 2],
    episode: Episode,
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCar {
    /// The Gymnasium environment (default config).
    pub fn new() -> Self {
        Self::with_config(MountainCarConfig::default())
    }

    /// An environment with the given settings.
    pub fn with_config(config: MountainCarConfig) -> Self {
        Self {
            config,
            state: [-0.5, 0.0],
            episode: Episode::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &MountainCarConfig {
        &self.config
    }

    fn observe(&self, observation: &mut [f64]) {
        if self.config.round_state_to_f32 {
            for (o, s) in observation.iter_mut().zip(self.state) {
                *o = s as f32 as f64;
            }
        } else {
            observation.copy_from_slice(&self.state);
        }
    }

    fn observation(&self) -> Vec<f64> {
        let mut o = vec![0.0; 2];
        self.observe(&mut o);
        o
    }
}

/// Python's `min(max(a, lo), hi)`, branch for branch.
#[inline]
fn clip_like_python(a: f64, lo: f64, hi: f64) -> f64 {
    let a = if lo > a { lo } else { a };
    if hi < a { hi } else { a }
}

impl Env for MountainCar {
    fn obs_dim(&self) -> usize {
        2
    }

    fn action_dim(&self) -> usize {
        1
    }

    fn state_dim(&self) -> usize {
        2
    }

    fn action_bounds(&self) -> Bounds<'_> {
        Bounds {
            low: &ACTION_LOW,
            high: &ACTION_HIGH,
        }
    }

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        Some(Bounds {
            low: &OBS_LOW,
            high: &OBS_HIGH,
        })
    }

    fn dt(&self) -> f64 {
        1.0
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        let mut rng = seeding::reset_rng(seed);
        self.state = [seeding::uniform(&mut rng, -0.6, -0.4), 0.0];
        self.episode.begin();
        Ok(self.observation())
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        crate::env::check_state(state, 2)?;
        self.state = [state[0], state[1]];
        self.episode.begin();
        Ok(self.observation())
    }

    #[inline]
    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        check_action(action, 1)?;
        check_observation_buffer(observation, 2)?;
        self.episode.check_running()?;
        let a = action[0];
        let force = clip_like_python(a, MIN_ACTION, MAX_ACTION);
        let [mut position, mut velocity] = self.state;
        velocity += force * POWER - 0.0025 * (3.0 * position).cos();
        velocity = velocity.clamp(-MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = position.clamp(MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        let mut reward = if terminated { 100.0 } else { 0.0 };
        reward -= a * a * 0.1;
        self.state = if self.config.round_state_to_f32 {
            [position as f32 as f64, velocity as f32 as f64]
        } else {
            [position, velocity]
        };
        let truncated = self.episode.record(terminated, self.config.max_episode_steps);
        self.observe(observation);
        Ok(StepOutcome {
            reward,
            terminated,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_clip() {
        assert_eq!(clip_like_python(3.0, -1.0, 1.0), 1.0);
        assert_eq!(clip_like_python(-3.0, -1.0, 1.0), -1.0);
        assert_eq!(clip_like_python(0.25, -1.0, 1.0), 0.25);
    }

    #[test]
    fn reset_is_seeded_and_in_range() {
        let mut env = MountainCar::new();
        let a = env.reset(5).unwrap();
        let s = env.state().to_vec();
        assert_eq!(env.reset(5).unwrap(), a);
        assert!((-0.6..-0.4).contains(&s[0]));
        assert_eq!(s[1], 0.0);
        assert_eq!(a[0], s[0] as f32 as f64);
        assert_ne!(env.reset(6).unwrap(), a);
    }

    #[test]
    fn stored_state_is_f32() {
        let mut env = MountainCar::new();
        env.reset_to(&[-0.5123456789, 0.001]).unwrap();
        let step = env.step(&[0.3]).unwrap();
        for &s in env.state() {
            assert_eq!(s, s as f32 as f64);
        }
        assert_eq!(step.observation, env.state());
    }

    #[test]
    fn rounding_off_keeps_f64() {
        let config = MountainCarConfig {
            round_state_to_f32: false,
            ..Default::default()
        };
        let mut env = MountainCar::with_config(config);
        let obs = env.reset_to(&[-0.5123456789, 0.001]).unwrap();
        assert_eq!(obs, vec![-0.5123456789, 0.001]);
        env.step(&[0.3]).unwrap();
        assert_ne!(env.state()[0], env.state()[0] as f32 as f64);
    }

    #[test]
    fn truncates_at_999() {
        let mut env = MountainCar::new();
        env.reset_to(&[-0.5, 0.0]).unwrap();
        for i in 1..=999 {
            let s = env.step(&[0.0]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, i == 999, "step {i}");
        }
        assert_eq!(env.step(&[0.0]), Err(EnvError::EpisodeEnded { terminated: false }));
    }

    #[test]
    fn bad_actions_are_errors_and_leave_the_state() {
        let mut env = MountainCar::new();
        assert_eq!(env.step(&[0.0]), Err(EnvError::NotReset));
        env.reset(0).unwrap();
        let before = env.state().to_vec();
        assert!(matches!(
            env.step(&[f64::NAN]),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
        assert!(matches!(
            env.step(&[0.0, 0.0]),
            Err(EnvError::ActionLength { expected: 1, found: 2 })
        ));
        assert!(matches!(
            env.step_into(&[0.0], &mut [0.0; 3]),
            Err(EnvError::ObservationLength { .. })
        ));
        assert_eq!(env.state(), &before[..]);
    }
}
