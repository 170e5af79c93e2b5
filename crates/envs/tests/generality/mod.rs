//! The trait, wrappers and rollouts work for a system shaped like the
//! swimmer (8-dimensional observation, 2 actions), through `dyn Env`.

use envs::{
    ActionNoise, ActionRepeat, Bounds, Env, EnvError, ObservationNoise, StepOutcome, TimeLimit, random_rollout,
    rollout, training_pairs,
};

/// A linear toy with the swimmer's shapes: `x' = 0.9 x + B u`, reward `x_0`.
struct Toy {
    state: [f64; 8],
    started: bool,
}

const LOW: [f64; 2] = [-1.0; 2];
const HIGH: [f64; 2] = [1.0; 2];

impl Env for Toy {
    fn obs_dim(&self) -> usize {
        8
    }
    fn action_dim(&self) -> usize {
        2
    }
    fn state_dim(&self) -> usize {
        8
    }
    fn action_bounds(&self) -> Bounds<'_> {
        Bounds { low: &LOW, high: &HIGH }
    }
    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        None
    }
    fn dt(&self) -> f64 {
        0.04
    }
    fn state(&self) -> &[f64] {
        &self.state
    }
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        self.state = [seed as f64 * 1e-3; 8];
        self.started = true;
        Ok(self.state.to_vec())
    }
    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        self.state.copy_from_slice(state);
        self.started = true;
        Ok(self.state.to_vec())
    }
    fn step_into(&mut self, action: &[f64], obs: &mut [f64]) -> Result<StepOutcome, EnvError> {
        if action.len() != 2 {
            return Err(EnvError::ActionLength {
                expected: 2,
                found: action.len(),
            });
        }
        if !self.started {
            return Err(EnvError::NotReset);
        }
        for (i, s) in self.state.iter_mut().enumerate() {
            *s = 0.9 * *s + action[i % 2].clamp(-1.0, 1.0);
        }
        obs.copy_from_slice(&self.state);
        Ok(StepOutcome {
            reward: self.state[0],
            terminated: false,
            truncated: false,
        })
    }
}

#[test]
fn swimmer_shaped_system_through_the_stack() {
    let toy = Toy {
        state: [0.0; 8],
        started: false,
    };
    let stacked = TimeLimit::new(
        ActionRepeat::new(
            ObservationNoise::new(ActionNoise::new(toy, 0.1, 1).unwrap(), 0.01, 2).unwrap(),
            2,
        )
        .unwrap(),
        25,
    )
    .unwrap();
    let mut env: Box<dyn Env> = Box::new(stacked);
    assert!((env.dt() - 0.08).abs() < 1e-15);
    let random = random_rollout(&mut env, 100, 3).unwrap();
    assert_eq!(random.len(), 25);
    assert!(random.truncated);
    let trial = rollout(&mut env, &mut |_, a| a.copy_from_slice(&[0.5, -0.5]), 10, 4).unwrap();
    let data = training_pairs(&[random, trial]).unwrap();
    assert_eq!((data.inputs.rows, data.inputs.cols, data.targets.cols), (35, 10, 8));
    assert!(matches!(
        env.step(&[0.0]),
        Err(EnvError::ActionLength { expected: 2, found: 1 })
    ));
}
