//! Every elementwise, product, reduction and reshaping op against central
//! finite differences (random shapes, values, cotangent and tangent).

use ad_core::testing::{CheckOptions, check_vjp, proptest_config, random_matrix, rng};
use ad_core::{Mat, Result, Tape, Var};
use proptest::prelude::*;

/// Checks `f` at `inputs` and at the same inputs used twice where the op
/// takes two (which catches overwriting instead of accumulating).
fn assert_grad<F>(f: F, inputs: &[Mat<f64>], seed: u64)
where
    F: Fn(&mut Tape, &[Var]) -> Result<Var>,
{
    let opts = CheckOptions {
        seed,
        ..CheckOptions::default()
    };
    let c = check_vjp(&f, inputs, opts).expect("op evaluates");
    assert!(c.rel_error < 1e-6, "ad {} fd {} rel {}", c.ad, c.fd, c.rel_error);
}

fn mats(seed: u64, shapes: &[(usize, usize)]) -> Vec<Mat<f64>> {
    let mut r = rng(seed);
    shapes.iter().map(|&(a, b)| random_matrix(&mut r, a, b)).collect()
}

/// A positive version of `x` for ops with a restricted domain.
fn positive(t: &mut Tape, x: Var) -> Result<Var> {
    let s = t.square(x)?;
    t.shift(s, 0.5)
}

fn binary(t: &mut Tape, which: u8, a: Var, b: Var) -> Result<Var> {
    match which {
        0 => t.add(a, b),
        1 => t.sub(a, b),
        2 => t.mul(a, b),
        _ => {
            let pb = positive(t, b)?;
            t.div(a, pb)
        }
    }
}

proptest! {
    #![proptest_config(proptest_config(48))]

    #[test]
    fn binary_ops_with_broadcasting(r in 1usize..5, c in 1usize..5, which in 0u8..4, form in 0u8..7, seed in any::<u64>()) {
        // form: 0 same shape; 1/2 scalar right/left; 3/4 row right/left; 5/6 column right/left.
        let (sa, sb) = match form {
            0 => ((r, c), (r, c)),
            1 => ((r, c), (1, 1)),
            2 => ((1, 1), (r, c)),
            3 => ((r, c), (1, c)),
            4 => ((1, c), (r, c)),
            5 => ((r, c), (r, 1)),
            _ => ((r, 1), (r, c)),
        };
        let inputs = mats(seed, &[sa, sb]);
        assert_grad(|t, v| binary(t, which, v[0], v[1]), &inputs, seed);
        // Same operand twice.
        let one = mats(seed, &[(r, c)]);
        assert_grad(|t, v| binary(t, which, v[0], v[0]), &one, seed);
    }

    #[test]
    fn unary_ops(r in 1usize..5, c in 1usize..5, which in 0u8..14, seed in any::<u64>()) {
        let inputs = mats(seed, &[(r, c)]);
        assert_grad(|t, v| {
            let x = v[0];
            match which {
                0 => t.neg(x),
                1 => t.exp(x),
                2 => { let p = positive(t, x)?; t.log(p) }
                3 => { let p = positive(t, x)?; t.sqrt(p) }
                4 => t.square(x),
                5 => { let p = t.shift(x, 2.0)?; t.abs(p) }
                6 => t.tanh(x),
                7 => t.sin(x),
                8 => t.cos(x),
                9 => { let p = positive(t, x)?; t.relu(p) }
                10 => t.softplus(x),
                11 => t.sigmoid(x),
                12 => t.elu(x),
                _ => t.powi(x, 3),
            }
        }, &inputs, seed);
    }

    #[test]
    fn scalar_constant_ops(r in 1usize..5, c in 1usize..5, k in -3.0f64..3.0, seed in any::<u64>()) {
        let inputs = mats(seed, &[(r, c)]);
        assert_grad(|t, v| t.scale(v[0], k), &inputs, seed);
        assert_grad(|t, v| { let s = t.shift(v[0], k)?; t.mul(s, s) }, &inputs, seed);
        assert_grad(|t, v| t.powi(v[0], 2), &inputs, seed);
    }

    #[test]
    fn matmul_with_transposes(m in 1usize..5, k in 1usize..5, n in 1usize..5, ta: bool, tb: bool, seed in any::<u64>()) {
        let sa = if ta { (k, m) } else { (m, k) };
        let sb = if tb { (n, k) } else { (k, n) };
        let inputs = mats(seed, &[sa, sb]);
        assert_grad(|t, v| t.matmul_t(v[0], v[1], ta, tb), &inputs, seed);
        // A^T A and A A^T: the same operand on both sides.
        let one = mats(seed, &[(m, k)]);
        assert_grad(|t, v| t.matmul_tn(v[0], v[0]), &one, seed);
        assert_grad(|t, v| t.matmul_nt(v[0], v[0]), &one, seed);
    }

    #[test]
    fn reductions(r in 1usize..6, c in 1usize..6, seed in any::<u64>()) {
        let inputs = mats(seed, &[(r, c), (r, c)]);
        assert_grad(|t, v| t.sum(v[0]), &inputs[..1], seed);
        assert_grad(|t, v| t.sum_rows(v[0]), &inputs[..1], seed);
        assert_grad(|t, v| t.sum_cols(v[0]), &inputs[..1], seed);
        assert_grad(|t, v| t.dot(v[0], v[1]), &inputs, seed);
        assert_grad(|t, v| t.dot(v[0], v[0]), &inputs[..1], seed);
        let sq = mats(seed, &[(r, r)]);
        assert_grad(|t, v| t.trace(v[0]), &sq, seed);
    }

    #[test]
    fn shape_ops(r in 2usize..6, c in 2usize..6, seed in any::<u64>()) {
        let inputs = mats(seed, &[(r, c), (r, c - 1), (r - 1, c)]);
        assert_grad(|t, v| t.transpose(v[0]), &inputs[..1], seed);
        assert_grad(|t, v| t.block(v[0], 1, 1, r - 1, c - 1), &inputs[..1], seed);
        assert_grad(|t, v| t.rows(v[0], 1, r - 1), &inputs[..1], seed);
        assert_grad(|t, v| t.cols(v[0], 0, 1), &inputs[..1], seed);
        assert_grad(|t, v| t.hcat(&[v[0], v[1], v[0]]), &inputs[..2], seed);
        assert_grad(|t, v| t.vcat(&[v[0], v[1]]), &[inputs[0].clone(), inputs[2].clone()], seed);
        assert_grad(|t, v| t.diag(v[0]), &inputs[..1], seed);
        let col = mats(seed, &[(r, 1)]);
        assert_grad(|t, v| t.diag_mat(v[0]), &col, seed);
        let sq = mats(seed, &[(r, r), (r, 1), (1, 1)]);
        assert_grad(|t, v| t.add_diag(v[0], v[1]), &sq[..2], seed);
        assert_grad(|t, v| t.add_diag(v[0], v[1]), &[sq[0].clone(), sq[2].clone()], seed);
        let row = mats(seed, &[(1, c)]);
        assert_grad(|t, v| t.diag_mat(v[0]), &row, seed);
    }

    #[test]
    fn scaled_squared_distances(n in 1usize..6, m in 1usize..6, d in 1usize..4, seed in any::<u64>()) {
        let inputs = mats(seed, &[(n, d), (m, d), (1, d)]);
        assert_grad(|t, v| { let s = t.square(v[2])?; t.sqdist(v[0], v[1], Some(s)) }, &inputs, seed);
        assert_grad(|t, v| t.sqdist(v[0], v[1], None), &inputs[..2], seed);
        // Symmetric use: the same rows on both sides.
        assert_grad(|t, v| { let s = t.square(v[1])?; t.sqdist(v[0], v[0], Some(s)) }, &[inputs[0].clone(), inputs[2].clone()], seed);
    }
}

#[test]
fn squared_distances_of_duplicates_are_exactly_zero() {
    let x = faer::mat![[0.3, -1.2], [0.3, -1.2]];
    let mut t = Tape::new();
    let v = t.constant(x);
    let d = t.sqdist(v, v, None).unwrap();
    let d = t.value(d).unwrap();
    assert_eq!(d[(0, 1)], 0.0);
    assert_eq!(d[(1, 0)], 0.0);
}

#[test]
fn values_match_hand_computation() {
    let mut t = Tape::new();
    let a = t.constant(faer::mat![[1.0, 2.0], [3.0, 4.0]]);
    let row = t.constant(faer::mat![[10.0, 20.0]]);
    let col = t.constant(faer::mat![[1.0], [2.0]]);
    let s = t.add(a, row).unwrap();
    assert_eq!(t.value(s).unwrap().to_owned(), faer::mat![[11.0, 22.0], [13.0, 24.0]]);
    let s = t.mul(a, col).unwrap();
    assert_eq!(t.value(s).unwrap().to_owned(), faer::mat![[1.0, 2.0], [6.0, 8.0]]);
    let sr = t.sum_rows(a).unwrap();
    assert_eq!(t.value(sr).unwrap().to_owned(), faer::mat![[4.0, 6.0]]);
    let sc = t.sum_cols(a).unwrap();
    assert_eq!(t.value(sc).unwrap().to_owned(), faer::mat![[3.0], [7.0]]);
    let h = t.hcat(&[a, col]).unwrap();
    assert_eq!(
        t.value(h).unwrap().to_owned(),
        faer::mat![[1.0, 2.0, 1.0], [3.0, 4.0, 2.0]]
    );
}

#[test]
fn softplus_and_sigmoid_do_not_overflow() {
    let mut t = Tape::new();
    let x = t.param(faer::mat![[800.0, -800.0]]);
    let y = t.softplus(x).unwrap();
    let v = t.value(y).unwrap().to_owned();
    assert_eq!(v[(0, 0)], 800.0);
    assert!(v[(0, 1)] >= 0.0 && v[(0, 1)] < 1e-300);
    let s = t.sum(y).unwrap();
    t.backward(s).unwrap();
    let g = t.grad(x).unwrap();
    assert_eq!(g[(0, 0)], 1.0);
    assert!(g[(0, 1)].abs() < 1e-300);
}
