//! Uniform noise on the action.

use rand_xoshiro::Xoshiro256PlusPlus;

use crate::EnvError;
use crate::env::{Bounds, Env, StepOutcome};
use crate::seeding::{self, stream};

/// Adds independent `U[-sigma, sigma)` noise to every action component
/// before the inner environment sees (and clips) it: the policy's action is
/// disturbed, the system is not.
///
/// The noise generator is `Xoshiro256PlusPlus`, re-seeded at every
/// [`Env::reset`] from `(noise_seed, reset seed)`, so an episode's noise is
/// a function of the two seeds; [`Env::reset_to`] keeps the current stream
/// going. With `sigma = 0` the action is passed through untouched, so the
/// trajectory is bit-identical to the unwrapped one.
#[derive(Debug, Clone)]
pub struct ActionNoise<E> {
    inner: E,
    sigma: f64,
    noise_seed: u64,
    rng: Xoshiro256PlusPlus,
    noisy: Vec<f64>,
}

impl<E: Env> ActionNoise<E> {
    /// Noise of half-width `sigma` (finite, `>= 0`) from generator seed
    /// `noise_seed`.
    pub fn new(inner: E, sigma: f64, noise_seed: u64) -> Result<Self, EnvError> {
        super::check_sigma(sigma)?;
        let noisy = vec![0.0; inner.action_dim()];
        Ok(Self {
            inner,
            sigma,
            noise_seed,
            rng: seeding::stream_rng(noise_seed, stream::ACTION_NOISE),
            noisy,
        })
    }

    /// The noise half-width `sigma`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    super::inner_accessors!();
}

impl<E: Env> Env for ActionNoise<E> {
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
        self.rng = seeding::stream_rng(seeding::derive_seed(self.noise_seed, seed), stream::ACTION_NOISE);
        self.inner.reset(seed)
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.inner.reset_to(state)
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        if self.sigma == 0.0 {
            return self.inner.step_into(action, observation);
        }
        // Check here so that a bad action does not consume noise.
        crate::env::check_action(action, self.noisy.len())?;
        for (n, &a) in self.noisy.iter_mut().zip(action) {
            *n = a + seeding::symmetric(&mut self.rng, self.sigma);
        }
        self.inner.step_into(&self.noisy, observation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MountainCar;

    #[test]
    fn invalid_sigma() {
        for s in [-0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                ActionNoise::new(MountainCar::new(), s, 0),
                Err(EnvError::InvalidSigma { .. })
            ));
        }
    }

    #[test]
    fn noise_is_bounded_and_seeded() {
        // Mountain car's reward is -0.1 a^2 with the noisy, unclipped action.
        let mut env = ActionNoise::new(MountainCar::new(), 0.2, 9).unwrap();
        env.reset(1).unwrap();
        let r1: Vec<f64> = (0..50).map(|_| env.step(&[0.5]).unwrap().reward).collect();
        env.reset(1).unwrap();
        let r2: Vec<f64> = (0..50).map(|_| env.step(&[0.5]).unwrap().reward).collect();
        assert_eq!(r1, r2);
        for r in &r1 {
            let a = (-r / 0.1).sqrt();
            assert!((0.3 - 1e-12..=0.7 + 1e-12).contains(&a), "a = {a}");
        }
        assert!(r1.iter().any(|&r| r != r1[0]));
    }

    #[test]
    fn bad_actions_still_rejected() {
        let mut env = ActionNoise::new(MountainCar::new(), 0.2, 9).unwrap();
        env.reset(1).unwrap();
        assert!(matches!(env.step(&[f64::NAN]), Err(EnvError::NonFiniteAction { .. })));
        assert!(matches!(env.step(&[]), Err(EnvError::ActionLength { .. })));
    }
}
