//! `run_policy_on` clips a reading beyond the system's observation box.

use super::{model_after_a_random_trial, shipped};
use policies::Policy;

/// The actions of `learner`'s policy along `trial`, each computed from the
/// trial's observation passed through `read`.
fn actions_on(learner: &pilco::Learner, trial: &envs::Trajectory, read: impl Fn(&[f64]) -> Vec<f64>) -> Vec<f64> {
    let mut z = Vec::new();
    let mut u = [0.0];
    trial
        .observations
        .iter()
        .take(trial.actions.len())
        .map(|o| {
            learner.features().apply(&read(o), &mut z);
            learner.policy().act(&z, &mut u).expect("action");
            u[0]
        })
        .collect()
}

#[test]
fn readings_beyond_the_box_are_clipped_and_undisturbed_ones_are_not() {
    let config = shipped("mountain_car_dkl.toml");
    let (learner, _) = model_after_a_random_trial(&config);
    // Undisturbed: every action is the policy's on the observation itself.
    let mut env = config.env.build().expect("env");
    let clean = pilco::run_policy_on(env.as_mut(), learner.policy(), learner.features(), 3, 40).expect("trial");
    let on_obs = actions_on(&learner, &clean, |o| o.to_vec());
    let taken: Vec<f64> = clean.actions.iter().map(|a| a[0]).collect();
    assert_eq!(taken, on_obs, "an undisturbed trial read through the clip");
    // Under noise reaching far beyond the box the policy acts on the
    // clipped reading.
    let mut noisy = config.clone();
    noisy.env.disturbances.observation_noise = 2.0;
    noisy.env.disturbances.observation_noise_weights = Some(vec![1.0, 0.0]);
    noisy.env.disturbances.noise_seed = 5;
    let mut env = noisy.env.build().expect("env");
    let trial = pilco::run_policy_on(env.as_mut(), learner.policy(), learner.features(), 3, 40).expect("trial");
    let outside = trial
        .observations
        .iter()
        .take(trial.actions.len())
        .filter(|o| !(-1.2..=0.6).contains(&o[0]))
        .count();
    assert!(outside > 5, "only {outside} readings beyond the box");
    let clipped = actions_on(&learner, &trial, |o| vec![o[0].clamp(-1.2, 0.6), o[1]]);
    let raw = actions_on(&learner, &trial, |o| o.to_vec());
    let taken: Vec<f64> = trial.actions.iter().map(|a| a[0]).collect();
    // Up to the clip's slack of 1e-6 beyond each bound.
    for (k, (a, c)) in taken.iter().zip(&clipped).enumerate() {
        assert!(
            (a - c).abs() <= 1e-5,
            "decision {k}: took {a}, the clipped reading gives {c}"
        );
    }
    assert!(
        taken.iter().zip(&raw).any(|(a, r)| (a - r).abs() > 1e-3),
        "the raw readings would have given the same actions"
    );
}
