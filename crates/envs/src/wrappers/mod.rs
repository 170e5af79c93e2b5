//! Wrappers that change how an environment is driven or observed: the
//! disturbances of the robustness experiments (thesis 4-3) and the
//! episode mechanics. Each wraps any [`Env`](crate::Env) and is one itself,
//! so they stack: `ObservationNoise::new(ActionNoise::new(env, 0.1, 1)?, 0.01, 2)?`.

mod action_noise;
mod action_repeat;
mod initial_state;
mod observation_noise;
mod time_limit;

pub use action_noise::ActionNoise;
pub use action_repeat::ActionRepeat;
pub use initial_state::InitialStateRange;
pub use observation_noise::ObservationNoise;
pub use time_limit::TimeLimit;

use crate::EnvError;

/// Check a noise level.
fn check_sigma(sigma: f64) -> Result<(), EnvError> {
    if sigma.is_finite() && sigma >= 0.0 {
        Ok(())
    } else {
        Err(EnvError::InvalidSigma { value: sigma })
    }
}

/// The methods every wrapper forwards unchanged to its inner environment.
macro_rules! forward_shape {
    () => {
        fn obs_dim(&self) -> usize {
            self.inner.obs_dim()
        }
        fn action_dim(&self) -> usize {
            self.inner.action_dim()
        }
        fn state_dim(&self) -> usize {
            self.inner.state_dim()
        }
        fn action_bounds(&self) -> $crate::Bounds<'_> {
            self.inner.action_bounds()
        }
        fn state(&self) -> &[f64] {
            self.inner.state()
        }
    };
}

/// Accessors every wrapper has.
macro_rules! inner_accessors {
    () => {
        /// The wrapped environment.
        pub fn inner(&self) -> &E {
            &self.inner
        }

        /// The wrapped environment, mutably.
        pub fn inner_mut(&mut self) -> &mut E {
            &mut self.inner
        }

        /// Unwrap.
        pub fn into_inner(self) -> E {
            self.inner
        }
    };
}

use forward_shape;
use inner_accessors;
