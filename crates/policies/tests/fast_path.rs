//! The fast path `act` equals the tape's `forward` (to 1e-14; in fact to
//! the last bit, which the tests also assert).

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape};
use policies::{AnyPolicy, Leaf, Policy};
use proptest::prelude::*;

use crate::common::{all_policies, policy, proptest_config, squash};

/// The largest `|act(x_i) - forward(X)_i|` over the rows of `x`.
fn max_gap(p: &AnyPolicy, x: &Mat<f64>) -> f64 {
    let (n, d, f) = (x.nrows(), p.state_dim(), p.action_dim());
    let mut tape = Tape::new();
    let vars = p.current_vars(&mut tape, Leaf::Param).unwrap();
    let xv = tape.constant(x.clone());
    let u = p.forward(&mut tape, &vars, xv).unwrap();
    let uv = tape.value(u).unwrap();
    assert_eq!((uv.nrows(), uv.ncols()), (n, f));
    let mut gap = 0.0f64;
    let mut out = vec![0.0; f];
    for i in 0..n {
        let row: Vec<f64> = (0..d).map(|k| x[(i, k)]).collect();
        p.act(&row, &mut out).unwrap();
        for a in 0..f {
            gap = gap.max((out[a] - uv[(i, a)]).abs());
        }
    }
    gap
}

#[test]
fn every_variant_agrees_with_the_tape_bit_for_bit() {
    for (d, f) in [(1, 1), (2, 1), (4, 2), (5, 3)] {
        for p in all_policies(17, d, f) {
            let x = random_matrix(&mut rng(3), 9, d) * 2.0;
            let gap = max_gap(&p, &x);
            assert!(gap <= 1e-14, "{} {:?}: gap {gap}", p.kind(), p.squash());
            assert_eq!(gap, 0.0, "{} {:?}", p.kind(), p.squash());
        }
    }
}

#[test]
fn squashed_actions_respect_the_limits() {
    for p in all_policies(5, 3, 2) {
        if p.squash() == policies::Squash::None {
            continue;
        }
        let mut out = [0.0; 2];
        for i in 0..50 {
            let x = [10.0 * (i as f64 - 25.0), 0.3, -2.0];
            p.act(&x, &mut out).unwrap();
            for a in 0..2 {
                assert!(out[a].abs() <= p.action_max()[a], "{} {out:?}", p.kind());
            }
        }
    }
}

#[test]
fn set_params_changes_the_fast_path_like_the_tape() {
    for mut p in all_policies(23, 3, 2) {
        let theta: Vec<f64> = p.params().iter().map(|t| 0.9 * t + 0.05).collect();
        p.set_params(&theta).unwrap();
        assert_eq!(p.params(), theta);
        let x = random_matrix(&mut rng(8), 6, 3);
        assert_eq!(max_gap(&p, &x), 0.0, "{}", p.kind());
    }
}

proptest! {
    #![proptest_config(proptest_config(64))]

    #[test]
    fn fast_path_equals_tape(
        kind in 0usize..5,
        sq in 0usize..3,
        d in 1usize..6,
        f in 1usize..4,
        n in 1usize..12,
        scale in 0.1f64..5.0,
        seed in 0u64..1_000_000,
    ) {
        let p = policy(kind, seed, d, f, squash(sq));
        let x = random_matrix(&mut rng(seed ^ 0x99), n, d) * scale;
        let gap = max_gap(&p, &x);
        prop_assert!(gap <= 1e-14, "{}: gap {}", p.kind(), gap);
    }
}

/// What moment matching reads on the tape equals what it reads off it.
#[test]
fn rbf_tape_parts_equal_the_accessors() {
    for kind in [0, 1] {
        let p = policy(kind, 9, 3, 2, squash(1));
        let rbf = p.as_rbf().expect("an RBF policy");
        let mut tape = Tape::new();
        let vars = p.current_vars(&mut tape, Leaf::Param).unwrap();
        let parts = rbf.tape_parts(&vars).unwrap();
        assert_eq!(tape.value(parts.centres).unwrap(), rbf.centres());
        assert_eq!(tape.value(parts.lengthscales).unwrap(), rbf.lengthscales());
        for a in 0..2 {
            let b = tape.value(parts.beta[a]).unwrap();
            let il = tape.value(parts.inv_lengthscales_sq[a]).unwrap();
            for j in 0..rbf.num_basis() {
                assert_eq!(b[(j, 0)], rbf.beta()[(j, a)]);
            }
            for k in 0..3 {
                assert_eq!(il[(0, k)], rbf.inv_lengthscales_sq()[(a, k)]);
            }
        }
        // Direct weights: beta is the weight block itself.
        if kind == 1 {
            assert_eq!(rbf.beta(), rbf.targets());
        }
        assert!(policy(2, 1, 3, 2, squash(0)).as_rbf().is_none());
    }
}

/// Constant leaves take no gradient; the read-back then gives zeros.
#[test]
fn constant_leaves_give_zero_gradients() {
    for p in all_policies(2, 2, 1) {
        let mut tape = Tape::new();
        let vars = p.current_vars(&mut tape, Leaf::Constant).unwrap();
        let x = tape.param(Mat::from_fn(3, 2, |i, j| 0.2 * i as f64 - 0.1 * j as f64));
        let u = p.forward(&mut tape, &vars, x).unwrap();
        let s = tape.sum(u).unwrap();
        tape.backward(s).unwrap();
        let mut g = vec![1.0; p.num_params()];
        p.grad_into(&tape, &vars, &mut g).unwrap();
        assert!(g.iter().all(|&v| v == 0.0));
        assert!(tape.grad(x).is_some());
    }
}

/// `forward` is `forward_unsquashed` followed by the squashing.
#[test]
fn forward_is_squashed_unsquashed_output() {
    for p in all_policies(12, 2, 2) {
        let mut tape = Tape::new();
        let vars = p.current_vars(&mut tape, Leaf::Param).unwrap();
        let x = tape.constant(Mat::from_fn(4, 2, |i, j| 0.3 * i as f64 - 0.2 * j as f64));
        let raw = p.forward_unsquashed(&mut tape, &vars, x).unwrap();
        let u = p.forward(&mut tape, &vars, x).unwrap();
        let (rv, uv) = (tape.value(raw).unwrap(), tape.value(u).unwrap());
        for i in 0..4 {
            for a in 0..2 {
                let want = p.squash().apply(rv[(i, a)], p.action_max()[a]);
                assert_eq!(uv[(i, a)], want);
            }
        }
    }
}
