//! Bad input gives typed errors that name the problem, never panics.

use ad_core::{AdError, JitterPolicy, Mat, Tape};

#[test]
fn shape_mismatch_names_the_op_and_both_shapes() {
    let mut t = Tape::new();
    let a = t.constant(Mat::zeros(2, 3));
    let b = t.constant(Mat::zeros(4, 5));
    let e = t.matmul(a, b).unwrap_err();
    assert_eq!(
        e,
        AdError::ShapeMismatch {
            op: "matmul",
            left: (2, 3),
            right: (4, 5)
        }
    );
    let msg = e.to_string();
    assert!(
        msg.contains("matmul") && msg.contains("(2, 3)") && msg.contains("(4, 5)"),
        "{msg}"
    );
    assert!(matches!(t.add(a, b), Err(AdError::ShapeMismatch { op: "add", .. })));
    assert!(matches!(
        t.block(a, 1, 1, 2, 2),
        Err(AdError::InvalidShape { op: "block", .. })
    ));
    assert!(matches!(
        t.cholesky(a),
        Err(AdError::InvalidShape { op: "cholesky", .. })
    ));
}

#[test]
fn non_positive_definite_reports_the_pivot() {
    let mut t = Tape::new();
    t.set_jitter_policy(JitterPolicy::strict());
    let a = t.constant(faer::mat![[4.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    match t.cholesky(a).unwrap_err() {
        AdError::NotPositiveDefinite { index, pivot, .. } => {
            assert_eq!(index, 1);
            assert!(pivot.abs() < 1e-12);
        }
        e => panic!("unexpected {e}"),
    }
    // With the default ladder the singular PSD matrix is rescued.
    t.set_jitter_policy(JitterPolicy::default());
    let l = t.cholesky(a).unwrap();
    assert!(t.jitter_used(l).unwrap() > 0.0);
}

#[test]
fn non_finite_input_to_linear_algebra_is_an_error() {
    let mut t = Tape::new();
    let a = t.constant(faer::mat![[1.0, 0.0], [f64::INFINITY, 1.0]]);
    assert!(matches!(t.cholesky(a), Err(AdError::NonFinite { .. })));
}

#[test]
fn gradient_of_a_non_scalar_is_an_error() {
    let mut t = Tape::new();
    let a = t.param(Mat::zeros(2, 2));
    let e = t.exp(a).unwrap();
    assert_eq!(t.backward(e).unwrap_err(), AdError::NotScalar { shape: (2, 2) });
    // backward_with is the way to seed a non-scalar.
    t.backward_with(e, Mat::<f64>::identity(2, 2).as_ref()).unwrap();
    assert_eq!(t.grad(a).unwrap()[(0, 0)], 1.0);
}

#[test]
fn stale_variables_are_caught_after_clear() {
    let mut t = Tape::new();
    let a = t.param(Mat::zeros(1, 1));
    t.clear();
    assert!(matches!(t.exp(a), Err(AdError::StaleVar { .. })));
    assert!(t.grad(a).is_none());
}

#[test]
fn constants_take_no_gradient() {
    let mut t = Tape::new();
    let c = t.constant(faer::mat![[2.0]]);
    let p = t.param(faer::mat![[3.0]]);
    let y = t.mul(c, p).unwrap();
    t.backward(y).unwrap();
    assert!(t.grad(c).is_none());
    assert_eq!(t.grad(p).unwrap()[(0, 0)], 2.0);
    assert!(!t.requires_grad(c).unwrap());
}

#[test]
fn singular_triangular_solve_is_an_error() {
    let mut t = Tape::new();
    let l = t.constant(faer::mat![[1.0, 0.0], [1.0, 0.0]]);
    let b = t.constant(Mat::zeros(2, 1));
    assert!(matches!(t.solve_lower(l, b), Err(AdError::Singular { .. })));
}
