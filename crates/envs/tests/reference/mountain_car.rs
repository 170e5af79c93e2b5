//! `MountainCarContinuous-v0`: bit for bit.

use envs::{Env, MountainCar, MountainCarConfig};

use crate::common::load;

#[test]
fn reproduces_gymnasium_bit_for_bit() {
    let files = load("mountaincar_seed");
    let mut compared = 0usize;
    for rec in &files {
        let mut env = MountainCar::new();
        let obs = env.reset_to(&rec.states[0]).unwrap();
        assert_eq!(obs, rec.observations[0], "{}: reset observation", rec.name);
        for (t, action) in rec.actions.iter().enumerate() {
            let step = env.step(action).unwrap();
            let what = format!("{} step {t}", rec.name);
            for (a, b) in step.observation.iter().zip(&rec.observations[t + 1]) {
                assert_eq!(a.to_bits(), b.to_bits(), "{what}: observation {a} vs {b}");
            }
            for (a, b) in env.state().iter().zip(&rec.states[t + 1]) {
                assert_eq!(a.to_bits(), b.to_bits(), "{what}: state {a} vs {b}");
            }
            assert_eq!(
                step.reward.to_bits(),
                rec.rewards[t].to_bits(),
                "{what}: reward {} vs {}",
                step.reward,
                rec.rewards[t]
            );
            assert_eq!(step.terminated, rec.terminated[t], "{what}");
            assert_eq!(step.truncated, rec.truncated[t], "{what}");
            compared += 2 * step.observation.len() + 1;
        }
    }
    eprintln!(
        "mountain car: {} files, {compared} observation/state/reward values equal bit for bit",
        files.len()
    );
}

/// Without the `f32` rounding the system drifts away from Gymnasium's:
/// the rounding is part of what is simulated.
#[test]
fn without_rounding_it_differs() {
    let rec = &load("mountaincar_seed")[0];
    let config = MountainCarConfig {
        round_state_to_f32: false,
        ..Default::default()
    };
    let mut env = MountainCar::with_config(config);
    env.reset_to(&rec.states[0]).unwrap();
    let mut max_dev: f64 = 0.0;
    for (t, action) in rec.actions.iter().enumerate() {
        let step = env.step(action).unwrap();
        max_dev = max_dev.max((step.observation[0] - rec.observations[t + 1][0]).abs());
    }
    assert!(max_dev > 0.0);
    assert!(max_dev < 1e-3, "still the same system: {max_dev}");
}
