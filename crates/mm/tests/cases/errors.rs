//! Errors, not panics: unsupported policies and kernels, bad shapes and
//! values, and covariances that are not positive semi-definite (an error
//! naming the stage, and within a rollout the step).

use ad_core::testing::rng;
use ad_core::{Mat, Tape};
use mm::{MmConfig, MmError, MmPolicy, MmPropagator, SeGpModel};
use policies::{AnyPolicy, Leaf, Policy, PolicyConfig, Squash, StateDistribution};
use ut::{Belief, ExponentialReward, Propagate, Reward, RolloutOptions, UtError};

use super::support::{random_model, random_rbf};

#[test]
fn tanh_squashing_and_mlp_policies_are_refused() {
    let mut r = rng(21);
    let tanh = random_rbf(&mut r, 3, 2, 1, Squash::Tanh);
    let mut tape = Tape::new();
    let vars = tanh.current_vars(&mut tape, Leaf::Constant).unwrap();
    assert!(matches!(MmPolicy::rbf(&tanh, &vars), Err(MmError::Unsupported { .. })));
    let cfg: PolicyConfig = serde_json::from_str(r#"{"kind": "mlp", "hidden": [4]}"#).unwrap();
    let init = StateDistribution::diagonal(vec![0.0, 0.0], &[0.1, 0.1]).unwrap();
    let mlp = cfg.build(&[1.0], &init, 3).unwrap();
    let vars = mlp.current_vars(&mut tape, Leaf::Constant).unwrap();
    let err = MmPolicy::from_any(&mlp, &vars).unwrap_err();
    assert!(matches!(err, MmError::Unsupported { .. }), "{err}");
    assert!(err.to_string().contains("mlp"), "{err}");
}

#[test]
fn invalid_models_are_errors() {
    let x = Mat::from_fn(5, 2, |i, j| (i + j) as f64);
    let y = Mat::from_fn(5, 1, |i, _| i as f64);
    let ls = faer::mat![[1.0, 1.0]];
    assert!(matches!(
        SeGpModel::new(x.as_ref(), y.as_ref(), faer::mat![[1.0]].as_ref(), &[1.0], &[0.1]),
        Err(MmError::Shape { .. })
    ));
    assert!(matches!(
        SeGpModel::new(x.as_ref(), y.as_ref(), faer::mat![[1.0, -1.0]].as_ref(), &[1.0], &[0.1]),
        Err(MmError::Invalid { .. })
    ));
    assert!(matches!(
        SeGpModel::new(x.as_ref(), y.as_ref(), ls.as_ref(), &[0.0], &[0.1]),
        Err(MmError::Invalid { .. })
    ));
    assert!(matches!(
        SeGpModel::new(x.as_ref(), y.as_ref(), ls.as_ref(), &[1.0, 1.0], &[0.1]),
        Err(MmError::Shape { .. })
    ));
    let mut bad = x.clone();
    bad[(2, 1)] = f64::NAN;
    let err = SeGpModel::new(bad.as_ref(), y.as_ref(), ls.as_ref(), &[1.0], &[0.1]).unwrap_err();
    assert!(err.to_string().contains("(2, 1)"), "{err}");
    // Duplicate inputs with a noise lost to rounding: rescued by the jitter ladder.
    let dup = Mat::from_fn(5, 2, |_, j| j as f64);
    let m = SeGpModel::new(dup.as_ref(), y.as_ref(), ls.as_ref(), &[1.0], &[1e-300]).unwrap();
    assert!(m.jitter(0) > 0.0);
}

fn setup() -> (SeGpModel, AnyPolicy) {
    let mut r = rng(22);
    (
        random_model(&mut r, 12, 3, 2),
        AnyPolicy::Rbf(random_rbf(&mut r, 4, 2, 1, Squash::Sin)),
    )
}

#[test]
fn dimension_mismatches_are_errors() {
    let (model, policy) = setup();
    let mut tape = Tape::new();
    let vars = policy.current_vars(&mut tape, Leaf::Constant).unwrap();
    // An angle makes the policy see 3 inputs; it has 2.
    let cfg = MmConfig {
        angles: vec![1],
        ..MmConfig::default()
    };
    assert!(matches!(
        MmPropagator::build(&mut tape, &model, &policy, &vars, &cfg),
        Err(MmError::Shape { .. })
    ));
    let cfg = MmConfig {
        angles: vec![5],
        ..MmConfig::default()
    };
    assert!(matches!(
        MmPropagator::build(&mut tape, &model, &policy, &vars, &cfg),
        Err(MmError::Invalid { .. })
    ));
    let step = MmPropagator::build(&mut tape, &model, &policy, &vars, &MmConfig::default()).unwrap();
    let b3 = Belief::constant(
        &mut tape,
        Mat::<f64>::zeros(1, 3).as_ref(),
        Mat::<f64>::identity(3, 3).as_ref(),
    )
    .unwrap();
    assert!(matches!(step.step(&mut tape, &b3), Err(MmError::Shape { .. })));
}

#[test]
fn a_covariance_that_is_not_psd_is_an_error_naming_stage_and_step() {
    let (model, policy) = setup();
    let mut tape = Tape::new();
    let vars = policy.current_vars(&mut tape, Leaf::Constant).unwrap();
    let step = MmPropagator::build(&mut tape, &model, &policy, &vars, &MmConfig::default()).unwrap();
    let indefinite = faer::mat![[0.1, 0.3], [0.3, 0.1]];
    let b = Belief::constant(&mut tape, faer::mat![[0.0, 0.0]].as_ref(), indefinite.as_ref()).unwrap();
    match step.step(&mut tape, &b) {
        Err(MmError::NotPsd {
            stage, min_eigenvalue, ..
        }) => {
            assert_eq!(stage, "joint state-action");
            assert!(min_eigenvalue < 0.0);
        }
        other => panic!("expected NotPsd, got {other:?}"),
    }
    // Through the Propagate trait the error stays an MmError, which a
    // rollout tags with the step.
    let err = ut::AtStep::at_step(Propagate::propagate(&step, &mut tape, &b).unwrap_err(), 4);
    assert!(matches!(&err, MmError::AtStep { step: 4, source } if matches!(**source, MmError::NotPsd { .. })));
    assert_eq!(err.step(), Some(4));
    let msg = err.to_string();
    assert!(
        msg.contains("step 4") && msg.contains("not positive semi-definite"),
        "{msg}"
    );
    // A rollout from it stops at the initial state, named step 0.
    let reward = Reward::Exponential(ExponentialReward::with_widths(&[0.0, 0.0], &[1.0, 1.0]).unwrap());
    let err = ut::rollout(&mut tape, &step, &b, 3, &reward, &RolloutOptions::default()).unwrap_err();
    assert!(matches!(err, MmError::Ut(UtError::NotPsd { step: 0, .. })), "{err}");
}

#[test]
fn non_finite_inputs_are_errors() {
    let (model, policy) = setup();
    let mut tape = Tape::new();
    let vars = policy.current_vars(&mut tape, Leaf::Constant).unwrap();
    let step = MmPropagator::build(&mut tape, &model, &policy, &vars, &MmConfig::default()).unwrap();
    let b = Belief::constant(
        &mut tape,
        faer::mat![[f64::NAN, 0.0]].as_ref(),
        Mat::<f64>::identity(2, 2).as_ref(),
    )
    .unwrap();
    assert!(step.step(&mut tape, &b).is_err());
}
