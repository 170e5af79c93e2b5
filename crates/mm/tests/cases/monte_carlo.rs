//! Monte Carlo ground truth (fixed seeds, proptest with `proptest_config`):
//! moment matching's mean and covariance are the exact moments of the
//! GP-mean-plus-variance model, and the policy's and the squashing's
//! moments are exact too, so each agrees with a 200,000-sample estimate
//! within 4 standard errors.
//!
//! # The estimates and their standard errors
//!
//! For `x_k ~ N(mu, Sigma)`, `k = 1..N` (Box-Muller normals through the
//! Cholesky factor of `Sigma`), with the GP's predictive mean `m(x_k)` and
//! latent variance `v(x_k)`:
//!
//! ```text
//! mean:        y_k = m_a(x_k)                                    ->  E[Delta_a]
//! covariance:  y_k = (m_a(x_k) - mbar_a)(m_b(x_k) - mbar_b) + delta_ab v_a(x_k)
//!                                                                ->  cov[Delta_a, Delta_b]
//! cross:       y_k = (x_k - mu)_i (m_a(x_k) - mbar_a)            ->  cov(x_i, Delta_a) = (Sigma V)_ia
//! ```
//!
//! (the law of total variance with the inner expectation taken exactly:
//! no noise is sampled, which only lowers the variance of the estimate).
//! Each estimate is the sample mean `ybar` of its `y_k`, and its standard
//! error is `sd(y) / sqrt(N)` (sample standard deviation, `N - 1`). The
//! `O(1/N)` bias from centring with `mbar` instead of the true mean is
//! `1/sqrt(N)` of a standard error and is ignored. A check passes when
//! `|moment matching - ybar| <= 4 SE` for every entry. The policy,
//! squashing and angle checks use `y_k = u(x_k)` and its centred products
//! the same way; the RBF policy's documented `1e-6` regulariser is
//! subtracted from its covariance first. The policy is checked before
//! squashing: sine squashing is exact for a Gaussian input (checked on its
//! own), and the RBF network's output at a Gaussian state is not Gaussian,
//! so their composition is PILCO's approximation, not an exact moment.

use ad_core::testing::{proptest_config, rng};
use ad_core::{Mat, Tape};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatRef, Par};
use mm::{SeGpModel, gp_moments, trig_moments};
use policies::{Leaf, Policy, Squash};
use proptest::prelude::*;

use super::support::{mvn_samples, random_cov, random_model, random_rbf, uniform};

const SAMPLES: usize = 200_000;
const Z_MAX: f64 = 4.0;

/// Sample means and standard errors of the columns of `y` (`N x q`).
fn mean_and_se(y: &Mat<f64>) -> (Vec<f64>, Vec<f64>) {
    let n = y.nrows() as f64;
    (0..y.ncols())
        .map(|j| {
            let c = y.col_as_slice(j);
            let m = c.iter().sum::<f64>() / n;
            let var = c.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1.0);
            (m, (var / n).sqrt())
        })
        .unzip()
}

/// The per-sample quantities of the module docs for outputs `f` (`N x D`,
/// with latent variances `v`, if any) of inputs `x` (`N x E`, mean `mu`):
/// returns the `z`-scores of `mean` (`1 x D`), `cov` (`D x D`) and
/// `cross = Sigma V` (`E x D`), and the largest.
fn z_scores(
    x: &Mat<f64>,
    mu: MatRef<'_, f64>,
    f: &Mat<f64>,
    v: Option<&Mat<f64>>,
    mean: MatRef<'_, f64>,
    cov: MatRef<'_, f64>,
    cross: MatRef<'_, f64>,
) -> f64 {
    let (n, d, e) = (f.nrows(), f.ncols(), x.ncols());
    let (fbar, fse) = mean_and_se(f);
    let mut worst = 0.0f64;
    for a in 0..d {
        worst = worst.max((mean[(0, a)] - fbar[a]).abs() / fse[a]);
    }
    let pairs: Vec<(usize, usize)> = (0..d).flat_map(|a| (a..d).map(move |b| (a, b))).collect();
    let yc = Mat::from_fn(n, pairs.len(), |k, p| {
        let (a, b) = pairs[p];
        let base = (f[(k, a)] - fbar[a]) * (f[(k, b)] - fbar[b]);
        base + if a == b { v.map_or(0.0, |v| v[(k, a)]) } else { 0.0 }
    });
    let (cbar, cse) = mean_and_se(&yc);
    for (p, &(a, b)) in pairs.iter().enumerate() {
        worst = worst.max((cov[(a, b)] - cbar[p]).abs() / cse[p]);
    }
    let yx = Mat::from_fn(n, e * d, |k, q| {
        let (i, a) = (q / d, q % d);
        (x[(k, i)] - mu[(0, i)]) * (f[(k, a)] - fbar[a])
    });
    let (xbar, xse) = mean_and_se(&yx);
    for q in 0..e * d {
        worst = worst.max((cross[(q / d, q % d)] - xbar[q]).abs() / xse[q]);
    }
    worst
}

/// Predictive means and latent variances (`N x D` each) at the rows of `x`,
/// in batches through dense products.
fn gp_predict(model: &SeGpModel, x: &Mat<f64>) -> (Mat<f64>, Mat<f64>) {
    let (n_s, n, e, d) = (x.nrows(), model.len(), model.input_dim(), model.num_outputs());
    let xt = model.inputs();
    let mut mean = Mat::zeros(n_s, d);
    let mut var = Mat::zeros(n_s, d);
    let batch = 20_000;
    for a in 0..d {
        let inv_l2: Vec<f64> = (0..e).map(|k| model.lengthscales()[(a, k)].powi(-2)).collect();
        let sf2 = model.signal_variance()[a];
        for b0 in (0..n_s).step_by(batch) {
            let b = batch.min(n_s - b0);
            let kst = Mat::from_fn(b, n, |r, i| {
                let d2: f64 = (0..e).map(|k| (x[(b0 + r, k)] - xt[(i, k)]).powi(2) * inv_l2[k]).sum();
                sf2 * (-0.5 * d2).exp()
            });
            let mut m = Mat::zeros(b, 1);
            matmul(
                m.as_mut(),
                Accum::Replace,
                kst.as_ref(),
                model.beta().subcols(a, 1),
                1.0,
                Par::Seq,
            );
            let mut kk = Mat::zeros(b, n);
            matmul(
                kk.as_mut(),
                Accum::Replace,
                kst.as_ref(),
                model.ky_inv(a),
                1.0,
                Par::Seq,
            );
            for r in 0..b {
                mean[(b0 + r, a)] = m[(r, 0)] + model.prior_mean()[a];
                let q: f64 = (0..n).map(|i| kk[(r, i)] * kst[(r, i)]).sum();
                var[(b0 + r, a)] = sf2 - q;
            }
        }
    }
    (mean, var)
}

fn moments_values(tape: &Tape, m: &mm::Moments) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    (
        tape.value(m.mean).unwrap().to_owned(),
        tape.value(m.cov).unwrap().to_owned(),
        tape.value(m.v).unwrap().to_owned(),
    )
}

proptest! {
    #![proptest_config(proptest_config(6))]

    /// Random SE-GPs (random data and hyperparameters) at random input Gaussians.
    #[test]
    fn gp_moment_matching_is_exact(seed in any::<u64>(), n in 8usize..40, e in 1usize..5, d in 1usize..4) {
        let mut r = rng(seed);
        let model = random_model(&mut r, n, e, d);
        let mu = Mat::from_fn(1, e, |_, _| uniform(&mut r, -1.0, 1.0));
        let scale = uniform(&mut r, 0.05, 1.0);
        let sigma = random_cov(&mut r, e, scale, 0.01);
        let mut tape = Tape::new();
        let gp = model.on_tape(&mut tape);
        let (mv, sv) = (tape.constant(mu.clone()), tape.constant(sigma.clone()));
        let out = gp_moments(&mut tape, &gp, mv, sv).unwrap();
        let (mean, cov, v) = moments_values(&tape, &out);
        let cross = &sigma * &v;
        let x = mvn_samples(&mut r, mu.as_ref(), sigma.as_ref(), SAMPLES);
        let (f, var) = gp_predict(&model, &x);
        let z = z_scores(&x, mu.as_ref(), &f, Some(&var), mean.as_ref(), cov.as_ref(), cross.as_ref());
        println!("gp (n {n}, E {e}, D {d}): largest |z| = {z:.2}");
        prop_assert!(z < Z_MAX, "largest z-score {z}");
    }

    /// Random RBF policies at random state Gaussians (the raw output: its
    /// squashed moments are exact only for a Gaussian raw output, which an
    /// RBF network of a Gaussian is not; sine squashing of a Gaussian is
    /// checked below).
    #[test]
    fn rbf_policy_moment_matching_is_exact(seed in any::<u64>(), nb in 2usize..12, d in 1usize..4, f in 1usize..3) {
        let mut r = rng(seed);
        let policy = random_rbf(&mut r, nb, d, f, Squash::None);
        let mu = Mat::from_fn(1, d, |_, _| uniform(&mut r, -1.0, 1.0));
        let scale = uniform(&mut r, 0.05, 1.0);
        let sigma = random_cov(&mut r, d, scale, 0.01);
        let mut tape = Tape::new();
        let vars = policy.current_vars(&mut tape, Leaf::Constant).unwrap();
        let parts = policy.tape_parts(&vars).unwrap();
        let (mv, sv) = (tape.constant(mu.clone()), tape.constant(sigma.clone()));
        let out = mm::rbf_moments(&mut tape, &parts, mv, sv).unwrap();
        let (mean, mut cov, v) = moments_values(&tape, &out);
        for a in 0..f {
            cov[(a, a)] -= mm::POLICY_COV_JITTER;
        }
        let cross = &sigma * &v;
        let x = mvn_samples(&mut r, mu.as_ref(), sigma.as_ref(), SAMPLES);
        let mut u = Mat::zeros(SAMPLES, f);
        let mut row = vec![0.0; d];
        let mut act = vec![0.0; f];
        for k in 0..SAMPLES {
            for j in 0..d {
                row[j] = x[(k, j)];
            }
            policy.act(&row, &mut act).unwrap();
            for a in 0..f {
                u[(k, a)] = act[a];
            }
        }
        let z = z_scores(&x, mu.as_ref(), &u, None, mean.as_ref(), cov.as_ref(), cross.as_ref());
        println!("rbf policy (N_b {nb}, D {d}, F {f}): largest |z| = {z:.2}");
        prop_assert!(z < Z_MAX, "largest z-score {z}");
    }

    /// Sine squashing of a Gaussian (maths.md 6.2): exact moments, and `C`.
    #[test]
    fn sine_squashing_is_exact(seed in any::<u64>(), k in 1usize..4) {
        let mut r = rng(seed);
        let mu = Mat::from_fn(1, k, |_, _| uniform(&mut r, -2.0, 2.0));
        let scale = uniform(&mut r, 0.05, 1.5);
        let sigma = random_cov(&mut r, k, scale, 0.01);
        let a_max: Vec<f64> = (0..k).map(|_| uniform(&mut r, 0.5, 3.0)).collect();
        let mut tape = Tape::new();
        let (mv, sv) = (tape.constant(mu.clone()), tape.constant(sigma.clone()));
        let out = mm::sin_squash(&mut tape, mv, sv, &a_max).unwrap();
        let (mean, cov, c) = moments_values(&tape, &out);
        let cross = &sigma * &c;
        let x = mvn_samples(&mut r, mu.as_ref(), sigma.as_ref(), SAMPLES);
        let u = Mat::from_fn(SAMPLES, k, |s, j| a_max[j] * x[(s, j)].sin());
        let z = z_scores(&x, mu.as_ref(), &u, None, mean.as_ref(), cov.as_ref(), cross.as_ref());
        println!("sin squash (F {k}): largest |z| = {z:.2}");
        prop_assert!(z < Z_MAX, "largest z-score {z}");
    }

    /// Angles as (sin, cos): exact moments too.
    #[test]
    fn trig_augmentation_is_exact(seed in any::<u64>(), k in 1usize..4) {
        let mut r = rng(seed);
        let mu = Mat::from_fn(1, k, |_, _| uniform(&mut r, -3.0, 3.0));
        let scale = uniform(&mut r, 0.05, 2.0);
        let sigma = random_cov(&mut r, k, scale, 0.01);
        let mut tape = Tape::new();
        let (mv, sv) = (tape.constant(mu.clone()), tape.constant(sigma.clone()));
        let out = trig_moments(&mut tape, mv, sv).unwrap();
        let (mean, cov, c) = moments_values(&tape, &out);
        let cross = &sigma * &c;
        let x = mvn_samples(&mut r, mu.as_ref(), sigma.as_ref(), SAMPLES);
        let t = Mat::from_fn(SAMPLES, 2 * k, |s, q| if q % 2 == 0 { x[(s, q / 2)].sin() } else { x[(s, q / 2)].cos() });
        let z = z_scores(&x, mu.as_ref(), &t, None, mean.as_ref(), cov.as_ref(), cross.as_ref());
        println!("trig (I {k}): largest |z| = {z:.2}");
        prop_assert!(z < Z_MAX, "largest z-score {z}");
    }

    /// The augmented state of a step: `[x, sin th, cos th]` with the angle
    /// one of the state dimensions; the cross-covariance of the whole state
    /// with the pair (`Joint::append`, `cov(x, y) = S[:, angle] C`) is exact.
    #[test]
    fn trig_augmented_joint_is_exact(seed in any::<u64>(), angle in 0usize..3) {
        let mut r = rng(seed);
        let d = 3;
        let mu = Mat::from_fn(1, d, |_, _| uniform(&mut r, -2.0, 2.0));
        let scale = uniform(&mut r, 0.05, 1.5);
        let sigma = random_cov(&mut r, d, scale, 0.01);
        let mut tape = Tape::new();
        let b = ut::Belief::constant(&mut tape, mu.as_ref(), sigma.as_ref()).unwrap();
        let joint = mm::Joint::new(&tape, &b).unwrap();
        let (ma, sa) = joint.marginal(&mut tape, &[angle]).unwrap();
        let trig = trig_moments(&mut tape, ma, sa).unwrap();
        let aug = joint.append(&mut tape, &[angle], &trig).unwrap();
        let full_m = tape.value(aug.mean).unwrap().to_owned();
        let full_s = tape.value(aug.cov).unwrap().to_owned();
        let mean = full_m.subcols(d, 2).to_owned();
        let cov = full_s.submatrix(d, d, 2, 2).to_owned();
        let cross = full_s.submatrix(0, d, d, 2).to_owned();
        let x = mvn_samples(&mut r, mu.as_ref(), sigma.as_ref(), SAMPLES);
        let t = Mat::from_fn(SAMPLES, 2, |s, q| if q == 0 { x[(s, angle)].sin() } else { x[(s, angle)].cos() });
        let z = z_scores(&x, mu.as_ref(), &t, None, mean.as_ref(), cov.as_ref(), cross.as_ref());
        println!("trig-augmented joint (angle {angle}): largest |z| = {z:.2}");
        prop_assert!(z < Z_MAX, "largest z-score {z}");
    }
}
