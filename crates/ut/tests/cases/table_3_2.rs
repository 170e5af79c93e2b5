//! Thesis Table 3-2: the unscented transform against Monte Carlo for
//! `y = exp(x)`, `x ~ N([1, 0.5], diag(0.1, 0.05))`.
//!
//! What the thesis says (section 3-3-1): the pseudo-ground truth is the
//! sample mean and covariance of `10^6` transformed samples; the "normed
//! residual" is `|| X_truth - X_prediction ||_2`. For the mean that is the
//! Euclidean norm of the difference vector; for the covariance matrix we
//! take the Frobenius norm (the default matrix norm of NumPy and PyTorch,
//! which the thesis's Python code would have used); the spectral norm is
//! printed too and differs in the fourth digit here. The thesis does not
//! state the UT parameters of this example. The maths.md defaults
//! `(alpha, beta, kappa) = (1, 0, 0)` give residuals of the printed order
//! (1.2e-3 / 5.1e-2 against the exact moments), and so do the values its
//! text suggests, `beta = 2` with `kappa = D - 3 = -1` (2.3e-3 / 5.8e-2);
//! we use the maths.md defaults and print both. Besides the `10^6`-sample truth
//! the exact lognormal moments are used:
//! `E[y_i] = exp(mu_i + P_ii / 2)`,
//! `cov(y_i, y_j) = exp(mu_i + mu_j + (P_ii + P_jj) / 2) (exp(P_ij) - 1)`.

use ad_core::testing::rng;
use ad_core::{Mat, Tape};
use ut::{UtParams, unscented_transform};

use super::support::{mvn_samples, sample_moments};

const THESIS_UT_MEAN: f64 = 2.19e-3;
const THESIS_UT_COV: f64 = 4.31e-2;

fn exact() -> (Mat<f64>, Mat<f64>) {
    let mu = [1.0, 0.5];
    let p = [[0.1, 0.0], [0.0, 0.05]];
    let mean = Mat::from_fn(1, 2, |_, i| (mu[i] + p[i][i] / 2.0f64).exp());
    let cov = Mat::from_fn(2, 2, |i, j| {
        (mu[i] + mu[j] + (p[i][i] + p[j][j]) / 2.0f64).exp() * f64::exp_m1(p[i][j])
    });
    (mean, cov)
}

fn ut(params: UtParams) -> (Mat<f64>, Mat<f64>) {
    let mut tape = Tape::new();
    let mu = tape.constant(faer::mat![[1.0, 0.5]]);
    let p = tape.constant(faer::mat![[0.1, 0.0], [0.0, 0.05]]);
    let out = unscented_transform(&mut tape, mu, p, &params, |t, x| Ok(t.exp(x)?)).unwrap();
    (
        tape.value(out.mean).unwrap().to_owned(),
        tape.value(out.cov).unwrap().to_owned(),
    )
}

fn mc(seed: u64, n: usize) -> (Mat<f64>, Mat<f64>) {
    let mut r = rng(seed);
    let x = mvn_samples(
        &mut r,
        faer::mat![[1.0, 0.5]].as_ref(),
        faer::mat![[0.1, 0.0], [0.0, 0.05]].as_ref(),
        n,
    );
    let y = Mat::from_fn(n, 2, |i, j| x[(i, j)].exp());
    sample_moments(y.as_ref())
}

fn norm_vec(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    super::support::diff_norm(a.as_ref(), b.as_ref())
}

fn spectral(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    let d = a - b;
    let s = ut::spectrum::spectrum(d.as_ref()).unwrap();
    s.min.abs().max(s.max.abs())
}

#[test]
fn ut_beats_monte_carlo_as_in_table_3_2() {
    let (truth_m, truth_s) = mc(1_000_000, 1_000_000);
    let (exact_m, exact_s) = exact();
    let mut rows = Vec::new();
    for (k, n) in [10usize, 100, 1000].into_iter().enumerate() {
        let (m, s) = mc(10 + k as u64, n);
        rows.push((format!("MC sampling n = {n}"), m, s));
    }
    let (ut_m, ut_s) = ut(UtParams::default());
    rows.push(("UT (1, 0, 0), 5 points".into(), ut_m.clone(), ut_s.clone()));
    let (alt_m, alt_s) = ut(UtParams::new(1.0, 2.0, -1.0));
    rows.push(("UT (1, 2, -1), 5 points".into(), alt_m, alt_s));
    rows.push(("MC truth n = 1e6".into(), truth_m.clone(), truth_s.clone()));

    println!("Table 3-2 (residual norms; truth = 1e6-sample MC | exact lognormal moments)");
    println!(
        "{:<26} {:>12} {:>12} {:>12} | {:>12} {:>12}",
        "method", "mean", "cov (Frob)", "cov (spec)", "mean", "cov (Frob)"
    );
    for (name, m, s) in &rows {
        println!(
            "{:<26} {:>12.3e} {:>12.3e} {:>12.3e} | {:>12.3e} {:>12.3e}",
            name,
            norm_vec(&truth_m, m),
            norm_vec(&truth_s, s),
            spectral(&truth_s, s),
            norm_vec(&exact_m, m),
            norm_vec(&exact_s, s),
        );
    }
    println!("thesis UT row: {THESIS_UT_MEAN:.3e} {THESIS_UT_COV:.3e}");

    // Within 2x of the thesis, against the thesis's own kind of truth.
    let (rm, rs) = (norm_vec(&truth_m, &ut_m), norm_vec(&truth_s, &ut_s));
    assert!(rm <= 2.0 * THESIS_UT_MEAN, "UT mean residual {rm:e}");
    assert!(
        (0.5 * THESIS_UT_COV..=2.0 * THESIS_UT_COV).contains(&rs),
        "UT covariance residual {rs:e}"
    );
    // Against the exact moments (no sampling noise): also within 2x, both ways.
    let (em, es) = (norm_vec(&exact_m, &ut_m), norm_vec(&exact_s, &ut_s));
    assert!(
        (0.5 * THESIS_UT_MEAN..=2.0 * THESIS_UT_MEAN).contains(&em),
        "UT mean vs exact {em:e}"
    );
    assert!(
        (0.5 * THESIS_UT_COV..=2.0 * THESIS_UT_COV).contains(&es),
        "UT covariance vs exact {es:e}"
    );
    // The 1e6-sample truth itself is close to the exact moments.
    assert!(norm_vec(&exact_m, &truth_m) < 3e-3);
    assert!(norm_vec(&exact_s, &truth_s) < 1e-2);
    // The UT is better than 10 and 100 samples (the thesis's claim); with
    // 1000 samples MC is of the same order for this mild nonlinearity.
    for (name, m, s) in &rows[..2] {
        assert!(norm_vec(&truth_m, m) > rm, "{name} mean beats the UT");
        assert!(norm_vec(&truth_s, s) > rs, "{name} covariance beats the UT");
    }
}
