//! `Pendulum-v1`: to 1e-9.

use envs::{Env, Pendulum};

use crate::common::load;

#[test]
fn reproduces_gymnasium_to_1e_9() {
    let files = load("pendulum_seed");
    let (mut obs_dev, mut state_dev, mut reward_dev) = (0.0f64, 0.0f64, 0.0f64);
    let mut exact_obs = 0usize;
    let mut total_obs = 0usize;
    for rec in &files {
        let mut env = Pendulum::new();
        let obs = env.reset_to(&rec.states[0]).unwrap();
        for (a, b) in obs.iter().zip(&rec.observations[0]) {
            obs_dev = obs_dev.max((a - b).abs());
        }
        for (t, action) in rec.actions.iter().enumerate() {
            let step = env.step(action).unwrap();
            for (a, b) in step.observation.iter().zip(&rec.observations[t + 1]) {
                obs_dev = obs_dev.max((a - b).abs());
                exact_obs += usize::from(a == b);
                total_obs += 1;
            }
            for (a, b) in env.state().iter().zip(&rec.states[t + 1]) {
                state_dev = state_dev.max((a - b).abs());
            }
            reward_dev = reward_dev.max((step.reward - rec.rewards[t]).abs());
            assert_eq!(step.terminated, rec.terminated[t]);
            assert_eq!(step.truncated, rec.truncated[t], "{} step {t}", rec.name);
        }
    }
    eprintln!(
        "pendulum: {} files, max |dev| observation {obs_dev:e} ({exact_obs}/{total_obs} equal), \
         state {state_dev:e}, reward {reward_dev:e}",
        files.len()
    );
    assert!(obs_dev <= 1e-9, "observation deviation {obs_dev:e}");
    assert!(state_dev <= 1e-9, "state deviation {state_dev:e}");
    assert!(reward_dev <= 1e-9, "reward deviation {reward_dev:e}");
}
