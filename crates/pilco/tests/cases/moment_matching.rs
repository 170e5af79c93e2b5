//! Classic PILCO (SE-GP + moment matching) in the loop, and the multi-step
//! prediction of a saved run.

use super::{model_after_a_random_trial, shipped};
use ad_core::Tape;
use ad_core::optim::Control;
use pilco::{
    DynamicsModel, FeatureModelStage, Learner, ModelStage, OptimizerConfig, PropagationConfig, RewardFeatures,
    RunConfig, RunDir, UtPropagationConfig,
};

/// The shipped mountain-car PILCO config with a small budget.
fn small_pilco() -> RunConfig {
    let mut c = shipped("mountain_car_pilco.toml");
    c.seed = 3;
    c.task.iterations = 2;
    c.planning.horizon = Some(10);
    if let OptimizerConfig::Adam(a) = &mut c.planning.optimiser {
        a.max_iters = 15;
    }
    c
}

/// A 5-basis RBF policy with `squash` (small, for gradient checks).
fn small_rbf(squash: policies::Squash) -> policies::PolicyConfig {
    policies::PolicyConfig::Rbf(policies::RbfConfig {
        num_basis: 5,
        squash,
        ..policies::RbfConfig::default()
    })
}

/// The UT with the policy stage by exact moments and the model stage over
/// the model's inputs.
fn feature_stage_ut() -> PropagationConfig {
    PropagationConfig::Ut(UtPropagationConfig {
        model_stage: ModelStage::Features(FeatureModelStage::default()),
        ..UtPropagationConfig::exact_policy()
    })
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
/// the trig features for the cart-pole; the UT with the feature map, with
/// the policy stage by sigma points or by exact moments, the model stage
/// over the state or over the features, the reward's features by exact
/// moments or by the UT; with and without an action cost) against central
/// differences. The rule: the fourth-order central stencil with
/// `h = 1e-4 (1 + |theta_i|)` (`1e-3` for moment matching with an action
/// cost: there `J` is noisy at about `2e-9` absolute, measured from its
/// second differences at `h = 1e-4`, which at that step swamps the
/// difference quotient by 0.2%), and
/// agreement to `1e-3` relative or `1e-7` absolute. (Moment matching's `J`
/// carries rounding noise of about `1e-12` relative from `Ky`'s condition
/// number, about 1e5 here, so smaller steps measure the noise: at
/// `h = 1e-6` the differences disagree with each other by 1e-2.)
#[test]
fn planner_gradients_match_finite_differences() {
    let mut ut_cartpole = shipped("cartpole_pilco.toml");
    ut_cartpole.propagation = PropagationConfig::Ut(Default::default());
    ut_cartpole.policy = small_rbf(policies::Squash::Tanh);
    // The policy stage by exact moments (sine squashing), the model stage
    // by the UT; and the reward's features by the UT instead of exactly.
    let mut exact_policy = shipped("cartpole_pilco.toml");
    exact_policy.propagation = PropagationConfig::Ut(UtPropagationConfig::exact_policy());
    exact_policy.policy = small_rbf(policies::Squash::Sin);
    // The model stage in the features' space, and an action cost.
    let mut feature_stage = exact_policy.clone();
    feature_stage.propagation = feature_stage_ut();
    feature_stage.planning.action_cost = 0.1;
    let mut mm_cost = shipped("mountain_car_pilco.toml");
    mm_cost.planning.action_cost = 1.0;
    let mut ut_features = ut_cartpole.clone();
    ut_features.propagation = PropagationConfig::Ut(UtPropagationConfig {
        reward_features: RewardFeatures::Unscented(ut::UtParams::default()),
        ..Default::default()
    });
    let mut mm_cartpole = shipped("cartpole_pilco.toml");
    mm_cartpole.policy = small_rbf(policies::Squash::Sin);
    for (name, mut config, step) in [
        (
            "mountain car, moment matching",
            shipped("mountain_car_pilco.toml"),
            1e-4,
        ),
        ("cart-pole, moment matching", mm_cartpole, 1e-4),
        ("cart-pole, UT", ut_cartpole, 1e-4),
        ("cart-pole, UT with exact policy moments", exact_policy, 1e-4),
        ("cart-pole, UT with unscented reward features", ut_features, 1e-4),
        (
            "cart-pole, UT model stage over the features, action cost",
            feature_stage,
            1e-4,
        ),
        ("mountain car, moment matching, action cost", mm_cost, 1e-3),
    ] {
        config.planning.horizon = Some(5);
        config.task.random_rollout_steps = 20;
        let (learner, model) = model_after_a_random_trial(&config);
        let planner = learner.planner(&model);
        let policy = learner.policy().clone();
        let theta = policies::Policy::params(&policy);
        let mut g = vec![0.0; theta.len()];
        let mut tape = Tape::new();
        planner
            .objective(&mut tape, &policy, &theta, Some(&mut g))
            .expect("objective");
        for i in (0..theta.len()).step_by(3) {
            let h = step * (1.0 + theta[i].abs());
            let mut at = |k: f64| {
                let mut t = theta.clone();
                t[i] += k * h;
                planner.objective(&mut tape, &policy, &t, None).expect("objective")
            };
            // The fourth-order central stencil: truncation error O(h^4).
            let fd = (8.0 * (at(1.0) - at(-1.0)) - (at(2.0) - at(-2.0))) / (12.0 * h);
            let err = (fd - g[i]).abs();
            assert!(
                err <= 1e-7 || err <= 1e-3 * fd.abs().max(g[i].abs()),
                "{name}: parameter {i}: reverse mode {} against {fd}",
                g[i]
            );
        }
    }
}

/// The feature-space model stage's Gaussian over `[z, u]` is near-singular
/// by construction (five features of four states): below
/// `planning.rollout.psd_tolerance` times its largest eigenvalue it gets
/// the documented minimal shift, counted in the plan report. A tolerance
/// of 1e-3 makes every step take that path here.
#[test]
fn the_feature_space_model_inputs_are_repaired_and_counted() {
    let mut config = shipped("cartpole_pilco.toml");
    config.propagation = feature_stage_ut();
    config.policy = small_rbf(policies::Squash::Sin);
    config.planning.horizon = Some(5);
    config.task.random_rollout_steps = 20;
    let run = |psd_tolerance: f64| {
        let mut c = config.clone();
        c.planning.rollout.psd_tolerance = psd_tolerance;
        let (learner, model) = model_after_a_random_trial(&c);
        let planner = learner.planner(&model);
        let mut policy = learner.policy().clone();
        let theta = policies::Policy::params(&policy);
        let mut tape = Tape::new();
        let j = planner.objective(&mut tape, &policy, &theta, None).expect("objective");
        let mut single = c.planning.clone();
        single.optimiser = OptimizerConfig::Lbfgs(ad_core::optim::LbfgsConfig {
            max_iters: 1,
            ..Default::default()
        });
        let reward = c.reward.build().expect("reward");
        let report = pilco::Planner::new(&single, &c.propagation, learner.features(), &reward, &model)
            .optimise(&mut tape, &mut policy, &[], |_, _| Control::Continue)
            .expect("optimise");
        (j, report.repairs)
    };
    let (j_plain, none) = run(1e-9);
    let (j_repaired, some) = run(1e-3);
    assert_eq!(none, 0, "no repair at the default tolerance");
    assert!(some > 0, "every step below 1e-3 of the largest eigenvalue is repaired");
    assert!(j_plain.is_finite() && j_repaired.is_finite());
    // The shift is small: the objective moves, but only a little.
    assert!(
        (j_plain - j_repaired).abs() < 0.05 * (1.0 + j_plain.abs()),
        "{j_plain} vs {j_repaired}"
    );
}
