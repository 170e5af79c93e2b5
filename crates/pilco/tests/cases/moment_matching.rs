//! Classic PILCO (SE-GP + moment matching) in the loop, and the multi-step
//! prediction of a saved run.

use ad_core::Tape;
use ad_core::optim::Control;
use pilco::{DynamicsModel, Learner, OptimiserConfig, PropagationConfig, RunConfig, RunDir};

fn shipped(name: &str) -> RunConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    RunConfig::from_file(&path).expect("shipped config")
}

/// The shipped mountain-car PILCO config with a small budget.
fn small_pilco() -> RunConfig {
    let mut c = shipped("mountain_car_pilco.toml");
    c.seed = 3;
    c.task.iterations = 2;
    c.planning.horizon = 10;
    if let OptimiserConfig::Adam(a) = &mut c.planning.optimiser {
        a.max_iters = 15;
    }
    c
}

#[test]
fn the_pilco_config_runs_and_its_prediction_is_consistent() {
    let config = small_pilco();
    assert!(matches!(config.propagation, PropagationConfig::MomentMatching(_)));
    let tmp = tempfile::tempdir().expect("temp dir");
    let path = tmp.path().join("run");
    let mut learner = Learner::new(config, Some(RunDir::create(&path).expect("dir"))).expect("learner");
    learner.run(None, &mut |_| Control::Continue).expect("run");
    let m = learner.metrics();
    assert_eq!(m.len(), 3);
    for it in &m[1..] {
        let p = it.predicted_return.expect("predicted");
        // J sums 10 expected rewards in [0, 1].
        assert!(p.is_finite() && (0.0..=10.0).contains(&p), "{p}");
    }
    let model = learner.model().cloned().expect("model");
    assert!(matches!(model, DynamicsModel::SeGp(_)));
    let pred = learner.predict(&model).expect("prediction");
    assert_eq!(pred.means.len(), 11);
    for s in &pred.covs {
        for k in 0..2 {
            assert!(s[(k, k)] >= 0.0);
        }
    }
    // The objective at the final policy equals the reported trajectory's sum.
    let planner = learner.planner(&model);
    let mut tape = Tape::new();
    let theta = policies::Policy::params(learner.policy());
    let j = planner
        .objective(&mut tape, learner.policy(), &theta, None)
        .expect("objective");
    let sum: f64 = pred.rewards[1..].iter().sum();
    assert!((j - sum).abs() <= 1e-12 * (1.0 + j.abs()), "{j} vs {sum}");

    // A resumed run has the last model again, and predicts as the original.
    let mut resumed = Learner::resume(RunDir::open(&path).expect("open")).expect("resume");
    let cmp = resumed.compare_prediction(3, 0).expect("compare");
    assert_eq!(cmp.real.len(), 3);
    for (a, b) in cmp.predicted.means.iter().zip(&pred.means) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-9 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }
    let csv = cmp.to_csv();
    assert_eq!(csv.lines().count(), 12);
    assert!(csv.starts_with("t,time,mean_0,sd_0,mean_1,sd_1,real0_0"));
    let c = cmp.coverage();
    assert!((0.0..=1.0).contains(&c), "{c}");
}

#[test]
fn predicting_without_a_model_is_an_error() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let path = tmp.path().join("run");
    let mut learner = Learner::new(small_pilco(), Some(RunDir::create(&path).expect("dir"))).expect("learner");
    learner.run(Some(1), &mut |_| Control::Continue).expect("random trial");
    let mut resumed = Learner::resume(RunDir::open(&path).expect("open")).expect("resume");
    let err = resumed.compare_prediction(1, 0).unwrap_err();
    assert!(err.to_string().contains("no trained model"), "{err}");
}
