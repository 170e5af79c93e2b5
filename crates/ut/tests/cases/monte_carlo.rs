//! The one-step UT moments against a sampled ground truth, for a random
//! SE-GP model (mean plus variance) and a random RBF policy.
//!
//! The ground truth is the Gaussian-input predictive distribution of the
//! GP-mean-plus-variance model: `x ~ N(m, S)`, `u = pi(x)`,
//! `x' = x + mu([x, u]) + sqrt(v([x, u])) eps`. Its moments are estimated by
//! the law of total variance over `N = 200,000` input samples
//! (`E[x'] = E[x + mu]`, `cov[x'] = cov[x + mu] + diag E[v]`, which removes
//! the noise of `eps` from the estimate).
//!
//! Tolerance. The UT is an approximation: its error is a deterministic
//! bias (it integrates polynomials up to degree 3 exactly, and the rest of
//! the Taylor series of the GP and policy not at all), not a sampling
//! error, so it does not shrink with `N`. The test therefore allows
//! `4 standard errors + a bias budget`, with the budget scaled to the
//! predicted spread: mean error `<= 4 SE + 0.04 sqrt(tr S')`, covariance
//! error (Frobenius) `<= 4 SE_cov + 0.08 ||S'||_F`. The regime is a
//! deliberately wide input (standard deviations 0.3 to 0.6, against GP
//! lengthscales 0.8..2 and policy lengthscales 0.5..1.5), wide enough that
//! the UT's bias is well above the Monte Carlo noise (with 4x narrower inputs
//! the measured errors sit at the noise level, ~0.3%). The measured
//! relative errors are printed (worst: mean 1.6%, covariance 3.0%); the
//! budgets leave a factor of about 2.5.

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape};
use ut::{Belief, PointDraw, PointSet, Scheme, StepConfig, ut_step};

use super::support::{RbfPolicy, SeGp, mvn_samples, rbf_on_tape, rbf_values, sample_moments, spd};

const SAMPLES: usize = 200_000;

struct Case {
    gp: SeGp,
    policy: RbfPolicy,
    m: Mat<f64>,
    s: Mat<f64>,
}

fn case(seed: u64, d: usize, f: usize) -> Case {
    let mut r = rng(seed + 1000);
    let gp = SeGp::random(seed, 40, d + f, d, 0.3);
    let policy = RbfPolicy::random(seed + 7, 6, d, f, 1.0, 1.0, 1.0);
    let m = random_matrix(&mut r, 1, d) * 0.5;
    let s = spd(&mut r, d, 0.25);
    Case { gp, policy, m, s }
}

/// Monte Carlo moments of `x'`, with standard errors of the mean entries
/// and of the covariance (Frobenius, from the fourth moments).
fn monte_carlo(c: &Case, seed: u64) -> (Mat<f64>, Mat<f64>, f64, f64) {
    let d = c.m.ncols();
    let mut r = rng(seed);
    let x = mvn_samples(&mut r, c.m.as_ref(), c.s.as_ref(), SAMPLES);
    let u = rbf_values(&c.policy, x.as_ref());
    let xu = Mat::from_fn(
        SAMPLES,
        d + u.ncols(),
        |i, j| if j < d { x[(i, j)] } else { u[(i, j - d)] },
    );
    let (mu, v) = c.gp.predict_values(xu.as_ref());
    let y = Mat::from_fn(SAMPLES, d, |i, j| x[(i, j)] + mu[(i, j)]);
    let (mean, mut cov) = sample_moments(y.as_ref());
    for j in 0..d {
        cov[(j, j)] += (0..SAMPLES).map(|i| v[(i, j)]).sum::<f64>() / SAMPLES as f64;
    }
    let n = SAMPLES as f64;
    let se_mean = ((0..d).map(|j| cov[(j, j)]).sum::<f64>() / n).sqrt();
    // Variance of the sample covariance entries: var[(y_a - m_a)(y_b - m_b)] / n.
    let mut var_cov = 0.0;
    for a in 0..d {
        for b in 0..d {
            let mut s1 = 0.0;
            let mut s2 = 0.0;
            for i in 0..SAMPLES {
                let p = (y[(i, a)] - mean[(0, a)]) * (y[(i, b)] - mean[(0, b)]);
                s1 += p;
                s2 += p * p;
            }
            var_cov += (s2 / n - (s1 / n).powi(2)) / n;
        }
    }
    (mean, cov, se_mean, var_cov.sqrt())
}

fn ut_moments(c: &Case, config: &StepConfig) -> (Mat<f64>, Mat<f64>) {
    let mut tape = Tape::new();
    let gpv = c.gp.vars(&mut tape);
    let (_, pol) = rbf_on_tape(&mut tape, &c.policy, false);
    let model = move |t: &mut Tape, x, w: bool| gpv.predict(t, x, w);
    let b = Belief::constant(&mut tape, c.m.as_ref(), c.s.as_ref()).unwrap();
    let next = ut_step(&mut tape, &b, config, &pol, &model).unwrap().next;
    next.values(&tape).unwrap()
}

fn frob(a: &Mat<f64>) -> f64 {
    super::support::diff_norm(a.as_ref(), Mat::<f64>::zeros(a.nrows(), a.ncols()).as_ref())
}

/// How far predicted moments are from the sampled truth, and the budgets
/// of the module docs they must stay within.
struct Errors {
    em: f64,
    es: f64,
    budget_m: f64,
    budget_s: f64,
    /// `sqrt(tr S')` of the truth, the scale of the mean's budget.
    spread: f64,
}

fn errors(m: &Mat<f64>, s: &Mat<f64>, mc_m: &Mat<f64>, mc_s: &Mat<f64>, se_m: f64, se_s: f64) -> Errors {
    let spread = (0..mc_s.nrows()).map(|j| mc_s[(j, j)]).sum::<f64>().sqrt();
    Errors {
        em: super::support::diff_norm(m.as_ref(), mc_m.as_ref()),
        es: super::support::diff_norm(s.as_ref(), mc_s.as_ref()),
        budget_m: 4.0 * se_m + 0.04 * spread,
        budget_s: 4.0 * se_s + 0.08 * frob(mc_s),
        spread,
    }
}

#[test]
fn one_step_ut_moments_match_monte_carlo() {
    println!("one-step UT vs {SAMPLES}-sample Monte Carlo (errors; budgets in brackets)");
    let mut worst = (0.0f64, 0.0f64);
    for (k, (d, f)) in [(2usize, 1usize), (2, 1), (3, 1), (4, 2)].into_iter().enumerate() {
        let c = case(k as u64, d, f);
        let (mc_m, mc_s, se_m, se_s) = monte_carlo(&c, 100 + k as u64);
        for (name, config) in [
            ("two-stage", StepConfig::default()),
            (
                "single-stage",
                StepConfig {
                    scheme: Scheme::SingleStage,
                    ..StepConfig::default()
                },
            ),
            (
                "two-stage, Gauss-Hermite 3",
                StepConfig {
                    model_points: PointSet::GaussHermite { points_per_dim: 3 },
                    ..StepConfig::default()
                },
            ),
            (
                "single-stage, Gauss-Hermite 5",
                StepConfig {
                    scheme: Scheme::SingleStage,
                    model_points: PointSet::GaussHermite { points_per_dim: 5 },
                    ..StepConfig::default()
                },
            ),
        ] {
            let (m, s) = ut_moments(&c, &config);
            let Errors {
                em,
                es,
                budget_m,
                budget_s,
                spread,
            } = errors(&m, &s, &mc_m, &mc_s, se_m, se_s);
            println!(
                "case {k} (D = {d}, F = {f}) {name:<12}: mean {em:.2e} [{budget_m:.2e}], cov {es:.2e} [{budget_s:.2e}] \
                 (relative {:.3}, {:.3})",
                em / spread,
                es / frob(&mc_s)
            );
            assert!(em <= budget_m, "case {k} {name}: mean error {em:e} > {budget_m:e}");
            assert!(
                es <= budget_s,
                "case {k} {name}: covariance error {es:e} > {budget_s:e}"
            );
            worst = (worst.0.max(em / spread), worst.1.max(es / frob(&mc_s)));
        }
    }
    println!("worst relative errors: mean {:.3}, covariance {:.3}", worst.0, worst.1);
}

/// The model-variance term matters: without it (thesis (3-25)) the
/// predicted covariance misses `E[v]` and is further from the truth, and
/// the uncorrected thesis update is further still.
#[test]
fn corrections_move_the_ut_towards_the_truth() {
    let c = case(11, 2, 1);
    let (_, mc_s, _, _) = monte_carlo(&c, 211);
    let (_, corrected) = ut_moments(&c, &StepConfig::default());
    let (_, no_var) = ut_moments(
        &c,
        &StepConfig {
            model_variance: false,
            ..StepConfig::default()
        },
    );
    let (_, thesis) = ut_moments(&c, &StepConfig::thesis_algorithm3());
    let e = |s: &Mat<f64>| super::support::diff_norm(s.as_ref(), mc_s.as_ref());
    println!(
        "covariance errors: corrected {:.3e}, without model variance {:.3e}, thesis Algorithm 3 {:.3e}",
        e(&corrected),
        e(&no_var),
        e(&thesis)
    );
    assert!(e(&corrected) < e(&no_var));
}

/// The model stage alone, given the joint the UT policy stage formed,
/// is the two-stage step; a joint no wider than the state is an error.
#[test]
fn model_stage_on_the_policy_stage_joint_is_the_two_stage_step() {
    for seed in 0..3 {
        let c = case(seed, 2, 1);
        let mut tape = Tape::new();
        let gpv = c.gp.vars(&mut tape);
        let (_, pol) = rbf_on_tape(&mut tape, &c.policy, false);
        let model = move |t: &mut Tape, x, w: bool| gpv.predict(t, x, w);
        let b = Belief::constant(&mut tape, c.m.as_ref(), c.s.as_ref()).unwrap();
        let config = StepConfig::default();
        let full = ut_step(&mut tape, &b, &config, &pol, &model).unwrap();
        let joint = full.joint.expect("two-stage joint");
        let alone = ut::model_stage(&mut tape, &b, &joint, &config, &model, None).unwrap();
        let (m1, s1) = full.next.values(&tape).unwrap();
        let (m2, s2) = alone.next.values(&tape).unwrap();
        assert_eq!(m1, m2);
        assert_eq!(s1, s2);
        let err = ut::model_stage(&mut tape, &b, &b, &config, &model, None).unwrap_err();
        assert!(err.to_string().contains("joint state-action belief"), "{err}");
    }
}

/// The single-stage step on random symmetric points: each draw is a
/// randomised rule, so one draw is noisy, but averaged over draws its
/// moments come as close to the sampled truth as the fixed rules do (the
/// same budgets), and the draws differ.
#[test]
fn random_symmetric_single_stage_matches_monte_carlo_on_average() {
    const DRAWS: usize = 200;
    for (k, (d, f)) in [(2usize, 1usize), (3, 1)].into_iter().enumerate() {
        let c = case(k as u64, d, f);
        let (mc_m, mc_s, se_m, se_s) = monte_carlo(&c, 100 + k as u64);
        let pairs = 2 * d;
        let config = StepConfig {
            scheme: Scheme::SingleStage,
            model_points: PointSet::RandomSymmetric { pairs },
            ..StepConfig::default()
        };
        let mut r = rng(500 + k as u64);
        let (mut m, mut s) = (Mat::<f64>::zeros(1, d), Mat::<f64>::zeros(d, d));
        let mut first: Option<Mat<f64>> = None;
        let mut differ = false;
        for _ in 0..DRAWS {
            let z = mvn_samples(
                &mut r,
                Mat::<f64>::zeros(1, d).as_ref(),
                Mat::<f64>::identity(d, d).as_ref(),
                pairs,
            );
            let mut tape = Tape::new();
            let gpv = c.gp.vars(&mut tape);
            let (_, pol) = rbf_on_tape(&mut tape, &c.policy, false);
            let model = move |t: &mut Tape, x, w: bool| gpv.predict(t, x, w);
            let b = Belief::constant(&mut tape, c.m.as_ref(), c.s.as_ref()).unwrap();
            let draw = Some(PointDraw::Gaussian(z.as_ref()));
            let next = ut::ut_step_turned(&mut tape, &b, &config, &pol, &model, draw)
                .unwrap()
                .next;
            let (dm, ds) = next.values(&tape).unwrap();
            match &first {
                None => first = Some(dm.clone()),
                Some(f0) => differ |= f0 != &dm,
            }
            m += dm * (1.0 / DRAWS as f64);
            s += ds * (1.0 / DRAWS as f64);
        }
        assert!(differ, "case {k}: every draw gave the same mean");
        let Errors {
            em,
            es,
            budget_m,
            budget_s,
            ..
        } = errors(&m, &s, &mc_m, &mc_s, se_m, se_s);
        println!(
            "case {k} (D = {d}, F = {f}) random symmetric, {pairs} pairs, mean of {DRAWS} draws: \
             mean {em:.2e} [{budget_m:.2e}], cov {es:.2e} [{budget_s:.2e}]"
        );
        assert!(em <= budget_m, "case {k}: mean error {em:e} > {budget_m:e}");
        assert!(es <= budget_s, "case {k}: covariance error {es:e} > {budget_s:e}");
    }
}
