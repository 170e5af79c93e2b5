//! The fused SE-ARD kernel node: gradients against finite differences, values
//! and gradients against the same kernel composed of generic ops, errors.

use ad_core::testing::{CheckOptions, check_vjp, proptest_config, random_matrix, rng};
use ad_core::{AdError, Mat, Result, Tape, Var};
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

/// `0.5 + x^2`: lengthscales and signal variances away from zero.
fn positive(t: &mut Tape, x: Var) -> Result<Var> {
    let s = t.square(x)?;
    t.shift(s, 0.5)
}

/// The same kernel from generic ops: `sf2 * exp(-1/2 sqdist(a, b, 1 / l^2))`.
fn composed(t: &mut Tape, a: Var, b: Var, l: Var, sf2: Var) -> Result<Var> {
    let one = t.scalar(1.0);
    let l2 = t.square(l)?;
    let inv = t.div(one, l2)?;
    let d2 = t.sqdist(a, b, Some(inv))?;
    let e = t.scale(d2, -0.5)?;
    let k = t.exp(e)?;
    t.mul(k, sf2)
}

proptest! {
    #![proptest_config(proptest_config(48))]

    #[test]
    fn se_kernel_gradient_cross(n in 1usize..7, m in 1usize..7, d in 1usize..4, seed in any::<u64>()) {
        let mut r = rng(seed);
        let inputs = [
            random_matrix(&mut r, n, d) * 2.0,
            random_matrix(&mut r, m, d) * 2.0,
            random_matrix(&mut r, 1, d),
            random_matrix(&mut r, 1, 1),
        ];
        assert_grad(|t, v| {
            let l = positive(t, v[2])?;
            let s = positive(t, v[3])?;
            t.se_ard_kernel(v[0], v[1], l, s)
        }, &inputs, seed);
    }

    #[test]
    fn se_kernel_gradient_gram(n in 1usize..8, d in 1usize..4, seed in any::<u64>()) {
        let mut r = rng(seed);
        let inputs = [
            random_matrix(&mut r, n, d) * 2.0,
            random_matrix(&mut r, 1, d),
            random_matrix(&mut r, 1, 1),
        ];
        // The same rows on both sides (the symmetric path), a general cotangent.
        assert_grad(|t, v| {
            let l = positive(t, v[1])?;
            let s = positive(t, v[2])?;
            t.se_ard_kernel(v[0], v[0], l, s)
        }, &inputs, seed);
        // As a marginal likelihood uses it: Gram matrix + noise, fused NLML.
        let y = random_matrix(&mut r, n, 1);
        assert_grad(|t, v| {
            let l = positive(t, v[1])?;
            let s = positive(t, v[2])?;
            let k = t.se_ard_kernel(v[0], v[0], l, s)?;
            let noise = t.scalar(0.1);
            let ky = t.add_diag(k, noise)?;
            let yv = t.constant(y.clone());
            t.neg_log_marginal_likelihood(ky, yv)
        }, &inputs, seed);
    }

    #[test]
    fn se_kernel_matches_the_composed_kernel(n in 1usize..9, m in 1usize..9, d in 1usize..5, gram: bool, seed in any::<u64>()) {
        let mut r = rng(seed);
        let a = random_matrix(&mut r, n, d) * 2.0;
        let b = if gram { a.clone() } else { random_matrix(&mut r, m, d) * 2.0 };
        let l = Mat::from_fn(1, d, |_, k| 0.5 + 0.3 * k as f64);
        let w = random_matrix(&mut r, n, b.nrows());
        let mut results = Vec::new();
        for fused in [true, false] {
            let mut t = Tape::new();
            let av = t.param(a.clone());
            let bv = if gram { av } else { t.param(b.clone()) };
            let lv = t.param(l.clone());
            let sv = t.param_scalar(1.7);
            let k = if fused { t.se_ard_kernel(av, bv, lv, sv) } else { composed(&mut t, av, bv, lv, sv) }.unwrap();
            // A scalar of all the entries, so the gradients compare too.
            let wv = t.constant(w.clone());
            let s = t.dot(k, wv).unwrap();
            t.backward(s).unwrap();
            let grads: Vec<Mat<f64>> = [av, bv, lv, sv].iter().map(|&v| t.grad(v).unwrap().to_owned()).collect();
            results.push((t.value(k).unwrap().to_owned(), grads));
        }
        let (kf, gf) = &results[0];
        let (kc, gc) = &results[1];
        for j in 0..kf.ncols() {
            for i in 0..kf.nrows() {
                let (x, y) = (kf[(i, j)], kc[(i, j)]);
                prop_assert!((x - y).abs() <= 1e-12 * y.abs().max(1e-300) || (x - y).abs() < 1e-300, "K[{i},{j}] {x} vs {y}");
            }
        }
        for (g1, g2) in gf.iter().zip(gc) {
            let scale = (0..g2.ncols()).flat_map(|j| (0..g2.nrows()).map(move |i| (i, j))).map(|(i, j)| g2[(i, j)].abs()).fold(1e-12, f64::max);
            for j in 0..g1.ncols() {
                for i in 0..g1.nrows() {
                    prop_assert!((g1[(i, j)] - g2[(i, j)]).abs() <= 1e-10 * scale, "{} vs {}", g1[(i, j)], g2[(i, j)]);
                }
            }
        }
    }
}

/// Fused against composed gradients for a general (non-symmetric) cotangent
/// at sizes that span several 32-column panels of the Gram path.
#[test]
fn large_gram_gradients_match_the_composed_kernel() {
    for (n, seed) in [(33, 1), (70, 2), (101, 3)] {
        let mut r = rng(seed);
        let x = random_matrix(&mut r, n, 3) * 2.0;
        let w = random_matrix(&mut r, n, n);
        let mut results = Vec::new();
        for fused in [true, false] {
            let mut t = Tape::new();
            let xv = t.param(x.clone());
            let lv = t.param(faer::mat![[0.6, 1.1, 0.9]]);
            let sv = t.param_scalar(1.4);
            let k = if fused {
                t.se_ard_kernel(xv, xv, lv, sv)
            } else {
                composed(&mut t, xv, xv, lv, sv)
            }
            .unwrap();
            let wv = t.constant(w.clone());
            let s = t.dot(k, wv).unwrap();
            t.backward(s).unwrap();
            let grads: Vec<Mat<f64>> = [xv, lv, sv].iter().map(|&v| t.grad(v).unwrap().to_owned()).collect();
            results.push(grads);
        }
        for (g1, g2) in results[0].iter().zip(&results[1]) {
            let scale = (0..g2.ncols())
                .flat_map(|j| (0..g2.nrows()).map(move |i| (i, j)))
                .map(|(i, j)| g2[(i, j)].abs())
                .fold(1e-12, f64::max);
            for j in 0..g1.ncols() {
                for i in 0..g1.nrows() {
                    assert!(
                        (g1[(i, j)] - g2[(i, j)]).abs() <= 1e-10 * scale,
                        "n = {n}: {} vs {}",
                        g1[(i, j)],
                        g2[(i, j)]
                    );
                }
            }
        }
    }
}

#[test]
fn gram_matrix_is_exactly_symmetric_with_sf2_on_the_diagonal() {
    let mut r = rng(11);
    let x = random_matrix(&mut r, 70, 3);
    let mut t = Tape::new();
    let xv = t.constant(x);
    let l = t.constant(faer::mat![[0.3, 0.9, 1.4]]);
    let s = t.scalar(1.3);
    let k = t.se_ard_kernel(xv, xv, l, s).unwrap();
    let k = t.value(k).unwrap();
    for j in 0..70 {
        assert_eq!(k[(j, j)], 1.3);
        for i in 0..70 {
            assert_eq!(k[(i, j)], k[(j, i)]);
        }
    }
}

#[test]
fn zero_signal_variance_still_has_its_gradient() {
    // K = 0, but dsf2 = sum_ij G_ij exp(-t_ij / 2) must not be lost.
    let mut r = rng(5);
    let x = random_matrix(&mut r, 6, 2);
    let mut grads = Vec::new();
    for fused in [true, false] {
        let mut t = Tape::new();
        let xv = t.param(x.clone());
        let l = t.param(faer::mat![[0.8, 1.1]]);
        let s = t.param_scalar(0.0);
        let k = if fused {
            t.se_ard_kernel(xv, xv, l, s)
        } else {
            composed(&mut t, xv, xv, l, s)
        }
        .unwrap();
        let tot = t.sum(k).unwrap();
        t.backward(tot).unwrap();
        grads.push((
            t.grad(s).unwrap()[(0, 0)],
            t.grad(l).unwrap().to_owned(),
            t.grad(xv).unwrap().to_owned(),
        ));
    }
    assert!((grads[0].0 - grads[1].0).abs() < 1e-12 * grads[1].0.abs());
    assert!(grads[0].0 > 6.0);
    assert_eq!(grads[0].1, Mat::<f64>::zeros(1, 2));
    assert_eq!(grads[0].2, Mat::<f64>::zeros(6, 2));
}

#[test]
fn bad_shapes_and_lengthscales_are_errors() {
    let mut t = Tape::new();
    let a = t.constant(Mat::zeros(4, 3));
    let b = t.constant(Mat::zeros(5, 2));
    let l3 = t.constant(faer::mat![[1.0, 1.0, 1.0]]);
    let l2 = t.constant(faer::mat![[1.0, 1.0]]);
    let col = t.constant(Mat::from_fn(3, 1, |_, _| 1.0));
    let s = t.scalar(1.0);
    let s2 = t.constant(Mat::zeros(1, 2));
    assert!(matches!(
        t.se_ard_kernel(a, b, l3, s),
        Err(AdError::ShapeMismatch {
            op: "se_ard_kernel",
            left: (4, 3),
            right: (5, 2)
        })
    ));
    assert!(matches!(
        t.se_ard_kernel(a, a, l2, s),
        Err(AdError::InvalidShape { .. })
    ));
    assert!(matches!(
        t.se_ard_kernel(a, a, col, s),
        Err(AdError::InvalidShape { .. })
    ));
    assert!(matches!(
        t.se_ard_kernel(a, a, l3, s2),
        Err(AdError::InvalidShape { .. })
    ));
    let l0 = t.constant(faer::mat![[1.0, 0.0, 1.0]]);
    assert!(matches!(t.se_ard_kernel(a, a, l0, s), Err(AdError::NonFinite { .. })));
    let nan = t.scalar(f64::NAN);
    assert!(matches!(t.se_ard_kernel(a, a, l3, nan), Err(AdError::NonFinite { .. })));
    // Empty row sets are fine.
    let e = t.constant(Mat::zeros(0, 3));
    let k = t.se_ard_kernel(e, a, l3, s).unwrap();
    assert_eq!(t.shape(k).unwrap(), (0, 4));
}
