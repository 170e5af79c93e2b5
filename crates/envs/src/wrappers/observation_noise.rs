//! Uniform noise on the observation.

use rand_xoshiro::Xoshiro256PlusPlus;

use crate::EnvError;
use crate::env::{Bounds, Env, StepOutcome};
use crate::seeding::{self, stream};

/// Adds independent `U[-sigma, sigma)` noise to every observation component
/// (at reset and after every step); the inner state and reward are not
/// disturbed, so [`Env::state`] stays the true state.
///
/// The observation bounds widen by `sigma` on each side. The generator is
/// re-seeded at every [`Env::reset`] from `(noise_seed, reset seed)`;
/// [`Env::reset_to`] keeps the current stream going. With `sigma = 0` the
/// observation is passed through untouched (bit-identical).
#[derive(Debug, Clone)]
pub struct ObservationNoise<E> {
    inner: E,
    sigma: f64,
    noise_seed: u64,
    rng: Xoshiro256PlusPlus,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
}

impl<E: Env> ObservationNoise<E> {
    /// Noise of half-width `sigma` (finite, `>= 0`) from generator seed
    /// `noise_seed`.
    pub fn new(inner: E, sigma: f64, noise_seed: u64) -> Result<Self, EnvError> {
        super::check_sigma(sigma)?;
        let bounds = inner.observation_bounds().map(|b| {
            (
                b.low.iter().map(|l| l - sigma).collect(),
                b.high.iter().map(|h| h + sigma).collect(),
            )
        });
        Ok(Self {
            inner,
            sigma,
            noise_seed,
            rng: seeding::stream_rng(noise_seed, stream::OBSERVATION_NOISE),
            bounds,
        })
    }

    /// The noise half-width `sigma`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    fn disturb(&mut self, observation: &mut [f64]) {
        if self.sigma != 0.0 {
            for o in observation {
                *o += seeding::symmetric(&mut self.rng, self.sigma);
            }
        }
    }

    super::inner_accessors!();
}

impl<E: Env> Env for ObservationNoise<E> {
    super::forward_shape!();

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        self.bounds.as_ref().map(|(low, high)| Bounds { low, high })
    }

    fn dt(&self) -> f64 {
        self.inner.dt()
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        self.rng = seeding::stream_rng(seeding::derive_seed(self.noise_seed, seed), stream::OBSERVATION_NOISE);
        let mut observation = self.inner.reset(seed)?;
        self.disturb(&mut observation);
        Ok(observation)
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        let mut observation = self.inner.reset_to(state)?;
        self.disturb(&mut observation);
        Ok(observation)
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        let outcome = self.inner.step_into(action, observation)?;
        self.disturb(observation);
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MountainCar, Pendulum};

    #[test]
    fn noise_is_bounded_and_state_is_clean() {
        let mut env = ObservationNoise::new(Pendulum::new(), 0.05, 3).unwrap();
        let obs = env.reset(2).unwrap();
        let th = env.state()[0];
        assert!((obs[0] - th.cos()).abs() <= 0.05 + 1e-7);
        assert!(obs[0] != th.cos() as f32 as f64);
        for _ in 0..20 {
            let s = env.step(&[1.0]).unwrap();
            let [th, thdot] = [env.state()[0], env.state()[1]];
            let clean = [th.cos(), th.sin(), thdot];
            for (o, c) in s.observation.iter().zip(clean) {
                assert!((o - c).abs() <= 0.05 + 1e-6);
            }
        }
        let b = env.observation_bounds().unwrap();
        assert_eq!(b.high[2], 8.05);
    }

    #[test]
    fn invalid_sigma() {
        assert!(ObservationNoise::new(MountainCar::new(), -1.0, 0).is_err());
    }
}
