//! A fixed episode length.

use crate::EnvError;
use crate::env::{Bounds, Env, Episode, StepOutcome};

/// Truncates episodes after `max_steps` steps (of this wrapper, so outer
/// steps if it wraps an [`ActionRepeat`](super::ActionRepeat)). The inner
/// environment's own limit still applies, so this can shorten episodes; to
/// lengthen them, raise or remove the environment's `max_episode_steps`.
/// Stepping after the end is [`EnvError::EpisodeEnded`].
#[derive(Debug, Clone)]
pub struct TimeLimit<E> {
    inner: E,
    max_steps: usize,
    episode: Episode,
}

impl<E: Env> TimeLimit<E> {
    /// Episodes of at most `max_steps >= 1` steps.
    pub fn new(inner: E, max_steps: usize) -> Result<Self, EnvError> {
        if max_steps == 0 {
            return Err(EnvError::ZeroCount {
                what: "episode length",
                value: 0,
            });
        }
        Ok(Self {
            inner,
            max_steps,
            episode: Episode::new(),
        })
    }

    /// The episode length.
    pub fn max_steps(&self) -> usize {
        self.max_steps
    }

    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> usize {
        self.episode.steps()
    }

    super::inner_accessors!();
}

impl<E: Env> Env for TimeLimit<E> {
    super::forward_shape!();

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        self.inner.observation_bounds()
    }

    fn system_observation_bounds(&self) -> Option<Bounds<'_>> {
        self.inner.system_observation_bounds()
    }

    fn dt(&self) -> f64 {
        self.inner.dt()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        let observation = self.inner.reset(seed)?;
        self.episode.begin();
        Ok(observation)
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        let observation = self.inner.reset_to(state)?;
        self.episode.begin();
        Ok(observation)
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        // A bad action is reported as such even after the end, as by the
        // environments themselves.
        crate::env::check_action(action, self.inner.action_dim())?;
        self.episode.check_running()?;
        let mut outcome = self.inner.step_into(action, observation)?;
        let truncated = self.episode.record(outcome.terminated, Some(self.max_steps));
        outcome.truncated |= truncated;
        self.episode.end_if(&outcome);
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ActionRepeat, MountainCar};

    #[test]
    fn truncates_and_then_refuses() {
        let mut env = TimeLimit::new(MountainCar::new(), 3).unwrap();
        assert_eq!(env.step(&[0.0]), Err(EnvError::NotReset));
        env.reset(0).unwrap();
        assert!(!env.step(&[0.0]).unwrap().truncated);
        assert!(!env.step(&[0.0]).unwrap().truncated);
        assert_eq!(env.elapsed_steps(), 2);
        assert!(env.step(&[0.0]).unwrap().truncated);
        assert_eq!(env.step(&[0.0]), Err(EnvError::EpisodeEnded { terminated: false }));
        env.reset(0).unwrap();
        assert!(env.step(&[0.0]).is_ok());
    }

    #[test]
    fn counts_outer_steps() {
        let mut env = TimeLimit::new(ActionRepeat::new(MountainCar::new(), 4).unwrap(), 2).unwrap();
        env.reset(0).unwrap();
        env.step(&[0.0]).unwrap();
        assert!(env.step(&[0.0]).unwrap().truncated);
        assert_eq!(env.max_steps(), 2);
    }

    #[test]
    fn zero_length_rejected() {
        assert!(TimeLimit::new(MountainCar::new(), 0).is_err());
    }
}
