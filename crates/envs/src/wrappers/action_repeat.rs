//! Repeat each action for `k` inner steps.

use crate::EnvError;
use crate::env::{Bounds, Env, StepOutcome};

/// Applies each action `k` times to the inner environment: one outer step
/// is `k` inner steps, the reward is their sum (added in order from 0), the
/// observation is the last one, and [`Env::dt`] is `k` times the inner
/// period. The repetition stops early, with the inner flags, when the
/// inner episode ends.
#[derive(Debug, Clone)]
pub struct ActionRepeat<E> {
    inner: E,
    repeat: usize,
}

impl<E: Env> ActionRepeat<E> {
    /// Repeat every action `repeat >= 1` times.
    pub fn new(inner: E, repeat: usize) -> Result<Self, EnvError> {
        if repeat == 0 {
            return Err(EnvError::ZeroCount {
                what: "action repeat",
                value: 0,
            });
        }
        Ok(Self { inner, repeat })
    }

    /// The repeat count `k`.
    pub fn repeat(&self) -> usize {
        self.repeat
    }

    super::inner_accessors!();
}

impl<E: Env> Env for ActionRepeat<E> {
    super::forward_shape!();

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        self.inner.observation_bounds()
    }

    fn system_observation_bounds(&self) -> Option<Bounds<'_>> {
        self.inner.system_observation_bounds()
    }

    fn dt(&self) -> f64 {
        self.inner.dt() * self.repeat as f64
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        self.inner.reset(seed)
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.inner.reset_to(state)
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        let mut total = StepOutcome {
            reward: 0.0,
            terminated: false,
            truncated: false,
        };
        for _ in 0..self.repeat {
            let outcome = self.inner.step_into(action, observation)?;
            total.reward += outcome.reward;
            total.terminated = outcome.terminated;
            total.truncated = outcome.truncated;
            if outcome.done() {
                break;
            }
        }
        Ok(total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MountainCar, Pendulum};

    #[test]
    fn zero_repeat_is_an_error() {
        assert!(matches!(
            ActionRepeat::new(MountainCar::new(), 0),
            Err(EnvError::ZeroCount { .. })
        ));
    }

    #[test]
    fn dt_scales() {
        let env = ActionRepeat::new(Pendulum::new(), 4).unwrap();
        assert!((env.dt() - 0.2).abs() < 1e-15);
        assert_eq!(env.repeat(), 4);
    }

    #[test]
    fn stops_at_the_inner_limit() {
        // Pendulum truncates after 200 inner steps: 66 outer steps of 3
        // are 198, the 67th stops after 2.
        let mut env = ActionRepeat::new(Pendulum::new(), 3).unwrap();
        env.reset(0).unwrap();
        for _ in 0..66 {
            assert!(!env.step(&[0.0]).unwrap().truncated);
        }
        assert!(env.step(&[0.0]).unwrap().truncated);
        assert!(env.step(&[0.0]).is_err());
    }
}
