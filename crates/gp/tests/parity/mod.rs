//! Parity with GPyTorch 1.15.2 in float64 (testdata/gpytorch): log marginal
//! likelihood, its gradient with respect to the natural hyperparameters,
//! predictive means, latent and noisy variances and the latent covariance,
//! for all 27 cases, to 1e-8 relative (covariance entries that cancel to
//! far below their scale `sqrt(C_ii C_jj)` relative to that scale).

use ad_core::Tape;
use gp::{ExactGp, GpConfig, GpVars, Hyperparameters, Kernel, KernelVars, Predictive, VarianceKind};

use crate::common::{Case, column, gpytorch_cases, mat, rel};

const TOL: f64 = 1e-8;

fn model(case: &Case) -> ExactGp {
    let x = mat(&case.x);
    let y = column(&case.y);
    let mut gp = ExactGp::new(GpConfig::with_kernel(case.kind()), x.as_ref(), y.as_ref()).unwrap();
    gp.set_hyperparameters(Hyperparameters::new(
        case.lengthscales.clone(),
        case.signal_variance,
        case.noise_variance,
    ))
    .unwrap();
    gp
}

/// Largest relative error per quantity over all cases.
#[derive(Default, Debug)]
struct Worst {
    lml: f64,
    grad: f64,
    mean: f64,
    var_latent: f64,
    var_noisy: f64,
    /// Entries at least 1e-3 of their scale, relative to themselves.
    cov: f64,
    /// All entries, relative to `max(|C_ij|, sqrt(C_ii C_jj))`.
    cov_scaled: f64,
}

#[test]
fn all_cases_match_gpytorch() {
    let cases = gpytorch_cases();
    assert_eq!(cases.len(), 27);
    let mut w = Worst::default();
    for case in &cases {
        let gp = model(case);
        let name = case.name();
        let lml = gp.log_marginal_likelihood().unwrap();
        let (lml2, grad) = gp.log_marginal_likelihood_and_gradient().unwrap();
        w.lml = w.lml.max(rel(lml, case.log_marginal_likelihood));
        w.lml = w.lml.max(rel(lml2, case.log_marginal_likelihood));
        for (g, r) in grad.lengthscales.iter().zip(&case.grad_lengthscales) {
            w.grad = w.grad.max(rel(*g, *r));
        }
        w.grad = w.grad.max(rel(grad.signal_variance, case.grad_signal_variance));
        w.grad = w.grad.max(rel(grad.noise_variance, case.grad_noise_variance));

        let xt = mat(&case.x_test);
        let latent = gp.predict(xt.as_ref(), VarianceKind::Latent).unwrap();
        let noisy = gp.predict(xt.as_ref(), VarianceKind::Noisy).unwrap();
        for j in 0..xt.nrows() {
            w.mean = w.mean.max(rel(latent.mean[(j, 0)], case.pred_mean[j]));
            w.var_latent = w.var_latent.max(rel(latent.variance[(j, 0)], case.pred_var_latent[j]));
            w.var_noisy = w.var_noisy.max(rel(noisy.variance[(j, 0)], case.pred_var_noisy[j]));
        }
        let cov = gp.predict_covariance(xt.as_ref()).unwrap();
        for i in 0..xt.nrows() {
            for j in 0..xt.nrows() {
                let r = &case.pred_cov_latent;
                let scale = (r[i][i] * r[j][j]).sqrt();
                let err = (cov[(i, j)] - r[i][j]).abs();
                // Entries far below their scale sqrt(C_ii C_jj) are
                // differences of O(1) numbers: GPyTorch's own matrix is not
                // symmetric there (up to 3e-3 relative), so they are
                // compared at the scale of the entry.
                w.cov_scaled = w.cov_scaled.max(err / r[i][j].abs().max(scale));
                if r[i][j].abs() >= 1e-3 * scale {
                    w.cov = w.cov.max(err / r[i][j].abs());
                }
            }
        }
        assert!(w.lml < TOL && w.grad < TOL && w.mean < TOL, "{name}: {w:?}");
    }
    eprintln!("GPyTorch parity, max relative error over 27 cases: {w:?}");
    assert!(w.lml < TOL, "log marginal likelihood: {}", w.lml);
    assert!(w.grad < TOL, "gradient: {}", w.grad);
    assert!(w.mean < TOL, "mean: {}", w.mean);
    assert!(w.var_latent < TOL, "latent variance: {}", w.var_latent);
    assert!(w.var_noisy < TOL, "noisy variance: {}", w.var_noisy);
    assert!(w.cov < TOL, "covariance: {}", w.cov);
    assert!(w.cov_scaled < TOL, "covariance (scaled): {}", w.cov_scaled);
}

/// The same numbers through the composable path: the kernel node and the
/// likelihood composed of ad-core's generic ops, then the on-tape predictions.
#[test]
fn composable_tape_path_matches_gpytorch() {
    let mut worst: f64 = 0.0;
    for case in gpytorch_cases() {
        let kernel = case.kind();
        let mut tape = Tape::new();
        let x = tape.constant(mat(&case.x));
        let y = tape.constant(column(&case.y));
        let d = case.input_dim;
        let vars = GpVars {
            lengthscales: tape.param_slice(1, d, &case.lengthscales).unwrap(),
            signal_variance: tape.param_scalar(case.signal_variance),
            noise_variance: tape.param_scalar(case.noise_variance),
        };
        let k = kernel
            .matrix(
                &mut tape,
                x,
                x,
                KernelVars {
                    lengthscales: vars.lengthscales,
                    signal_variance: vars.signal_variance,
                },
            )
            .unwrap();
        let eye = tape.constant(faer::Mat::identity(case.n, case.n));
        let noise = tape.mul(eye, vars.noise_variance).unwrap();
        let ky = tape.add(k, noise).unwrap();
        let nlml = ad_core::testing::composed_nlml(&mut tape, ky, y).unwrap();
        worst = worst.max(rel(-tape.scalar_value(nlml).unwrap(), case.log_marginal_likelihood));
        tape.backward(nlml).unwrap();
        let gl = tape.grad(vars.lengthscales).unwrap();
        for k in 0..d {
            worst = worst.max(rel(-gl[(0, k)], case.grad_lengthscales[k]));
        }
        let gs = tape.grad(vars.signal_variance).unwrap()[(0, 0)];
        let gn = tape.grad(vars.noise_variance).unwrap()[(0, 0)];
        worst = worst.max(rel(-gs, case.grad_signal_variance));
        worst = worst.max(rel(-gn, case.grad_noise_variance));

        let gp = model(&case);
        let mut tape = Tape::new();
        let xt = tape.param(mat(&case.x_test));
        let p = gp.predict_on_tape(&mut tape, xt, VarianceKind::Noisy).unwrap();
        let (mean, var) = (tape.value(p.mean).unwrap(), tape.value(p.variance).unwrap());
        for j in 0..case.x_test.len() {
            worst = worst.max(rel(mean[(j, 0)], case.pred_mean[j]));
            worst = worst.max(rel(var[(j, 0)], case.pred_var_noisy[j]));
        }
    }
    eprintln!("composable tape path vs GPyTorch, max relative error: {worst:e}");
    assert!(worst < TOL, "{worst}");
}
