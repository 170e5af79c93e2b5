//! The prediction with a policy that reads a noisy state
//! (`planning.policy_observation_noise`).

use super::{model_after_a_random_trial, shipped};
use ad_core::Tape;
use pilco::RunConfig;
use policies::Policy;

/// The shipped mountain-car DKL config with a short horizon and `noise`.
fn small(noise: &[f64]) -> RunConfig {
    let mut c = shipped("mountain_car_dkl.toml");
    c.planning.horizon = 8;
    c.task.random_rollout_steps = 20;
    c.planning.policy_observation_noise = noise.to_vec();
    c
}

#[test]
fn zero_noise_is_the_noiseless_prediction_and_noise_changes_it() {
    // The random trial and its model do not depend on the setting: each
    // config's learner has the same data and the same model.
    let objective = |config: &RunConfig| {
        let (learner, model) = model_after_a_random_trial(config);
        let policy = learner.policy().clone();
        let mut tape = Tape::new();
        learner
            .planner(&model)
            .objective(&mut tape, &policy, &policy.params(), None)
            .expect("objective")
    };
    let plain = small(&[]);
    let j = objective(&plain);
    let zero = objective(&small(&[0.0, 0.0]));
    assert!(
        (zero - j).abs() <= 1e-10 * j.abs().max(1.0),
        "zero noise {zero} vs none {j}"
    );
    let noisy = objective(&small(&[0.02, 1e-5]));
    assert!((noisy - j).abs() > 1e-6, "noise left the objective at {j}");
}

#[test]
fn the_noisy_reading_s_gradient_matches_finite_differences() {
    let config = small(&[0.02, 1e-5]);
    let (learner, model) = model_after_a_random_trial(&config);
    let policy = learner.policy().clone();
    let theta = policy.params();
    let planner = learner.planner(&model);
    let mut tape = Tape::new();
    let mut grad = vec![0.0; theta.len()];
    planner
        .objective(&mut tape, &policy, &theta, Some(&mut grad))
        .expect("objective");
    let h = 1e-6;
    for k in [0, theta.len() / 2, theta.len() - 1] {
        let mut up = theta.clone();
        up[k] += h;
        let mut down = theta.clone();
        down[k] -= h;
        let jp = planner.objective(&mut tape, &policy, &up, None).expect("objective");
        let jm = planner.objective(&mut tape, &policy, &down, None).expect("objective");
        let fd = (jp - jm) / (2.0 * h);
        assert!(
            (fd - grad[k]).abs() <= 1e-5 * fd.abs().max(1e-3),
            "parameter {k}: tape {} vs finite differences {fd}",
            grad[k]
        );
    }
}
