//! Gradient checks (`ad_core::testing::check_vjp`: one random tangent and
//! cotangent against a Richardson-extrapolated central difference) of the
//! unscented transform, the propagation step and the rewards. Covariance
//! inputs are symmetrised inside the checked function (the Cholesky reads
//! one triangle, so only the symmetric function has a full gradient).

use ad_core::testing::{CheckOptions, check_vjp, proptest_config, random_matrix, rng};
use ad_core::{Mat, Tape, Var};
use proptest::prelude::*;
use rand::RngExt;
use ut::{
    Belief, ExponentialReward, LinearReward, PointDraw, PointSet, Reward, Scheme, StepConfig, UtParams, model_moments,
    symmetrize, unscented_transform, ut_step,
};

use super::support::{RbfPolicy, SeGp, ad, rbf_policy, spd};

const TOL: f64 = 1e-6;

fn opts(seed: u64) -> CheckOptions {
    CheckOptions {
        seed,
        ..CheckOptions::default()
    }
}

/// `g(X) = sin(X A) + X B`, `N -> M`.
fn smooth_map(t: &mut Tape, x: Var, a: &Mat<f64>, b: &Mat<f64>) -> ad_core::Result<Var> {
    let a = t.constant_ref(a.as_ref());
    let b = t.constant_ref(b.as_ref());
    let xa = t.matmul(x, a)?;
    let s = t.sin(xa)?;
    let xb = t.matmul(x, b)?;
    t.add(s, xb)
}

/// The gradient check of one propagation step with `config`, with respect
/// to the input belief and the parameters of an RBF policy (4 basis
/// functions, `f` actions), through a random SE-GP model on `n` points.
fn step_gradient_check(seed: u64, d: usize, f: usize, n: usize, config: &StepConfig) -> ad_core::testing::GradCheck {
    let mut r = rng(seed);
    let gp = SeGp::random(seed, n, d + f, d, 0.3);
    let policy = RbfPolicy::random(seed + 1, 4, d, f, 1.0, 1.0, 1.5);
    let m0 = random_matrix(&mut r, 1, d) * 0.5;
    let s0 = spd(&mut r, d, 0.1);
    let fun = |t: &mut Tape, v: &[Var]| {
        let gpv = gp.vars(t);
        let a_max = t.constant(Mat::from_fn(1, f, |_, _| 1.5));
        let pol = rbf_policy([v[2], v[3], v[4]], a_max);
        let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
        let cov = ad(symmetrize(t, v[1]))?;
        let b = Belief { mean: v[0], cov };
        let next = ad(ut_step(t, &b, config, &pol, &model))?.next;
        t.vcat(&[next.mean, next.cov])
    };
    let mut inputs = vec![m0, s0];
    inputs.extend(policy.blocks());
    check_vjp(fun, &inputs, opts(seed)).unwrap()
}

proptest! {
    #![proptest_config(proptest_config(24))]

    /// Mean, covariance and cross-covariance of the UT with respect to `mu`
    /// and `P`, for a range of dimensions and UT parameters.
    #[test]
    fn unscented_transform_gradients(seed in 0u64..10_000, n in 1usize..5, m in 1usize..4, which in 0usize..3) {
        let mut r = rng(seed);
        let mu = random_matrix(&mut r, 1, n);
        let p = spd(&mut r, n, 0.3);
        let a = random_matrix(&mut r, n, m);
        let b = random_matrix(&mut r, n, m);
        let params = [UtParams::default(), UtParams::new(1.0, 2.0, 3.0 - n as f64 + 0.5), UtParams::new(0.7, 2.0, 1.0)][which];
        let f = |t: &mut Tape, v: &[Var]| {
            let ps = ad(symmetrize(t, v[1]))?;
            let out = ad(unscented_transform(t, v[0], ps, &params, |t, x| Ok(smooth_map(t, x, &a, &b)?)))?;
            t.vcat(&[out.mean, out.cov, out.cross_cov])
        };
        let c = check_vjp(f, &[mu, p], opts(seed)).unwrap();
        prop_assert!(c.rel_error < TOL, "{c:?}");
    }

    /// One propagation step (each scheme) with respect to the input belief
    /// and the parameters of an RBF policy, through a random SE-GP model.
    /// `F <= D - 1`: with the default parameters the joint `S~` of the
    /// two-stage schemes has rank at most `2D - 1` (module docs of `step`),
    /// and a singular `S~` would need jitter, which is not differentiable.
    #[test]
    fn propagation_step_gradients(seed in 0u64..10_000, d in 2usize..5, f_pick in 0usize..3, scheme in 0usize..3, variance in any::<bool>()) {
        let f = 1 + f_pick % (d - 1);
        let scheme = [Scheme::TwoStage, Scheme::SingleStage, Scheme::ThesisAlgorithm3][scheme];
        let config = StepConfig {
            scheme,
            model_variance: variance && scheme != Scheme::ThesisAlgorithm3,
            ..StepConfig::default()
        };
        let c = step_gradient_check(seed, d, f, 15, &config);
        prop_assert!(c.rel_error < TOL, "{c:?}");
    }

    /// The propagation step with a Gauss-Hermite model stage, with respect
    /// to the input belief and the policy's parameters (two-stage and
    /// single-stage, 3 or 5 nodes per dimension).
    #[test]
    fn gauss_hermite_step_gradients(seed in 0u64..10_000, d in 2usize..4, single in any::<bool>(), five in any::<bool>()) {
        let config = StepConfig {
            scheme: if single { Scheme::SingleStage } else { Scheme::TwoStage },
            model_points: PointSet::GaussHermite { points_per_dim: if five { 5 } else { 3 } },
            ..StepConfig::default()
        };
        let c = step_gradient_check(seed, d, 1, 12, &config);
        prop_assert!(c.rel_error < TOL, "{c:?}");
    }

    /// The model moments with the points turned by a random rotation
    /// (unscented and 3-point Gauss-Hermite) or drawn as a random symmetric
    /// set, with respect to the input Gaussian.
    #[test]
    fn drawn_model_moment_gradients(seed in 0u64..10_000, e in 2usize..5, kind in 0usize..3) {
        let mut r = rng(seed);
        let gp = SeGp::random(seed, 10, e, 2, 0.3);
        let m0 = random_matrix(&mut r, 1, e) * 0.5;
        let s0 = spd(&mut r, e, 0.1);
        let rotation = random_matrix(&mut r, e, e).qr().compute_Q();
        let gaussian = random_matrix(&mut r, e + 2, e);
        let (model_points, draw) = match kind {
            0 => (PointSet::Unscented, PointDraw::Rotation(rotation.as_ref())),
            1 => (PointSet::GaussHermite { points_per_dim: 3 }, PointDraw::Rotation(rotation.as_ref())),
            _ => (PointSet::RandomSymmetric { pairs: e + 2 }, PointDraw::Gaussian(gaussian.as_ref())),
        };
        let config = StepConfig { model_points, ..StepConfig::default() };
        let fun = |t: &mut Tape, v: &[Var]| {
            let gpv = gp.vars(t);
            let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
            let cov = ad(symmetrize(t, v[1]))?;
            let input = Belief { mean: v[0], cov };
            let out = ad(model_moments(t, &input, 2, &config, &model, Some(draw)))?;
            t.vcat(&[out.mean, out.cov, out.cross])
        };
        let c = check_vjp(fun, &[m0, s0], opts(seed)).unwrap();
        prop_assert!(c.rel_error < TOL, "{c:?}");
    }

    /// Expected reward and its variance: exponential (full and partly zero
    /// weight), linear, and a weighted sum with every cross term.
    #[test]
    fn reward_gradients(seed in 0u64..10_000, d in 1usize..5, kind in 0usize..4) {
        let mut r = rng(seed);
        let m = random_matrix(&mut r, 1, d);
        let s = spd(&mut r, d, 0.5);
        let target: Vec<f64> = (0..d).map(|_| r.random_range(-1.0..1.0)).collect();
        let w_full = spd(&mut r, d, 1.0);
        let mut w_part = w_full.clone();
        for i in 0..d {
            w_part[(0, i)] = 0.0;
            w_part[(i, 0)] = 0.0;
        }
        let lin: Vec<f64> = (0..d).map(|_| r.random_range(-1.0..1.0)).collect();
        let exp_full = Reward::Exponential(ExponentialReward::new(&target, w_full.as_ref()).unwrap());
        let exp_part = Reward::Exponential(ExponentialReward::new(&target, w_part.as_ref()).unwrap());
        let linear = Reward::Linear(LinearReward::new(&lin).unwrap());
        let reward = match kind {
            0 => exp_full.clone(),
            1 => exp_part.clone(),
            2 => linear.clone(),
            _ => Reward::Sum(vec![(0.7, exp_full), (-1.3, exp_part), (0.2, linear)]),
        };
        let fun = |t: &mut Tape, v: &[Var]| {
            let b = Belief { mean: v[0], cov: v[1] };
            let rm = ad(reward.moments(t, &b))?;
            t.hcat(&[rm.mean, rm.variance])
        };
        let c = check_vjp(fun, &[m, s], opts(seed)).unwrap();
        prop_assert!(c.rel_error < TOL, "{c:?}");
    }
}

/// The same input used twice (the covariance is both the belief's and a
/// term of the output): accumulation, not overwriting.
#[test]
fn step_gradient_with_shared_inputs() {
    let d = 2;
    let gp = SeGp::random(3, 12, 3, d, 0.3);
    let policy = RbfPolicy::random(4, 5, d, 1, 1.0, 1.0, 1.0);
    let f = |t: &mut Tape, v: &[Var]| {
        let gpv = gp.vars(t);
        let a_max = t.constant(faer::mat![[1.0]]);
        let pol = rbf_policy([v[2], v[3], v[4]], a_max);
        let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
        let cov = ad(symmetrize(t, v[1]))?;
        let b = Belief { mean: v[0], cov };
        let next = ad(ut_step(t, &b, &StepConfig::default(), &pol, &model))?.next;
        let both = t.add(next.cov, cov)?;
        let m2 = t.mul(next.mean, v[0])?;
        t.vcat(&[m2, both])
    };
    let mut inputs = vec![faer::mat![[0.2, -0.1]], faer::mat![[0.05, 0.01], [0.01, 0.03]]];
    inputs.extend(policy.blocks());
    for seed in 0..4 {
        let c = check_vjp(f, &inputs, opts(seed)).unwrap();
        assert!(c.rel_error < TOL, "{c:?}");
    }
}
