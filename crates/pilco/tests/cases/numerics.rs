//! A policy optimisation survives an objective that fails to evaluate: the
//! start is cut short and listed, the others go on, and with no start left
//! the policy stays as it was.

use ad_core::Tape;
use ad_core::optim::Control;
use pilco::{ModelConfig, SeGpModelConfig};
use policies::Policy;

use super::{model_after_a_random_trial, small_mountain_car};

#[test]
fn a_start_whose_objective_fails_is_listed_and_the_others_go_on() {
    let mut c = small_mountain_car();
    c.model = ModelConfig::SeGp(SeGpModelConfig::default());
    let (learner, model) = model_after_a_random_trial(&c);
    let planner = learner.planner(&model);
    let mut tape = Tape::new();
    let start = learner.policy().clone();
    let n = start.num_params();

    // A restart at NaN parameters cannot be evaluated; the warm start can.
    let mut policy = start.clone();
    let report = planner
        .optimise(&mut tape, &mut policy, &[vec![f64::NAN; n]], |_, _| Control::Continue)
        .expect("the optimisation survives a failed start");
    assert_eq!(report.failures.len(), 1, "{:?}", report.failures);
    assert!(report.failures[0].starts_with("start 1: "), "{:?}", report.failures);
    assert_eq!(report.best_start, 0);
    assert!(report.predicted_return.is_some_and(f64::is_finite));
    assert!(policy.params().iter().all(|v| v.is_finite()));

    // Only failing starts (parameters at which the prediction overflows):
    // the policy is the one the optimisation began from.
    let mut policy = start.clone();
    policy.set_params(&vec![1e300; n]).expect("parameters set");
    let before = policy.params();
    let report = planner
        .optimise(&mut tape, &mut policy, &[vec![f64::NAN; n]], |_, _| Control::Continue)
        .expect("the optimisation survives failing starts");
    assert_eq!(report.failures.len(), 2, "{:?}", report.failures);
    assert_eq!(report.predicted_return, None);
    assert!(report.stop.contains("every start failed"), "{}", report.stop);
    let after = policy.params();
    assert!(before.iter().zip(&after).all(|(a, b)| a.to_bits() == b.to_bits()));
}
