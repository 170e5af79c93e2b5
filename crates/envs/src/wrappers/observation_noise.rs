//! Uniform noise on the observation.

use rand_xoshiro::Xoshiro256PlusPlus;

use crate::EnvError;
use crate::env::{Bounds, Env, StepOutcome};
use crate::seeding::{self, stream};

/// Adds independent `U[-sigma, sigma)` noise to every observation component
/// (at reset and after every step); the inner state and reward are not
/// disturbed, so [`Env::state`] stays the true state. With
/// [`with_weights`](Self::with_weights) component `i` gets
/// `U[-w_i sigma, w_i sigma)` instead (sensors of different quality; a zero
/// weight leaves that component clean).
///
/// The observation bounds widen by `w_i sigma` on each side. The generator is
/// re-seeded at every [`Env::reset`] from `(noise_seed, reset seed)`;
/// [`Env::reset_to`] keeps the current stream going. With `sigma = 0` the
/// observation is passed through untouched (bit-identical).
#[derive(Debug, Clone)]
pub struct ObservationNoise<E> {
    inner: E,
    sigma: f64,
    /// Per-component multipliers of `sigma` (all 1 unless given).
    weights: Vec<f64>,
    noise_seed: u64,
    rng: Xoshiro256PlusPlus,
    bounds: Option<(Vec<f64>, Vec<f64>)>,
}

impl<E: Env> ObservationNoise<E> {
    /// Noise of half-width `sigma` (finite, `>= 0`) from generator seed
    /// `noise_seed`.
    pub fn new(inner: E, sigma: f64, noise_seed: u64) -> Result<Self, EnvError> {
        let weights = vec![1.0; inner.obs_dim()];
        Self::with_weights(inner, sigma, &weights, noise_seed)
    }

    /// Noise of half-width `weights[i] * sigma` on component `i`: one
    /// finite, non-negative weight per observation component.
    pub fn with_weights(inner: E, sigma: f64, weights: &[f64], noise_seed: u64) -> Result<Self, EnvError> {
        super::check_sigma(sigma)?;
        if weights.len() != inner.obs_dim() {
            return Err(EnvError::RangeLength {
                what: "observation_noise_weights",
                expected: inner.obs_dim(),
                found: weights.len(),
            });
        }
        if let Some(&w) = weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(EnvError::InvalidParameter {
                name: "observation_noise_weights",
                value: w,
                reason: "every weight must be finite and non-negative",
            });
        }
        let bounds = inner.observation_bounds().map(|b| {
            (
                b.low.iter().zip(weights).map(|(l, w)| l - w * sigma).collect(),
                b.high.iter().zip(weights).map(|(h, w)| h + w * sigma).collect(),
            )
        });
        Ok(Self {
            inner,
            sigma,
            weights: weights.to_vec(),
            noise_seed,
            rng: seeding::stream_rng(noise_seed, stream::OBSERVATION_NOISE),
            bounds,
        })
    }

    /// The noise half-width `sigma`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// The per-component multipliers of `sigma`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    fn disturb(&mut self, observation: &mut [f64]) {
        if self.sigma != 0.0 {
            // Every component draws, weighted or not, so that a weight
            // changes only its own component's noise.
            for (o, w) in observation.iter_mut().zip(&self.weights) {
                *o += w * seeding::symmetric(&mut self.rng, self.sigma);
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

    fn system_observation_bounds(&self) -> Option<Bounds<'_>> {
        self.inner.system_observation_bounds()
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
    fn weights_scale_each_component_and_keep_the_others_draws() {
        let mut plain = ObservationNoise::new(MountainCar::new(), 0.3, 5).unwrap();
        let mut weighted = ObservationNoise::with_weights(MountainCar::new(), 0.3, &[1.0, 0.0], 5).unwrap();
        let a = plain.reset(4).unwrap();
        let b = weighted.reset(4).unwrap();
        let clean = weighted.state().to_vec();
        assert_eq!(a[0], b[0], "the weighted position draws the same noise");
        assert_eq!(b[1], clean[1], "a zero weight leaves the velocity clean");
        for _ in 0..10 {
            let a = plain.step(&[0.5]).unwrap().observation;
            let b = weighted.step(&[0.5]).unwrap().observation;
            assert_eq!(a[0], b[0]);
            assert_eq!(b[1], weighted.state()[1]);
        }
        let bounds = weighted.observation_bounds().unwrap();
        assert_eq!(bounds.high[1], MountainCar::new().observation_bounds().unwrap().high[1]);
        // The system's own box is not widened.
        assert_eq!(
            weighted.system_observation_bounds(),
            MountainCar::new().observation_bounds()
        );
    }

    #[test]
    fn bad_weights_are_named() {
        let short = ObservationNoise::with_weights(MountainCar::new(), 0.1, &[1.0], 0).unwrap_err();
        assert!(
            short.to_string().contains("observation_noise_weights has 1 components"),
            "{short}"
        );
        let negative = ObservationNoise::with_weights(MountainCar::new(), 0.1, &[1.0, -2.0], 0).unwrap_err();
        assert!(
            negative.to_string().contains("observation_noise_weights = -2"),
            "{negative}"
        );
    }

    #[test]
    fn invalid_sigma() {
        assert!(ObservationNoise::new(MountainCar::new(), -1.0, 0).is_err());
    }
}
