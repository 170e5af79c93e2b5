//! The pendulum swing-up, Gymnasium's `Pendulum-v1`.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::EnvError;
use crate::env::{Bounds, Env, Episode, StepOutcome, check_action, check_observation_buffer, check_state};
use crate::seeding;

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

const ACTION_LOW: [f64; 1] = [-MAX_TORQUE];
const ACTION_HIGH: [f64; 1] = [MAX_TORQUE];
const OBS_LOW: [f64; 3] = [-1.0, -1.0, -MAX_SPEED];
const OBS_HIGH: [f64; 3] = [1.0, 1.0, MAX_SPEED];

/// Settings of [`Pendulum`]; the defaults are Gymnasium's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PendulumConfig {
    /// Round the observation to `f32`, as Gymnasium's `float32` observation
    /// space does (default `true`). The state itself stays `f64`.
    pub round_observation_to_f32: bool,
    /// Square the torque in `f32` in the cost, as Gymnasium does with its
    /// `float32` actions (default `true`): `u^2 = f64(f32(u) * f32(u))`.
    pub square_torque_in_f32: bool,
    /// Episodes are truncated after this many steps (default `Some(200)`);
    /// `None` (`"none"` in a config) for no limit.
    #[serde(with = "crate::config::step_limit")]
    pub max_episode_steps: Option<usize>,
}

impl Default for PendulumConfig {
    fn default() -> Self {
        Self {
            round_observation_to_f32: true,
            square_torque_in_f32: true,
            max_episode_steps: Some(200),
        }
    }
}

/// Gymnasium's `Pendulum-v1`: state `(th, thdot)` with `th = 0` upright,
/// observation `(cos th, sin th, thdot)`, one torque in `[-2, 2]`.
///
/// One step with `u = clip(action, -2, 2)`, `g = 10`, `m = l = 1`,
/// `dt = 0.05`:
///
/// ```text
/// cost   = angle_normalize(th)^2 + 0.1 thdot^2 + 0.001 u^2    (pre-step state)
/// thdot += (3 g / (2 l) sin th + 3 / (m l^2) u) dt,  clipped to [-8, 8]
/// th    += thdot dt                                            (not wrapped)
/// reward = -cost
/// ```
///
/// with `angle_normalize(x) = ((x + pi) mod 2 pi) - pi` (floored modulo).
/// Reset: `th` uniform in `[-pi, pi)`, `thdot` uniform in `[-1, 1)`.
/// Never terminates; truncates after 200 steps.
#[derive(Debug, Clone)]
pub struct Pendulum {
    config: PendulumConfig,
    state: [f64; 2],
    episode: Episode,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

/// `((x + pi) mod 2 pi) - pi` with Python's floored modulo (result in
/// `[-pi, pi)`).
pub fn angle_normalize(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// The Gymnasium environment (default config).
    pub fn new() -> Self {
        Self::with_config(PendulumConfig::default())
    }

    /// An environment with the given settings.
    pub fn with_config(config: PendulumConfig) -> Self {
        Self {
            config,
            state: [PI, 0.0],
            episode: Episode::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &PendulumConfig {
        &self.config
    }

    fn observe(&self, observation: &mut [f64]) {
        let [th, thdot] = self.state;
        observation.copy_from_slice(&[th.cos(), th.sin(), thdot]);
        if self.config.round_observation_to_f32 {
            for o in observation {
                *o = *o as f32 as f64;
            }
        }
    }

    fn observation(&self) -> Vec<f64> {
        let mut o = vec![0.0; 3];
        self.observe(&mut o);
        o
    }
}

impl Env for Pendulum {
    fn obs_dim(&self) -> usize {
        3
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
        DT
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        let mut rng = seeding::reset_rng(seed);
        let th = seeding::uniform(&mut rng, -PI, PI);
        let thdot = seeding::uniform(&mut rng, -1.0, 1.0);
        self.state = [th, thdot];
        self.episode.begin();
        Ok(self.observation())
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(state, 2)?;
        self.state = [state[0], state[1]];
        self.episode.begin();
        Ok(self.observation())
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        check_action(action, 1)?;
        check_observation_buffer(observation, 3)?;
        self.episode.check_running()?;
        let [th, thdot] = self.state;
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let u2 = if self.config.square_torque_in_f32 {
            let u32 = u as f32;
            (u32 * u32) as f64
        } else {
            u * u
        };
        let cost = angle_normalize(th).powi(2) + 0.1 * (thdot * thdot) + 0.001 * u2;
        let new_thdot =
            (thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT).clamp(-MAX_SPEED, MAX_SPEED);
        let new_th = th + new_thdot * DT;
        self.state = [new_th, new_thdot];
        let truncated = self.episode.record(false, self.config.max_episode_steps);
        self.observe(observation);
        Ok(StepOutcome {
            reward: -cost,
            terminated: false,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_normalize_is_floored() {
        assert!((angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert!((angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-15);
        assert_eq!(angle_normalize(0.0), 0.0);
    }

    #[test]
    fn upright_at_rest_costs_the_torque_only() {
        let mut env = Pendulum::new();
        env.reset_to(&[0.0, 0.0]).unwrap();
        let s = env.step(&[1.0]).unwrap();
        assert!((s.reward + 0.001).abs() < 1e-15);
        // Clipped torque: 3 -> 2.
        env.reset_to(&[0.0, 0.0]).unwrap();
        let s = env.step(&[3.0]).unwrap();
        assert!((s.reward + 0.004).abs() < 1e-15);
        assert!((env.state()[1] - 6.0 * 0.05).abs() < 1e-15);
    }

    #[test]
    fn truncates_at_200_and_never_terminates() {
        let mut env = Pendulum::new();
        env.reset(1).unwrap();
        for i in 1..=200 {
            let s = env.step(&[0.5]).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, i == 200);
            assert!(s.observation[2].abs() <= 8.0);
        }
        assert!(env.step(&[0.0]).is_err());
    }

    #[test]
    fn reset_ranges() {
        let mut env = Pendulum::new();
        for seed in 0..50 {
            env.reset(seed).unwrap();
            let [th, thdot] = [env.state()[0], env.state()[1]];
            assert!((-PI..PI).contains(&th) && (-1.0..1.0).contains(&thdot));
        }
    }
}
