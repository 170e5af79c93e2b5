//! The policy optimisation with the model stage's sigma points turned at
//! every evaluation (`propagation.model_stage.points = { kind =
//! "unscented", rotate = true }`) or drawn afresh (`{ kind =
//! "random_symmetric" }`).

use super::{model_after_a_random_trial, shipped};
use ad_core::Tape;
use ad_core::optim::Control;
use pilco::{
    FeatureModelStage, ModelStage, OptimizerConfig, PolicyStage, PropagationConfig, RunConfig, StagePoints,
    StateModelStage, UnscentedPoints, UtPropagationConfig,
};

/// The turned unscented points.
const TURNED: StagePoints = StagePoints::Unscented(UnscentedPoints {
    alpha: 1.0,
    beta: 0.0,
    kappa: 0.0,
    rotate: true,
});

/// The model stage over the state with `points`.
fn on_state(points: StagePoints) -> ModelStage {
    ModelStage::State(StateModelStage { points })
}

/// A change to the UT settings.
type Variant = fn(&mut UtPropagationConfig);

/// The shipped mountain-car DKL config with rotated points, a small budget
/// and `variant` applied to its propagation.
fn small(variant: Variant) -> RunConfig {
    let mut c = shipped("mountain_car_dkl.toml");
    c.planning.horizon = Some(8);
    c.task.random_rollout_steps = 20;
    if let OptimizerConfig::Adam(a) = &mut c.planning.optimiser {
        a.max_iters = 6;
    }
    let PropagationConfig::Ut(u) = &mut c.propagation else {
        panic!("the shipped DKL config propagates by the UT")
    };
    u.model_stage = on_state(TURNED);
    variant(u);
    // The policy reads the state itself: some variants' stages cannot
    // model a noisy reading.
    c.planning = c.planning.reading_the_state();
    c
}

#[test]
fn rotated_optimisations_repeat_from_their_seed_and_report_the_unturned_objective() {
    let variants: [(&str, Variant); 6] = [
        ("exact policy stage", |_| {}),
        ("model stage over the features", |u| {
            u.model_stage = ModelStage::Features(FeatureModelStage {
                points: TURNED,
                ..FeatureModelStage::default()
            })
        }),
        ("sigma-point policy stage", |u| u.policy_stage = PolicyStage::default()),
        ("single stage", |u| u.policy_stage = PolicyStage::InModelStage {}),
        ("random symmetric model stage", |u| {
            u.model_stage = on_state(StagePoints::RandomSymmetric { pairs: 4 });
        }),
        ("random symmetric single stage", |u| {
            u.policy_stage = PolicyStage::InModelStage {};
            u.model_stage = on_state(StagePoints::RandomSymmetric { pairs: 3 });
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
                .with_rotation_seed(seed)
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
            "{stage}: another seed draws the points otherwise"
        );
        assert!(
            (values_a[0] - values_c[0]).abs() < 0.1 * values_a[0].abs(),
            "{stage}: another draw changes the prediction a little, not its scale: {} vs {}",
            values_a[0],
            values_c[0]
        );
        assert_eq!(
            a.predicted_return,
            Some(unturned),
            "{stage}: the report is the objective with the fixed points (draw 0 of a random set)"
        );
    }
}
