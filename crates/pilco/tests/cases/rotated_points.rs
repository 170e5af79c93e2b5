//! The policy optimisation with the model stage's sigma points turned at
//! every evaluation (`propagation.rotate_points`).

use super::{model_after_a_random_trial, shipped};
use ad_core::Tape;
use ad_core::optim::Control;
use pilco::{ModelStageSpace, OptimiserConfig, PolicyMoments, PropagationConfig, RunConfig, UtPropagationConfig};

/// A change to the UT settings.
type Variant = fn(&mut UtPropagationConfig);

/// The shipped mountain-car DKL config with rotated points, a small budget
/// and `variant` applied to its propagation.
fn small(variant: Variant) -> RunConfig {
    let mut c = shipped("mountain_car_dkl.toml");
    c.planning.horizon = 8;
    c.task.random_rollout_steps = 20;
    if let OptimiserConfig::Adam(a) = &mut c.planning.optimiser {
        a.max_iters = 6;
    }
    let PropagationConfig::Ut(u) = &mut c.propagation else {
        panic!("the shipped DKL config propagates by the UT")
    };
    u.rotate_points = true;
    variant(u);
    c
}

#[test]
fn rotated_optimisations_repeat_from_their_seed_and_report_the_unturned_objective() {
    let variants: [(&str, Variant); 4] = [
        ("exact policy stage", |_| {}),
        ("model stage over the features", |u| {
            u.model_stage = ModelStageSpace::Features
        }),
        ("sigma-point policy stage", |u| {
            u.policy_moments = PolicyMoments::Unscented
        }),
        ("single stage", |u| {
            u.policy_moments = PolicyMoments::Unscented;
            u.step.scheme = ut::Scheme::SingleStage;
        }),
    ];
    for (stage, variant) in variants {
        let config = small(variant);
        let (learner, model) = model_after_a_random_trial(&config);
        let optimise = |seed: u64| {
            let mut policy = learner.policy().clone();
            let mut tape = Tape::new();
            let mut values = Vec::new();
            let report = learner
                .planner(&model)
                .with_rotation_seed(seed)
                .optimise(&mut tape, &mut policy, &[], |_, p| {
                    values.push(p.value);
                    Control::Continue
                })
                .expect("optimise");
            let unturned = learner
                .planner(&model)
                .objective(&mut tape, &policy, &policies::Policy::params(&policy), None)
                .expect("objective");
            (report, values, unturned)
        };
        let (a, values_a, unturned) = optimise(1);
        let (b, values_b, _) = optimise(1);
        let (_, values_c, _) = optimise(2);
        assert_eq!(a, b, "{stage}: the same seed repeats the optimisation");
        assert_eq!(values_a, values_b, "{stage}");
        // The first evaluation is at the same policy: only the rotation differs.
        assert_ne!(
            values_a[0], values_c[0],
            "{stage}: another seed turns the points otherwise"
        );
        assert!(
            (values_a[0] - values_c[0]).abs() < 0.1 * values_a[0].abs(),
            "{stage}: rotations change the prediction a little, not its scale: {} vs {}",
            values_a[0],
            values_c[0]
        );
        assert_eq!(
            a.predicted_return, unturned,
            "{stage}: the report is the unturned objective"
        );
    }
}

#[test]
fn restarts_compared_on_turned_points_keep_the_best_turned_mean() {
    let mut config = small(|u| {
        u.rotate_points = false;
        u.restart_comparison_draws = 4;
    });
    config.planning.restarts = 1;
    let (learner, model) = model_after_a_random_trial(&config);
    let planner = learner.planner(&model);
    let mut tape = Tape::new();
    let warm = policies::Policy::params(learner.policy());
    let other: Vec<f64> = warm
        .iter()
        .enumerate()
        .map(|(i, v)| 0.5 * v + 0.3 * (i as f64).sin())
        .collect();
    // Each start optimised alone (no comparison: one start), then both.
    let alone = |start: &[f64]| {
        let mut policy = learner.policy().clone();
        policies::Policy::set_params(&mut policy, start).expect("set");
        let mut tape = Tape::new();
        planner
            .optimise(&mut tape, &mut policy, &[], |_, _| Control::Continue)
            .expect("optimise");
        policies::Policy::params(&policy)
    };
    let (a, b) = (alone(&warm), alone(&other));
    let mut policy = learner.policy().clone();
    let report = planner
        .optimise(&mut tape, &mut policy, std::slice::from_ref(&other), |_, _| {
            Control::Continue
        })
        .expect("optimise");
    let turned = |theta: &[f64]| {
        planner
            .turned_mean_objective(&mut Tape::new(), &policy, theta, 4)
            .expect("turned")
    };
    let (ta, tb) = (turned(&a), turned(&b));
    let (winner, expected) = if ta >= tb { (&a, 0) } else { (&b, 1) };
    assert_eq!(
        report.best_start, expected,
        "turned means {ta} (warm start) and {tb} (restart)"
    );
    assert_eq!(&policies::Policy::params(&policy), winner);
    let unturned = planner.objective(&mut tape, &policy, winner, None).expect("objective");
    assert_eq!(
        report.predicted_return, unturned,
        "the report is the unturned objective"
    );
    // The turned mean is another estimate than the unturned points', but of
    // the same size.
    let j = if expected == 0 { ta } else { tb };
    assert_ne!(j, unturned);
    assert!((j - unturned).abs() < 0.1 * unturned.abs(), "{j} vs {unturned}");
}
