//! The prediction with a policy that reads a noisy state
//! (`[planning.reading_noise]`).

use super::{model_after_a_random_trial, shipped};
use ad_core::Tape;
use pilco::{ReadingNoise, RunConfig};
use policies::Policy;

/// The shipped mountain-car DKL config with a short horizon and `noise`,
/// the action charged on the reading.
fn small(noise: &[f64]) -> RunConfig {
    let mut c = shipped("mountain_car_dkl.toml");
    c.planning.horizon = Some(8);
    c.task.random_rollout_steps = 20;
    c.planning.reading_noise = (!noise.is_empty()).then(|| ReadingNoise {
        variances: noise.to_vec(),
        ..ReadingNoise::default()
    });
    c
}

/// The objective at the initial policy under `config`. The random trial
/// and its model do not depend on the planning settings: configs that
/// differ only there share data, policy and model.
fn objective(config: &RunConfig) -> f64 {
    let (learner, model) = model_after_a_random_trial(config);
    let policy = learner.policy().clone();
    let mut tape = Tape::new();
    learner
        .planner(&model)
        .objective(&mut tape, &policy, &policy.params(), None)
        .expect("objective")
}

#[test]
fn zero_noise_is_the_noiseless_prediction_and_noise_changes_it() {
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
    gradient_matches_finite_differences(&small(&[0.02, 1e-5]));
}

/// The tape's gradient of the objective at the initial policy of `config`
/// against central differences in three of its parameters.
fn gradient_matches_finite_differences(config: &RunConfig) {
    let (learner, model) = model_after_a_random_trial(config);
    let policy = learner.policy().clone();
    let theta = policy.params();
    let planner = learner.planner(&model);
    let mut tape = Tape::new();
    let mut grad = vec![0.0; theta.len()];
    let j = planner
        .objective(&mut tape, &policy, &theta, Some(&mut grad))
        .expect("objective");
    let h = 1e-6;
    // Truncation (h^2) plus the rounding of two objectives of size |J|.
    let rounding = 4.0 * f64::EPSILON * j.abs() / h;
    for k in [0, theta.len() / 3, theta.len() / 2, theta.len() - 1] {
        let mut up = theta.clone();
        up[k] += h;
        let mut down = theta.clone();
        down[k] -= h;
        let jp = planner.objective(&mut tape, &policy, &up, None).expect("objective");
        let jm = planner.objective(&mut tape, &policy, &down, None).expect("objective");
        let fd = (jp - jm) / (2.0 * h);
        assert!(
            (fd - grad[k]).abs() <= 1e-5 * fd.abs().max(1e-3) + rounding,
            "parameter {k}: tape {} vs finite differences {fd}",
            grad[k]
        );
    }
}

/// [`small`] with the action cost charged on the state itself.
fn charged_on_state(noise: &[f64]) -> RunConfig {
    let mut c = small(noise);
    if let Some(r) = &mut c.planning.reading_noise {
        r.charge_on_state = true;
    }
    c
}

#[test]
fn charging_the_action_on_the_state_changes_only_the_energy() {
    // Without reading noise the two charges are the same action.
    let plain = objective(&small(&[0.0, 0.0]));
    let on_state_zero = objective(&charged_on_state(&[0.0, 0.0]));
    assert!(
        (on_state_zero - plain).abs() <= 1e-10 * plain.abs().max(1.0),
        "{on_state_zero} vs {plain}"
    );
    // With it, the charge differs, and without an action cost nothing does.
    let noise = [0.02, 1e-5];
    let on_reading = objective(&small(&noise));
    let on_state = objective(&charged_on_state(&noise));
    assert!(
        (on_state - on_reading).abs() > 1e-8,
        "the charge left the objective at {on_reading}"
    );
    let free = |mut c: RunConfig| {
        c.planning.action_cost = 0.0;
        objective(&c)
    };
    let (a, b) = (free(small(&noise)), free(charged_on_state(&noise)));
    assert!(
        (a - b).abs() <= 1e-10 * a.abs().max(1.0),
        "{a} vs {b} with no action cost"
    );
}

#[test]
fn the_state_charge_s_gradient_matches_finite_differences() {
    gradient_matches_finite_differences(&charged_on_state(&[0.02, 1e-5]));
}

#[test]
fn the_learner_s_prediction_reads_the_state_as_the_trials_do() {
    // The random trial does not depend on the planning settings: both
    // learners hold the same data, policy and (seeded) model.
    let (mut noisy, model) = model_after_a_random_trial(&charged_on_state(&[0.02, 1e-5]));
    let (mut plain, _) = model_after_a_random_trial(&small(&[]));
    let (a, b) = (
        noisy.predict(&model).expect("prediction"),
        plain.predict(&model).expect("prediction"),
    );
    assert_eq!(a.means, b.means);
    assert_eq!(a.condition_numbers, b.condition_numbers);
    // The planner's own prediction follows the noisy reading.
    let mut tape = Tape::new();
    let planned = noisy
        .planner(&model)
        .predict(&mut tape, noisy.policy())
        .expect("prediction");
    assert_ne!(planned.condition_numbers, a.condition_numbers);
}
