//! The cart-pole swing-up of the PILCO benchmark (maths.md 8.2,
//! `scenarios/cartPole` of the original PILCO code).

use serde::{Deserialize, Serialize};

use crate::EnvError;
use crate::env::{Bounds, Env, Episode, StepOutcome, check_action, check_observation_buffer, check_state};
use crate::ode;
use crate::seeding;

/// Settings of [`CartPole`]; the defaults are the PILCO benchmark's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CartPoleConfig {
    /// Cart mass `M` in kg (default 0.5).
    pub cart_mass: f64,
    /// Pole mass `m` in kg (default 0.5), a uniform rod.
    pub pole_mass: f64,
    /// Pole length `l` in m (default 0.5).
    pub pole_length: f64,
    /// Friction `b` between cart and ground in N/(m/s) (default 0.1).
    pub friction: f64,
    /// Gravity `g` in m/s^2 (default 9.82).
    pub gravity: f64,
    /// Force limit in N: the force is clipped to `[-max_force, max_force]`
    /// (default 10).
    pub max_force: f64,
    /// Control period in s, force held constant over it (default 0.1).
    pub dt: f64,
    /// Runge-Kutta 4 substeps per control period (default 100, `h = 1 ms`:
    /// one period then agrees with a converged solution to below 1e-9 for
    /// angular velocities up to 15 rad/s, and to about 1e-11 near rest; the
    /// error falls as `substeps^-4`).
    pub substeps: usize,
    /// Width `c` of the saturating reward (default 0.25 m).
    pub reward_width: f64,
    /// Episodes are truncated after this many steps (default `Some(40)`: the
    /// 4 s horizon); `None` (`"none"` in a config) for no limit.
    #[serde(with = "crate::config::step_limit")]
    pub max_episode_steps: Option<usize>,
    /// Mean of the Gaussian initial state `(x, dx, dth, th)` (default 0:
    /// cart centred, pole hanging, at rest).
    pub initial_mean: [f64; 4],
    /// Standard deviations of the initial state (default 0.1 each, PILCO's
    /// `S0 = diag(0.1^2)`).
    pub initial_std: [f64; 4],
}

impl Default for CartPoleConfig {
    fn default() -> Self {
        Self {
            cart_mass: 0.5,
            pole_mass: 0.5,
            pole_length: 0.5,
            friction: 0.1,
            gravity: 9.82,
            max_force: 10.0,
            dt: 0.1,
            substeps: 100,
            reward_width: 0.25,
            max_episode_steps: Some(40),
            initial_mean: [0.0; 4],
            initial_std: [0.1; 4],
        }
    }
}

impl CartPoleConfig {
    /// Check every parameter's domain.
    pub fn validate(&self) -> Result<(), EnvError> {
        let positive = [
            ("cart_mass", self.cart_mass),
            ("pole_mass", self.pole_mass),
            ("pole_length", self.pole_length),
            ("max_force", self.max_force),
            ("dt", self.dt),
            ("reward_width", self.reward_width),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(EnvError::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite and positive",
                });
            }
        }
        let non_negative = [("friction", self.friction), ("gravity", self.gravity)];
        for (name, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(EnvError::InvalidParameter {
                    name,
                    value,
                    reason: "must be finite and non-negative",
                });
            }
        }
        if self.substeps == 0 {
            return Err(EnvError::ZeroCount {
                what: "substeps",
                value: 0,
            });
        }
        if self.max_episode_steps == Some(0) {
            return Err(EnvError::ZeroCount {
                what: "max_episode_steps",
                value: 0,
            });
        }
        for i in 0..4 {
            let (m, s) = (self.initial_mean[i], self.initial_std[i]);
            if !(m.is_finite() && s.is_finite() && s >= 0.0) {
                return Err(EnvError::InvalidParameter {
                    name: "initial_mean / initial_std",
                    value: if m.is_finite() { s } else { m },
                    reason: "means must be finite, standard deviations finite and non-negative",
                });
            }
        }
        Ok(())
    }
}

/// The PILCO cart-pole: a cart on a track with a pole (a uniform rod) on a
/// free hinge. State and observation `(x, dx, dth, th)` (the order of
/// PILCO's `dynamics_cp.m`), `th = 0` hanging down, `pi` upright, not
/// wrapped; one horizontal force in `[-10, 10]` N.
///
/// With force `f`, cart mass `M`, pole mass `m`, length `l`, friction `b`:
///
/// ```text
/// ddx  = ( 2 m l dth^2 sin th + 3 m g sin th cos th + 4 f - 4 b dx )
///        / ( 4 (M + m) - 3 m cos^2 th )
/// ddth = ( -3 m l dth^2 sin th cos th - 6 (M + m) g sin th - 6 (f - b dx) cos th )
///        / ( 4 l (M + m) - 3 m l cos^2 th )
/// ```
///
/// integrated over each control period (force held, zero-order hold) with
/// [`CartPoleConfig::substeps`] Runge-Kutta 4 steps.
///
/// Reward (the environment's own, on the state after the step): the
/// saturating reward of maths.md 7 on the distance `d` of the pole tip
/// `(x + l sin th, -l cos th)` to the upright target `(0, l)`,
/// `r = exp(-d^2 / (2 c^2))`, `c = 0.25`, in `(0, 1]` (see [`tip_reward`]).
/// PILCO's cost is `1 - r`. Never terminates; truncates after 40 steps
/// (4 s). Reset: Gaussian `N(0, 0.1^2 I)`.
#[derive(Debug, Clone)]
pub struct CartPole {
    config: CartPoleConfig,
    state: [f64; 4],
    episode: Episode,
    action_low: [f64; 1],
    action_high: [f64; 1],
}

impl CartPole {
    /// The PILCO benchmark (default config).
    pub fn new() -> Self {
        Self::build(CartPoleConfig::default())
    }

    /// An environment with the given settings, checked by
    /// [`CartPoleConfig::validate`].
    pub fn with_config(config: CartPoleConfig) -> Result<Self, EnvError> {
        config.validate()?;
        Ok(Self::build(config))
    }

    fn build(config: CartPoleConfig) -> Self {
        Self {
            config,
            state: [0.0; 4],
            episode: Episode::new(),
            action_low: [-config.max_force],
            action_high: [config.max_force],
        }
    }

    /// The settings.
    pub fn config(&self) -> &CartPoleConfig {
        &self.config
    }

    /// Time derivative of the state `(x, dx, dth, th)` under force `f`
    /// (no clipping here).
    pub fn derivative(&self, state: &[f64; 4], force: f64) -> [f64; 4] {
        derivative(&self.config, state, force)
    }
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

fn derivative(c: &CartPoleConfig, z: &[f64; 4], f: f64) -> [f64; 4] {
    let [_, dx, dth, th] = *z;
    let (big_m, m, l, b, g) = (c.cart_mass, c.pole_mass, c.pole_length, c.friction, c.gravity);
    let (s, co) = th.sin_cos();
    let total = big_m + m;
    let den = 4.0 * total - 3.0 * m * co * co;
    let ddx = (2.0 * m * l * dth * dth * s + 3.0 * m * g * s * co + 4.0 * f - 4.0 * b * dx) / den;
    let ddth = (-3.0 * m * l * dth * dth * s * co - 6.0 * total * g * s - 6.0 * (f - b * dx) * co) / (l * den);
    [dx, ddx, ddth, dth]
}

/// The saturating reward `exp(-d^2 / (2 c^2))` of the pole tip's distance
/// `d` to the upright target, for state `(x, dx, dth, th)`, pole length
/// `l` and width `c`:
/// `d^2 = (x + l sin th)^2 + (l cos th + l)^2`, which equals
/// `(z - z*)^T C^T C (z - z*)` of maths.md 8.2.
pub fn tip_reward(state: &[f64; 4], pole_length: f64, width: f64) -> f64 {
    let [x, _, _, th] = *state;
    let l = pole_length;
    let (s, co) = th.sin_cos();
    let d2 = (x + l * s).powi(2) + (l * co + l).powi(2);
    (-0.5 * d2 / (width * width)).exp()
}

impl Env for CartPole {
    fn obs_dim(&self) -> usize {
        4
    }

    fn action_dim(&self) -> usize {
        1
    }

    fn state_dim(&self) -> usize {
        4
    }

    fn action_bounds(&self) -> Bounds<'_> {
        Bounds {
            low: &self.action_low,
            high: &self.action_high,
        }
    }

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        None
    }

    fn dt(&self) -> f64 {
        self.config.dt
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        let mut rng = seeding::reset_rng(seed);
        let c = &self.config;
        self.state = std::array::from_fn(|i| c.initial_mean[i] + c.initial_std[i] * seeding::standard_normal(&mut rng));
        self.episode.begin();
        Ok(self.state.to_vec())
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(state, 4)?;
        self.state = [state[0], state[1], state[2], state[3]];
        self.episode.begin();
        Ok(self.state.to_vec())
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        check_action(action, 1)?;
        check_observation_buffer(observation, 4)?;
        self.episode.check_running()?;
        let max = self.config.max_force;
        let force = action[0].clamp(-max, max);
        let config = self.config;
        self.state = ode::rk4(
            |z| derivative(&config, z, force),
            self.state,
            config.dt,
            config.substeps,
        );
        let reward = tip_reward(&self.state, config.pole_length, config.reward_width);
        let truncated = self.episode.record(false, config.max_episode_steps);
        observation.copy_from_slice(&self.state);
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
    use std::f64::consts::PI;

    #[test]
    fn hanging_at_rest_is_an_equilibrium() {
        let env = CartPole::new();
        assert_eq!(env.derivative(&[0.3, 0.0, 0.0, 0.0], 0.0), [0.0; 4]);
    }

    #[test]
    fn reward_is_one_upright_at_the_centre() {
        assert!((tip_reward(&[0.0, 0.0, 0.0, PI], 0.5, 0.25) - 1.0).abs() < 1e-15);
        // Hanging: d = 2 l = 1.
        let r = tip_reward(&[0.0, 0.0, 0.0, 0.0], 0.5, 0.25);
        assert!((r - (-0.5f64 / 0.0625).exp()).abs() < 1e-15);
    }

    #[test]
    fn reward_matches_the_augmented_quadratic_form() {
        // (z - z*)^T C^T C (z - z*) with z = (x, dx, dth, sin th, cos th).
        let (l, c) = (0.5, 0.25);
        for &(x, th) in &[(0.3, 1.0), (-1.0, 2.5), (0.0, -0.7)] {
            let (s, co) = f64::sin_cos(th);
            let e = [x + l * s, -l * co - l];
            let d2 = e[0] * e[0] + e[1] * e[1];
            let r = (-0.5 * d2 / (c * c)).exp();
            assert!((tip_reward(&[x, 0.0, 0.0, th], l, c) - r).abs() < 1e-15);
        }
    }

    #[test]
    fn force_is_clipped() {
        let mut a = CartPole::new();
        let mut b = CartPole::new();
        a.reset_to(&[0.0; 4]).unwrap();
        b.reset_to(&[0.0; 4]).unwrap();
        assert_eq!(a.step(&[25.0]).unwrap(), b.step(&[10.0]).unwrap());
    }

    #[test]
    fn bad_configs_are_rejected() {
        let config = CartPoleConfig {
            pole_length: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            CartPole::with_config(config),
            Err(EnvError::InvalidParameter {
                name: "pole_length",
                ..
            })
        ));
        let config = CartPoleConfig {
            substeps: 0,
            ..Default::default()
        };
        assert!(CartPole::with_config(config).is_err());
    }

    #[test]
    fn truncates_after_four_seconds() {
        let mut env = CartPole::new();
        env.reset(0).unwrap();
        let steps = (0..).take_while(|_| !env.step(&[1.0]).unwrap().truncated).count();
        assert_eq!(steps + 1, 40);
    }
}
