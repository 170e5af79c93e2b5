//! Cholesky, triangular solves, SPD solves and log-determinants on random SPD matrices of sizes 1 to 20.
//!
//! The input of the symmetric ops is built as `A = (X + X^T)/2 + c I` inside
//! the checked function, so the finite difference moves along symmetric
//! directions only, which is the space the symmetric gradient lives in.

use ad_core::testing::{CheckOptions, check_vjp, proptest_config, random_matrix, random_spd, rng};
use ad_core::{Mat, Result, Side, Tape, TriSolveSpec, Triangle, Var};
use proptest::prelude::*;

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

/// `(x + x^T) / 2 + base`, a symmetric matrix near the SPD `base`.
fn sym_near(t: &mut Tape, x: Var, base: &Mat<f64>) -> Result<Var> {
    let xt = t.transpose(x)?;
    let s = t.add(x, xt)?;
    let s = t.scale(s, 0.05)?;
    let b = t.constant(base.clone());
    t.add(s, b)
}

/// A well-conditioned lower-triangular matrix from `x`.
fn lower_from(t: &mut Tape, x: Var, n: usize) -> Result<Var> {
    let mut mask = Mat::<f64>::zeros(n, n);
    let mut eye = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for i in j..n {
            mask[(i, j)] = 1.0;
        }
        eye[(j, j)] = 2.0;
    }
    let m = t.constant(mask);
    let e = t.constant(eye);
    let l = t.mul(x, m)?;
    let l = t.scale(l, 0.3)?;
    t.add(l, e)
}

proptest! {
    #![proptest_config(proptest_config(24))]

    #[test]
    fn cholesky_gradient(n in 1usize..=20, seed in any::<u64>()) {
        let mut r = rng(seed);
        let base = random_spd(&mut r, n, 0.5);
        let x = random_matrix(&mut r, n, n);
        assert_grad(|t, v| { let a = sym_near(t, v[0], &base)?; t.cholesky(a) }, std::slice::from_ref(&x), seed);
        // Through a scalar, as a marginal likelihood uses it.
        assert_grad(|t, v| { let a = sym_near(t, v[0], &base)?; let l = t.cholesky(a)?; t.logdet_chol(l) }, &[x], seed);
    }

    #[test]
    fn triangular_solves(n in 1usize..=20, k in 1usize..4, lower: bool, right: bool, trans: bool, seed in any::<u64>()) {
        let mut r = rng(seed);
        let x = random_matrix(&mut r, n, n);
        let b = if right { random_matrix(&mut r, k, n) } else { random_matrix(&mut r, n, k) };
        let spec = TriSolveSpec {
            side: if right { Side::Right } else { Side::Left },
            triangle: if lower { Triangle::Lower } else { Triangle::Upper },
            transpose: trans,
        };
        assert_grad(|t, v| {
            let l = lower_from(t, v[0], n)?;
            let a = if lower { l } else { t.transpose(l)? };
            t.tri_solve(a, v[1], spec)
        }, &[x, b], seed);
    }

    #[test]
    fn spd_and_cholesky_solves(n in 1usize..=20, k in 1usize..4, seed in any::<u64>()) {
        let mut r = rng(seed);
        let base = random_spd(&mut r, n, 0.5);
        let x = random_matrix(&mut r, n, n);
        let b = random_matrix(&mut r, n, k);
        assert_grad(|t, v| { let a = sym_near(t, v[0], &base)?; t.spd_solve(a, v[1]) }, &[x.clone(), b.clone()], seed);
        assert_grad(|t, v| { let a = sym_near(t, v[0], &base)?; let l = t.cholesky(a)?; t.chol_solve(l, v[1]) }, &[x.clone(), b.clone()], seed);
        // The factor as a free lower-triangular input.
        assert_grad(|t, v| { let l = lower_from(t, v[0], n)?; t.chol_solve(l, v[1]) }, &[x, b], seed);
    }

    #[test]
    fn log_determinant(n in 1usize..=20, seed in any::<u64>()) {
        let mut r = rng(seed);
        let x = random_matrix(&mut r, n, n);
        assert_grad(|t, v| { let l = lower_from(t, v[0], n)?; t.logdet_chol(l) }, std::slice::from_ref(&x), seed);
    }
}
