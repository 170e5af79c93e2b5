//! Bad input is a typed error, never a panic, and leaves the policy as it was.

use ad_core::{Mat, Tape};
use policies::{Leaf, Policy, PolicyError};

use crate::common::{all_policies, policy, squash};

#[test]
fn wrong_state_dimension() {
    for p in all_policies(3, 3, 2) {
        let mut u = [0.0; 2];
        let err = p.act(&[1.0, 2.0], &mut u).unwrap_err();
        assert!(matches!(err, PolicyError::StateDim { expected: 3, got: 2 }), "{err}");
        let mut tape = Tape::new();
        let vars = p.current_vars(&mut tape, Leaf::Param).unwrap();
        let x = tape.constant(Mat::zeros(4, 2));
        let err = p.forward(&mut tape, &vars, x).unwrap_err();
        assert!(matches!(err, PolicyError::StateDim { expected: 3, got: 2 }), "{err}");
    }
}

#[test]
fn wrong_action_buffer() {
    let p = policy(0, 1, 2, 1, squash(0));
    let err = p.act(&[0.0, 0.0], &mut [0.0; 2]).unwrap_err();
    assert!(matches!(err, PolicyError::ActionDim { expected: 1, got: 2 }), "{err}");
}

#[test]
fn non_finite_states() {
    for p in all_policies(4, 2, 1) {
        let err = p.act(&[0.0, f64::NAN], &mut [0.0]).unwrap_err();
        assert!(
            matches!(
                err,
                PolicyError::NonFinite {
                    what: "state",
                    index: 1,
                    ..
                }
            ),
            "{err}"
        );
        let mut tape = Tape::new();
        let vars = p.current_vars(&mut tape, Leaf::Param).unwrap();
        let x = tape.constant(faer::mat![[0.0, 1.0], [f64::INFINITY, 0.0]]);
        let err = p.forward(&mut tape, &vars, x).unwrap_err();
        assert!(matches!(err, PolicyError::NonFinite { index: 2, .. }), "{err}");
    }
}

#[test]
fn bad_parameter_vectors_change_nothing() {
    for mut p in all_policies(5, 2, 2) {
        let before = p.clone();
        let n = p.num_params();
        let err = p.set_params(&vec![0.0; n + 1]).unwrap_err();
        assert!(matches!(err, PolicyError::ParamLength { .. }), "{err}");
        let mut bad = p.params();
        bad[n / 2] = f64::NAN;
        let err = p.set_params(&bad).unwrap_err();
        assert!(matches!(err, PolicyError::NonFinite { .. }), "{err}");
        assert_eq!(p, before);
        let mut tape = Tape::new();
        assert!(p.vars(&mut tape, &bad, Leaf::Param).is_err());
        assert!(p.params_into(&mut vec![0.0; n - 1]).is_err());
    }
}

#[test]
fn variables_of_another_policy_are_rejected() {
    let a = policy(0, 1, 2, 1, squash(0));
    let b = policy(3, 1, 2, 1, squash(0));
    let mut tape = Tape::new();
    let vars = b.current_vars(&mut tape, Leaf::Param).unwrap();
    let x = tape.constant(Mat::zeros(1, 2));
    let err = a.forward(&mut tape, &vars, x).unwrap_err();
    assert!(matches!(err, PolicyError::VarsMismatch { .. }), "{err}");
    let err = a.grad_into(&tape, &vars, &mut vec![0.0; a.num_params()]).unwrap_err();
    assert!(matches!(err, PolicyError::VarsMismatch { .. }), "{err}");
    let wrong_blocks = vars.params()[..1].to_vec();
    assert!(a.vars_from_blocks(&mut tape, wrong_blocks).is_err());
    // Stale variables after a clear are an ad-core error.
    let vars = a.current_vars(&mut tape, Leaf::Param).unwrap();
    tape.clear();
    let x = tape.constant(Mat::zeros(1, 2));
    let err = a.forward(&mut tape, &vars, x).unwrap_err();
    assert!(matches!(err, PolicyError::Ad(_)), "{err}");
}
