//! Simulated systems for the controllers (maths.md section 8), in plain `f64`.
//!
//! Every system implements [`Env`], a Gymnasium-style interface: `reset`
//! with a seed (or `reset_to` a given state), then `step` with an action
//! until the episode terminates or is truncated. The systems:
//!
//! - [`MountainCar`]: Gymnasium's `MountainCarContinuous-v0`, bit for bit
//!   (maths.md 8.1, with the `f32` rounding of the stored state).
//! - [`Pendulum`]: Gymnasium's `Pendulum-v1`.
//! - [`CartPole`]: the PILCO cart-pole swing-up (maths.md 8.2), RK4-integrated.
//! - [`Swimmer`]: Gymnasium's MuJoCo `Swimmer-v5`, re-implemented from the
//!   compiled model (tree dynamics, MuJoCo's inertia-box fluid model and
//!   soft joint limits, MuJoCo's RK4); one step agrees with MuJoCo to ~1e-14.
//!
//! [`GymnasiumEnv`] runs any Python Gymnasium environment with `Box` spaces
//! in a child process (interpreter: `PILCO_PYTHON`, default `python3`) and
//! drives it through the same trait; failures (Python or a module missing,
//! an unknown id, the child dying or hanging, a malformed reply) are named
//! [`EnvError`]s.
//!
//! [`wrappers`] disturb or reshape any of them: uniform action and
//! observation noise, a changed initial-state range, action repeat and an
//! episode length. [`rollout`] and [`random_rollout`] record
//! [`Trajectory`]s, and [`training_pairs`] turns them into the
//! `(x~ = [x, u], Delta = x_{t+1} - x_t)` data of the dynamics models.
//! [`EnvConfig`] reads a system and its disturbances from a config file.
//!
//! ```
//! use envs::{ActionNoise, Env, EnvError, MountainCar, random_rollout, rollout, training_pairs};
//!
//! # fn main() -> Result<(), EnvError> {
//! // Step by hand: push right from the bottom of the valley.
//! let mut env = MountainCar::new();
//! let observation = env.reset(0)?;
//! assert_eq!(observation.len(), env.obs_dim());
//! let step = env.step(&[1.0])?;
//! assert!(step.reward < 0.0 && !step.terminated);
//!
//! // A disturbed system: U[-0.1, 0.1] noise on the force.
//! let mut noisy = ActionNoise::new(MountainCar::new(), 0.1, 42)?;
//!
//! // One random trial and one with a bang-bang policy, then model data.
//! let random = random_rollout(&mut noisy, 50, 1)?;
//! let mut policy = |obs: &[f64], action: &mut [f64]| {
//!     action[0] = if obs[1] >= 0.0 { 1.0 } else { -1.0 };
//! };
//! let trial = rollout(&mut noisy, &mut policy, 50, 2)?;
//! let data = training_pairs(&[random, trial])?;
//! assert_eq!((data.inputs.rows, data.inputs.cols), (100, 3));
//! assert_eq!(data.targets.cols, 2);
//!
//! // Bad input is a typed error, not a panic.
//! assert!(matches!(env.step(&[f64::NAN]), Err(EnvError::NonFiniteAction { .. })));
//! # Ok(())
//! # }
//! ```
//!
//! Dependencies:
//! - `nalgebra`: the swimmer's small fixed-size linear algebra (5-dof
//!   vectors, the 2 x 5 Jacobians, the 5 x 5 mass matrix and its Cholesky
//!   solve), on the stack and without allocation; it stays inside the crate
//!   (the [`Env`] interface is plain `f64` slices).
//! - `rand`: the `RngExt::random` draw of uniform `f64`s from the seeded
//!   generators.
//! - `rand_xoshiro`: `Xoshiro256PlusPlus`, the portable seeded generator of
//!   resets, noise and random actions (its stream never changes between
//!   versions, unlike `StdRng`).
//! - `serde`: the environment configs (`deny_unknown_fields`) and the
//!   recorded trajectories and training sets can be read and written.
//! - `serde_json`: the Gymnasium bridge's line protocol (and the `kwargs`
//!   of `gymnasium.make`), with `float_roundtrip` so that every `f64`
//!   crosses exactly; the tests read Gymnasium's reference trajectories
//!   with it.
//! - `thiserror`: the [`EnvError`] enum.
//! - `proptest` (dev): the property tests of the wrappers.
//! - `criterion` (dev): the mountain-car and swimmer steps-per-second
//!   benchmarks.

mod cartpole;
mod config;
mod env;
mod error;
pub mod gymnasium;
mod mountain_car;
pub mod ode;
mod pendulum;
mod rollout;
mod seeding;
pub mod swimmer;
mod training;
pub mod wrappers;

pub use cartpole::{CartPole, CartPoleConfig, tip_reward};
pub use config::{Disturbances, EnvConfig, StateRange, SystemConfig, Termination};
pub use env::{Bounds, Env, Step, StepOutcome};
pub use error::EnvError;
pub use gymnasium::{GymnasiumConfig, GymnasiumEnv, PythonVersions, StateKind};
pub use mountain_car::{MountainCar, MountainCarConfig};
pub use pendulum::{Pendulum, PendulumConfig, angle_normalize};
pub use rollout::{Trajectory, random_rollout, rollout};
pub use seeding::{derive_seed, standard_normal};
pub use swimmer::{Swimmer, SwimmerConfig};
pub use training::{Matrix, TrainingSet, training_pairs};
pub use wrappers::{ActionNoise, ActionRepeat, InitialStateRange, ObservationNoise, TimeLimit};
