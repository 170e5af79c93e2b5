//! Running a policy on an environment and recording what happened.

use serde::{Deserialize, Serialize};

use crate::EnvError;
use crate::env::Env;
use crate::seeding::{self, stream};

/// One recorded episode (or its first `steps` steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// `T + 1` observations, the reset observation first.
    pub observations: Vec<Vec<f64>>,
    /// `T + 1` internal states ([`Env::state`]) beside the observations
    /// (they differ under observation noise, or for pendulum's angle).
    pub states: Vec<Vec<f64>>,
    /// `T` actions as the policy gave them (before any clipping or noise).
    pub actions: Vec<Vec<f64>>,
    /// `T` rewards: the environment's own.
    pub rewards: Vec<f64>,
    /// The episode ended in a terminal state at step `T`.
    pub terminated: bool,
    /// The episode was truncated by a time limit at step `T`.
    pub truncated: bool,
}

impl Trajectory {
    /// Number of steps `T`.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// `true` if no step was taken.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Sum of the rewards.
    pub fn total_reward(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

/// Reset `env` with `seed`, then run `policy` for up to `steps` steps,
/// stopping early when the episode terminates or is truncated.
///
/// The policy gets the current observation and writes the action into a
/// buffer of length [`Env::action_dim`] (zeroed before each call). A policy
/// that writes NaN makes the rollout fail with
/// [`EnvError::NonFiniteAction`].
pub fn rollout<E: Env + ?Sized>(
    env: &mut E,
    policy: &mut dyn FnMut(&[f64], &mut [f64]),
    steps: usize,
    seed: u64,
) -> Result<Trajectory, EnvError> {
    let first = env.reset(seed)?;
    let (obs_dim, action_dim) = (env.obs_dim(), env.action_dim());
    let mut trajectory = Trajectory {
        observations: Vec::with_capacity(steps + 1),
        states: Vec::with_capacity(steps + 1),
        actions: Vec::with_capacity(steps),
        rewards: Vec::with_capacity(steps),
        terminated: false,
        truncated: false,
    };
    trajectory.observations.push(first);
    trajectory.states.push(env.state().to_vec());
    let mut action = vec![0.0; action_dim];
    let mut observation = vec![0.0; obs_dim];
    for _ in 0..steps {
        action.fill(0.0);
        let current = trajectory.observations.last().map_or(&[][..], |o| o.as_slice());
        policy(current, &mut action);
        let outcome = env.step_into(&action, &mut observation)?;
        trajectory.actions.push(action.clone());
        trajectory.observations.push(observation.clone());
        trajectory.states.push(env.state().to_vec());
        trajectory.rewards.push(outcome.reward);
        trajectory.terminated = outcome.terminated;
        trajectory.truncated = outcome.truncated;
        if outcome.done() {
            break;
        }
    }
    Ok(trajectory)
}

/// [`rollout`] with actions drawn independently and uniformly in
/// [`Env::action_bounds`] (PILCO's initial random trials). The actions come
/// from their own generator, derived from `seed`, so they do not disturb
/// the reset. Unbounded action spaces are [`EnvError::InvalidRange`].
pub fn random_rollout<E: Env + ?Sized>(env: &mut E, steps: usize, seed: u64) -> Result<Trajectory, EnvError> {
    let bounds = env.action_bounds();
    for (index, (&low, &high)) in bounds.low.iter().zip(bounds.high).enumerate() {
        if !(low.is_finite() && high.is_finite() && low <= high) {
            return Err(EnvError::InvalidRange {
                what: "action bounds",
                index,
                low,
                high,
            });
        }
    }
    let (low, high) = (bounds.low.to_vec(), bounds.high.to_vec());
    let mut rng = seeding::stream_rng(seed, stream::RANDOM_ACTIONS);
    let mut policy = |_: &[f64], action: &mut [f64]| {
        for ((a, &l), &h) in action.iter_mut().zip(&low).zip(&high) {
            *a = seeding::uniform(&mut rng, l, h);
        }
    };
    rollout(env, &mut policy, steps, seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MountainCar, Pendulum};

    #[test]
    fn shapes_and_early_stop() {
        let mut env = Pendulum::new();
        let t = rollout(&mut env, &mut |_, a| a[0] = 1.0, 250, 3).unwrap();
        assert_eq!(t.len(), 200);
        assert!(t.truncated && !t.terminated);
        assert_eq!(t.observations.len(), 201);
        assert_eq!(t.states.len(), 201);
        assert!(t.actions.iter().all(|a| a == &[1.0]));
        assert!(!t.is_empty());
    }

    #[test]
    fn random_rollout_is_seeded_and_in_bounds() {
        let mut env = MountainCar::new();
        let a = random_rollout(&mut env, 30, 5).unwrap();
        let b = random_rollout(&mut env, 30, 5).unwrap();
        assert_eq!(a, b);
        assert!(a.actions.iter().all(|u| (-1.0..1.0).contains(&u[0])));
        let c = random_rollout(&mut env, 30, 6).unwrap();
        assert_ne!(a.actions, c.actions);
        assert!((a.total_reward() - a.rewards.iter().sum::<f64>()).abs() == 0.0);
    }

    #[test]
    fn nan_policy_is_an_error() {
        let mut env = MountainCar::new();
        let r = rollout(&mut env, &mut |_, a| a[0] = f64::NAN, 10, 0);
        assert!(matches!(r, Err(EnvError::NonFiniteAction { .. })));
    }

    #[test]
    fn works_through_dyn() {
        let mut env: Box<dyn Env> = Box::new(MountainCar::new());
        let t = random_rollout(&mut env, 5, 1).unwrap();
        assert_eq!(t.len(), 5);
        let dyn_env: &mut dyn Env = &mut MountainCar::new();
        assert_eq!(random_rollout(dyn_env, 5, 1).unwrap(), t);
    }
}
