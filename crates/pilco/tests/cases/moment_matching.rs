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

/// The planner's gradient (moment matching in the scaled state, rewards on
/// the trig features for the cart-pole; the UT with the feature map)
/// against central differences. The rule: `h = 1e-4 (1 + |theta_i|)`, and
/// agreement to `1e-3` relative or `1e-7` absolute. (Moment matching's `J`
/// carries rounding noise of about `1e-12` relative from `Ky`'s condition
/// number, about 1e5 here, so smaller steps measure the noise: at
/// `h = 1e-6` the differences disagree with each other by 1e-2.)
#[test]
fn planner_gradients_match_finite_differences() {
    let mut ut_cartpole = shipped("cartpole_pilco.toml");
    ut_cartpole.propagation = PropagationConfig::Ut(Default::default());
    ut_cartpole.policy = policies::PolicyConfig::Rbf(policies::RbfConfig {
        num_basis: 5,
        squash: policies::Squash::Tanh,
        ..policies::RbfConfig::default()
    });
    let mut mm_cartpole = shipped("cartpole_pilco.toml");
    mm_cartpole.policy = policies::PolicyConfig::Rbf(policies::RbfConfig {
        num_basis: 5,
        squash: policies::Squash::Sin,
        ..policies::RbfConfig::default()
    });
    for (name, mut config) in [
        ("mountain car, moment matching", shipped("mountain_car_pilco.toml")),
        ("cart-pole, moment matching", mm_cartpole),
        ("cart-pole, UT", ut_cartpole),
    ] {
        config.planning.horizon = 5;
        config.task.random_rollout_steps = 20;
        let mut learner = Learner::new(config.clone(), None).expect("learner");
        learner.run(Some(1), &mut |_| Control::Continue).expect("random trial");
        let (x, y) = learner.training_data().expect("data");
        let (model, _) = DynamicsModel::train(&config.model, &x, &y, 1).expect("model");
        let planner = learner.planner(&model);
        let policy = learner.policy().clone();
        let theta = policies::Policy::params(&policy);
        let mut g = vec![0.0; theta.len()];
        let mut tape = Tape::new();
        planner
            .objective(&mut tape, &policy, &theta, Some(&mut g))
            .expect("objective");
        for i in (0..theta.len()).step_by(3) {
            let h = 1e-4 * (1.0 + theta[i].abs());
            let mut t = theta.clone();
            t[i] += h;
            let jp = planner.objective(&mut tape, &policy, &t, None).expect("objective");
            t[i] -= 2.0 * h;
            let jm = planner.objective(&mut tape, &policy, &t, None).expect("objective");
            let fd = (jp - jm) / (2.0 * h);
            let err = (fd - g[i]).abs();
            assert!(
                err <= 1e-7 || err <= 1e-3 * fd.abs().max(g[i].abs()),
                "{name}: parameter {i}: reverse mode {} against {fd}",
                g[i]
            );
        }
    }
}
