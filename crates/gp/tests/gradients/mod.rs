//! Reverse-mode gradients of every node of the crate against central
//! differences (ad-core's `check_vjp`: one random tangent and cotangent).

use ad_core::testing::{CheckOptions, check_vjp, random_matrix, rng};
use ad_core::{AdError, Tape, Var};
use faer::Mat;
use gp::{
    ExactGp, GpConfig, GpError, GpVars, Kernel, KernelKind, KernelVars, MarginalLikelihood, MultiOutputGp, Predictive,
    StandardizeConfig, VarianceKind,
};

const KINDS: [KernelKind; 3] = [
    KernelKind::SquaredExponential,
    KernelKind::Matern32,
    KernelKind::Matern52,
];

fn ad(r: gp::Result<Var>) -> ad_core::Result<Var> {
    r.map_err(|e| match e {
        GpError::Ad(a) => a,
        other => AdError::Solver(other.to_string()),
    })
}

fn check(f: impl Fn(&mut Tape, &[Var]) -> ad_core::Result<Var>, inputs: &[Mat<f64>], what: &str) {
    for seed in 0..3 {
        let c = check_vjp(
            &f,
            inputs,
            CheckOptions {
                seed,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(c.rel_error < 1e-6, "{what} (seed {seed}): {c:?}");
    }
}

fn positive_row(d: usize, seed: u64) -> Mat<f64> {
    let mut r = rng(seed);
    let m = random_matrix(&mut r, 1, d);
    Mat::from_fn(1, d, |_, k| 0.6 + 0.5 * m[(0, k)].abs())
}

#[test]
fn kernel_node_gradient_reaches_both_row_sets_and_hyperparameters() {
    let mut r = rng(11);
    let a = random_matrix(&mut r, 6, 3);
    let b = random_matrix(&mut r, 4, 3);
    let l = positive_row(3, 5);
    let s = Mat::from_fn(1, 1, |_, _| 1.3);
    for kind in KINDS {
        check(
            |t, v| {
                ad(kind.matrix(
                    t,
                    v[0],
                    v[1],
                    KernelVars {
                        lengthscales: v[2],
                        signal_variance: v[3],
                    },
                ))
            },
            &[a.clone(), b.clone(), l.clone(), s.clone()],
            kind.name(),
        );
        // The same variable on both sides: both contributions accumulate.
        check(
            |t, v| {
                ad(kind.matrix(
                    t,
                    v[0],
                    v[0],
                    KernelVars {
                        lengthscales: v[1],
                        signal_variance: v[2],
                    },
                ))
            },
            &[a.clone(), l.clone(), s.clone()],
            kind.name(),
        );
    }
}

#[test]
fn fused_marginal_likelihood_gradient_in_every_argument() {
    let mut r = rng(3);
    let x = random_matrix(&mut r, 9, 2);
    let y = random_matrix(&mut r, 9, 1);
    let l = positive_row(2, 8);
    let s = Mat::from_fn(1, 1, |_, _| 0.9);
    let n = Mat::from_fn(1, 1, |_, _| 0.2);
    for kind in KINDS {
        check(
            |t, v| {
                let vars = GpVars {
                    lengthscales: v[2],
                    signal_variance: v[3],
                    noise_variance: v[4],
                };
                ad(MarginalLikelihood::new().neg_log_marginal_likelihood(t, &kind, v[0], v[1], &vars))
            },
            &[x.clone(), y.clone(), l.clone(), s.clone(), n.clone()],
            kind.name(),
        );
    }
}

#[test]
fn fused_likelihood_with_duplicated_inputs_has_finite_matern_gradients() {
    // Rows 0 and 3 coincide: t = 0 off the diagonal, where d r / d sqrt(t)
    // is undefined but d r / d t is finite.
    let mut x = Mat::from_fn(5, 1, |i, _| 0.3 * i as f64);
    x[(3, 0)] = x[(0, 0)];
    let y = Mat::from_fn(5, 1, |i, _| (i as f64).cos());
    for kind in KINDS {
        let mut tape = Tape::new();
        let xv = tape.param(x.clone());
        let yv = tape.constant(y.clone());
        let vars = GpVars {
            lengthscales: tape.param(faer::mat![[0.8]]),
            signal_variance: tape.param_scalar(1.0),
            noise_variance: tape.param_scalar(0.1),
        };
        let v = gp::neg_log_marginal_likelihood(&mut tape, &kind, xv, yv, &vars).unwrap();
        tape.backward(v).unwrap();
        let g = tape.grad(xv).unwrap();
        assert!((0..5).all(|i| g[(i, 0)].is_finite()), "{kind}");
    }
}

#[test]
fn fused_and_composable_likelihoods_agree() {
    let mut r = rng(21);
    let x = random_matrix(&mut r, 12, 3);
    let y = random_matrix(&mut r, 12, 1);
    for kind in KINDS {
        let mut t1 = Tape::new();
        let (xv, yv) = (t1.param(x.clone()), t1.constant(y.clone()));
        let vars = GpVars {
            lengthscales: t1.param(faer::mat![[0.7, 1.1, 1.9]]),
            signal_variance: t1.param_scalar(1.4),
            noise_variance: t1.param_scalar(0.05),
        };
        let v1 = gp::neg_log_marginal_likelihood(&mut t1, &kind, xv, yv, &vars).unwrap();
        t1.backward(v1).unwrap();

        let mut t2 = Tape::new();
        let (xw, yw) = (t2.param(x.clone()), t2.constant(y.clone()));
        let l = t2.param(faer::mat![[0.7, 1.1, 1.9]]);
        let s = t2.param_scalar(1.4);
        let k = kind
            .matrix(
                &mut t2,
                xw,
                xw,
                KernelVars {
                    lengthscales: l,
                    signal_variance: s,
                },
            )
            .unwrap();
        let noise = t2.constant(Mat::<f64>::identity(12, 12) * 0.05);
        let ky = t2.add(k, noise).unwrap();
        let v2 = ad_core::testing::composed_nlml(&mut t2, ky, yw).unwrap();
        t2.backward(v2).unwrap();

        let close = |a: f64, b: f64| (a - b).abs() <= 1e-10 * b.abs().max(1.0);
        assert!(close(t1.scalar_value(v1).unwrap(), t2.scalar_value(v2).unwrap()));
        let (gx1, gx2) = (t1.grad(xv).unwrap(), t2.grad(xw).unwrap());
        for i in 0..12 {
            for k in 0..3 {
                assert!(close(gx1[(i, k)], gx2[(i, k)]), "{kind} dx[{i},{k}]");
            }
        }
        let (gl1, gl2) = (t1.grad(vars.lengthscales).unwrap(), t2.grad(l).unwrap());
        for k in 0..3 {
            assert!(close(gl1[(0, k)], gl2[(0, k)]), "{kind} dl[{k}]");
        }
    }
}

#[test]
fn a_reused_likelihood_recomputes_when_its_buffers_were_taken() {
    // Two nodes from one MarginalLikelihood on one tape: each keeps its own
    // saved buffers, and the first node's backward pass must still be right
    // after the second forward pass.
    let mut r = rng(4);
    let x = random_matrix(&mut r, 7, 2);
    let y1 = random_matrix(&mut r, 7, 1);
    let y2 = random_matrix(&mut r, 7, 1);
    let kind = KernelKind::SquaredExponential;
    let grad_of = |shared: bool| {
        let mut tape = Tape::new();
        let xv = tape.constant(x.clone());
        let (a, b) = (tape.constant(y1.clone()), tape.constant(y2.clone()));
        let vars = GpVars {
            lengthscales: tape.param(faer::mat![[0.9, 1.2]]),
            signal_variance: tape.param_scalar(1.1),
            noise_variance: tape.param_scalar(0.1),
        };
        let m1 = MarginalLikelihood::new();
        let m2 = if shared { m1 } else { MarginalLikelihood::new() };
        let v1 = m1.neg_log_marginal_likelihood(&mut tape, &kind, xv, a, &vars).unwrap();
        let v2 = m2.neg_log_marginal_likelihood(&mut tape, &kind, xv, b, &vars).unwrap();
        let s = tape.add(v1, v2).unwrap();
        tape.backward(s).unwrap();
        tape.grad(vars.lengthscales).unwrap().to_owned()
    };
    let (g1, g2) = (grad_of(true), grad_of(false));
    for k in 0..2 {
        assert!((g1[(0, k)] - g2[(0, k)]).abs() < 1e-12);
    }
}

#[test]
fn tape_predictions_differentiate_with_respect_to_test_inputs() {
    let mut r = rng(9);
    let x = random_matrix(&mut r, 15, 2);
    let y = Mat::from_fn(15, 2, |i, a| {
        if a == 0 {
            (2.0 * x[(i, 0)]).sin() + 3.0
        } else {
            x[(i, 0)] * x[(i, 1)] * 10.0
        }
    });
    let xt = random_matrix(&mut r, 4, 2);
    for kind in KINDS {
        for standardize in [false, true] {
            let config = GpConfig {
                kernel: kind,
                standardize: StandardizeConfig {
                    inputs: standardize,
                    targets: standardize,
                },
                ..GpConfig::default()
            };
            let model = MultiOutputGp::new(config, x.as_ref(), y.as_ref()).unwrap();
            for variance in [VarianceKind::Latent, VarianceKind::Noisy] {
                check(
                    |t, v| {
                        let p = model
                            .predict_on_tape(t, v[0], variance)
                            .map_err(|e| AdError::Solver(e.to_string()))?;
                        t.hcat(&[p.mean, p.variance])
                    },
                    std::slice::from_ref(&xt),
                    kind.name(),
                );
            }
            // The mean alone: its own gradient, and the same values as the
            // mean of the full prediction.
            check(
                |t, v| {
                    model
                        .predict_mean_on_tape(t, v[0])
                        .map_err(|e| AdError::Solver(e.to_string()))
                },
                std::slice::from_ref(&xt),
                kind.name(),
            );
            let mut tape = Tape::new();
            let xv = tape.constant(xt.clone());
            let full = model.predict_on_tape(&mut tape, xv, VarianceKind::Latent).unwrap();
            let alone = model.predict_mean_on_tape(&mut tape, xv).unwrap();
            assert_eq!(tape.value(full.mean).unwrap(), tape.value(alone).unwrap());
            // Single-output too, and the values equal the off-tape ones.
            let single = ExactGp::new(GpConfig::with_kernel(kind), x.as_ref(), y.as_ref().subcols(0, 1)).unwrap();
            let mut tape = Tape::new();
            let xv = tape.constant(xt.clone());
            let p = single.predict_on_tape(&mut tape, xv, VarianceKind::Noisy).unwrap();
            let off = single.predict(xt.as_ref(), VarianceKind::Noisy).unwrap();
            let (m, v) = (tape.value(p.mean).unwrap(), tape.value(p.variance).unwrap());
            for j in 0..4 {
                assert!((m[(j, 0)] - off.mean[(j, 0)]).abs() < 1e-12);
                assert!((v[(j, 0)] - off.variance[(j, 0)]).abs() < 1e-12);
            }
            let m = m.to_owned();
            let alone = single.predict_mean_on_tape(&mut tape, xv).unwrap();
            assert_eq!(tape.value(alone).unwrap(), m.as_ref());
        }
    }
}

#[test]
fn likelihood_gradient_in_data_units_with_standardisation() {
    // d log p / d theta (data units) against central differences through
    // set_hyperparameters, with both standardisations on.
    let mut r = rng(31);
    let x = random_matrix(&mut r, 10, 2) * 3.0;
    let y = Mat::from_fn(10, 1, |i, _| 5.0 + 2.0 * x[(i, 0)].sin() + x[(i, 1)]);
    let config = GpConfig {
        standardize: StandardizeConfig {
            inputs: true,
            targets: true,
        },
        ..GpConfig::default()
    };
    let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    let h0 = gp::Hyperparameters::new(vec![1.7, 2.5], 3.0, 0.2);
    gp.set_hyperparameters(h0.clone()).unwrap();
    let (lml, g) = gp.log_marginal_likelihood_and_gradient().unwrap();
    assert!((lml - gp.log_marginal_likelihood().unwrap()).abs() < 1e-10);
    let mut probe = |f: &dyn Fn(&mut gp::Hyperparameters, f64), an: f64| {
        let h = 1e-5;
        let mut hp = h0.clone();
        f(&mut hp, h);
        gp.set_hyperparameters(hp).unwrap();
        let up = gp.log_marginal_likelihood().unwrap();
        let mut hm = h0.clone();
        f(&mut hm, -h);
        gp.set_hyperparameters(hm).unwrap();
        let down = gp.log_marginal_likelihood().unwrap();
        let fd = (up - down) / (2.0 * h);
        assert!((fd - an).abs() < 1e-6 * an.abs().max(1.0), "{fd} vs {an}");
    };
    probe(&|h, e| h.lengthscales[0] += e, g.lengthscales[0]);
    probe(&|h, e| h.lengthscales[1] += e, g.lengthscales[1]);
    probe(&|h, e| h.signal_variance += e, g.signal_variance);
    probe(&|h, e| h.noise_variance += e, g.noise_variance);
}

#[test]
fn two_thread_inverse_gives_the_same_gradient() {
    let mut r = rng(77);
    let x = random_matrix(&mut r, 600, 3) * 2.0;
    let y = random_matrix(&mut r, 600, 1);
    let grad = |two: bool| {
        let mut tape = Tape::new();
        let (xv, yv) = (tape.param(x.clone()), tape.constant(y.clone()));
        let vars = GpVars {
            lengthscales: tape.param(faer::mat![[0.8, 1.3, 2.0]]),
            signal_variance: tape.param_scalar(1.1),
            noise_variance: tape.param_scalar(0.05),
        };
        let mll = MarginalLikelihood::new().with_two_threads(two);
        let v = mll
            .neg_log_marginal_likelihood(&mut tape, &KernelKind::Matern52, xv, yv, &vars)
            .unwrap();
        tape.backward(v).unwrap();
        (
            tape.grad(vars.lengthscales).unwrap().to_owned(),
            tape.grad(xv).unwrap().to_owned(),
        )
    };
    let ((l1, x1), (l2, x2)) = (grad(false), grad(true));
    for k in 0..3 {
        assert!((l1[(0, k)] - l2[(0, k)]).abs() <= 1e-9 * l1[(0, k)].abs().max(1.0));
    }
    for i in 0..600 {
        for k in 0..3 {
            assert!((x1[(i, k)] - x2[(i, k)]).abs() <= 1e-9 * x1[(i, k)].abs().max(1.0));
        }
    }
}
