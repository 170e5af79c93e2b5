//! A changed initial-state distribution.

use crate::EnvError;
use crate::env::{Bounds, Env, StepOutcome};
use crate::seeding::{self, stream};

/// Replaces the inner environment's initial-state distribution: every
/// [`Env::reset`] draws the internal state uniformly in the box
/// `[low, high)` (per component, in [`Env::state`] order) from a generator
/// seeded by the reset seed, and starts the inner environment there with
/// [`Env::reset_to`]. A component with `low == high` is fixed.
#[derive(Debug, Clone)]
pub struct InitialStateRange<E> {
    inner: E,
    low: Vec<f64>,
    high: Vec<f64>,
    scratch: Vec<f64>,
}

impl<E: Env> InitialStateRange<E> {
    /// Initial states uniform in `[low, high)`; both have
    /// [`Env::state_dim`] finite components with `low <= high`.
    pub fn new(inner: E, low: &[f64], high: &[f64]) -> Result<Self, EnvError> {
        let dim = inner.state_dim();
        for (what, v) in [("initial state low", low), ("initial state high", high)] {
            if v.len() != dim {
                return Err(EnvError::RangeLength {
                    what,
                    expected: dim,
                    found: v.len(),
                });
            }
        }
        for (index, (&l, &h)) in low.iter().zip(high).enumerate() {
            if !(l.is_finite() && h.is_finite() && l <= h) {
                return Err(EnvError::InvalidRange {
                    what: "initial state",
                    index,
                    low: l,
                    high: h,
                });
            }
        }
        Ok(Self {
            inner,
            low: low.to_vec(),
            high: high.to_vec(),
            scratch: vec![0.0; dim],
        })
    }

    /// The box `(low, high)`.
    pub fn range(&self) -> Bounds<'_> {
        Bounds {
            low: &self.low,
            high: &self.high,
        }
    }

    super::inner_accessors!();
}

impl<E: Env> Env for InitialStateRange<E> {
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
        let mut rng = seeding::stream_rng(seed, stream::INITIAL_STATE);
        for ((s, &l), &h) in self.scratch.iter_mut().zip(&self.low).zip(&self.high) {
            *s = seeding::uniform(&mut rng, l, h);
        }
        self.inner.reset_to(&self.scratch)
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.inner.reset_to(state)
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        self.inner.step_into(action, observation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MountainCar;

    #[test]
    fn draws_in_the_box_and_keeps_f64() {
        let mut env = InitialStateRange::new(MountainCar::new(), &[-1.0, -0.01], &[-0.2, 0.01]).unwrap();
        for seed in 0..100 {
            env.reset(seed).unwrap();
            let s = env.state();
            assert!((-1.0..-0.2).contains(&s[0]) && (-0.01..0.01).contains(&s[1]));
        }
        env.reset(4).unwrap();
        let a = env.state().to_vec();
        env.reset(4).unwrap();
        assert_eq!(env.state(), &a[..]);
    }

    #[test]
    fn rejects_bad_ranges() {
        assert!(matches!(
            InitialStateRange::new(MountainCar::new(), &[0.0], &[1.0]),
            Err(EnvError::RangeLength { .. })
        ));
        assert!(matches!(
            InitialStateRange::new(MountainCar::new(), &[0.0, 1.0], &[1.0, 0.0]),
            Err(EnvError::InvalidRange { index: 1, .. })
        ));
        assert!(InitialStateRange::new(MountainCar::new(), &[0.0, f64::NAN], &[1.0, 0.0]).is_err());
    }

    #[test]
    fn fixed_component() {
        let mut env = InitialStateRange::new(MountainCar::new(), &[-0.5, 0.0], &[-0.5, 0.0]).unwrap();
        env.reset(0).unwrap();
        assert_eq!(env.state(), &[-0.5, 0.0]);
    }
}
