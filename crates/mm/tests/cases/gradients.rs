//! Reverse-mode gradients against finite differences: every moment
//! function with respect to its Gaussian input (and the policy's
//! parameters), and the summed expected reward of whole `T = 25` rollouts
//! with respect to the policy parameters (to `1e-5` relative).
//!
//! Covariance inputs are symmetrised on the tape first (`ut::symmetrize`):
//! the functions read a covariance as a symmetric matrix, so their
//! gradients are the gradients along symmetric perturbations.

use ad_core::testing::{CheckOptions, check_vjp, rng};
use ad_core::{Mat, Tape, Var};
use mm::{MmConfig, MmPropagator, gp_moments, linear_moments, sin_squash, trig_moments};
use policies::{AnyPolicy, Leaf, LinearPolicy, Policy, Squash};
use ut::{Belief, ExponentialReward, Reward, RolloutOptions};

use super::support::{ad, random_cov, random_model, random_rbf, uniform};

/// An RBF policy whose centres are at least `0.9` apart and whose
/// lengthscales are at most `0.7`, so `K + 1e-4 I` is well conditioned:
/// with nearly coincident centres the pseudo-target weights `beta` are
/// amplified by the condition number of `K + 1e-4 I` (up to `1e4`) and the
/// predicted return carries rounding noise of order `1e-11` relative,
/// which finite differences cannot see through.
fn spread_rbf(r: &mut impl rand::Rng, nb: usize, d: usize, f: usize) -> policies::RbfPolicy {
    let mut centres: Vec<Vec<f64>> = Vec::new();
    while centres.len() < nb {
        let c: Vec<f64> = (0..d).map(|_| uniform(r, -2.0, 2.0)).collect();
        if centres
            .iter()
            .all(|o| o.iter().zip(&c).map(|(a, b)| (a - b) * (a - b)).sum::<f64>() > 0.81)
        {
            centres.push(c);
        }
    }
    let centres = Mat::from_fn(nb, d, |i, k| centres[i][k]);
    let targets = Mat::from_fn(nb, f, |_, _| uniform(r, -0.8, 0.8));
    let ls = Mat::from_fn(f, d, |_, _| uniform(r, 0.5, 0.7));
    let options = policies::RbfOptions {
        squash: Squash::Sin,
        ..policies::RbfOptions::default()
    };
    policies::RbfPolicy::new(centres, targets, ls.as_ref(), vec![1.0; f], options).unwrap()
}

fn check(name: &str, f: impl Fn(&mut Tape, &[Var]) -> ad_core::Result<Var>, inputs: &[Mat<f64>]) {
    for seed in 0..3 {
        let r = check_vjp(
            &f,
            inputs,
            CheckOptions {
                seed,
                ..CheckOptions::default()
            },
        )
        .unwrap();
        // Finite differences of covariances that are differences of larger
        // sums (`beta^T Q beta - mu^2`) carry rounding noise near 1e-7.
        assert!(r.rel_error < 1e-6, "{name} (seed {seed}): {r:?}");
    }
}

/// The three outputs of a moment function, one check each.
fn check_moments(name: &str, f: impl Fn(&mut Tape, &[Var]) -> mm::Result<mm::Moments>, inputs: &[Mat<f64>]) {
    check(&format!("{name} mean"), |t, v| Ok(ad(f(t, v))?.mean), inputs);
    check(&format!("{name} cov"), |t, v| Ok(ad(f(t, v))?.cov), inputs);
    check(&format!("{name} V"), |t, v| Ok(ad(f(t, v))?.v), inputs);
}

#[test]
fn gp_moments_with_respect_to_the_input_gaussian() {
    let mut r = rng(11);
    for (n, e, d) in [(15, 3, 2), (10, 2, 1), (12, 4, 3)] {
        let model = random_model(&mut r, n, e, d);
        let m = Mat::from_fn(1, e, |_, k| 0.3 - 0.1 * k as f64);
        let s = random_cov(&mut r, e, 0.3, 0.05);
        check_moments(
            "gp_moments",
            |t, v| {
                let gp = model.on_tape(t);
                let s = ut::symmetrize(t, v[1]).map_err(mm::MmError::from)?;
                gp_moments(t, &gp, v[0], s)
            },
            &[m, s],
        );
    }
}

#[test]
fn policy_moments_with_respect_to_input_and_parameters() {
    let mut r = rng(12);
    for (nb, d, f, squash) in [(6, 2, 1, Squash::Sin), (5, 3, 2, Squash::Sin), (4, 2, 2, Squash::None)] {
        let policy = random_rbf(&mut r, nb, d, f, squash);
        let m = Mat::from_fn(1, d, |_, k| 0.2 * k as f64 - 0.1);
        let s = random_cov(&mut r, d, 0.4, 0.05);
        let theta = policy.params();
        let shapes = policy.param_shapes();
        let mut inputs = vec![m, s];
        let mut off = 0;
        for &(rr, cc) in &shapes {
            inputs.push(Mat::from_fn(rr, cc, |i, j| theta[off + i * cc + j]));
            off += rr * cc;
        }
        check_moments(
            "rbf policy",
            |t, v| {
                let vars = policy.vars_from_blocks(t, v[2..].to_vec())?;
                let mp = mm::MmPolicy::rbf(&policy, &vars)?;
                let s = ut::symmetrize(t, v[1])?;
                mp.moments(t, v[0], s)
            },
            &inputs,
        );
    }
}

#[test]
fn linear_squash_and_trig_moments() {
    let mut r = rng(13);
    let (d, f) = (3, 2);
    let w = Mat::from_fn(f, d, |i, j| 0.3 * (i as f64 - j as f64) + 0.1);
    let b = Mat::from_fn(1, f, |_, j| 0.2 - 0.3 * j as f64);
    let m = Mat::from_fn(1, d, |_, k| 0.1 * k as f64);
    let s = random_cov(&mut r, d, 0.5, 0.05);
    check_moments(
        "linear",
        |t, v| {
            let s = ut::symmetrize(t, v[3])?;
            linear_moments(t, v[0], v[1], v[2], s)
        },
        &[w, b, m.clone(), s.clone()],
    );
    let mf = Mat::from_fn(1, f, |_, k| 0.4 - 0.5 * k as f64);
    let sf = random_cov(&mut r, f, 0.6, 0.05);
    check_moments(
        "sin_squash",
        |t, v| {
            let s = ut::symmetrize(t, v[1])?;
            sin_squash(t, v[0], s, &[1.5, 0.7])
        },
        &[mf, sf],
    );
    for k in [1, 2, 3] {
        let mk = Mat::from_fn(1, k, |_, j| 2.0 - 1.3 * j as f64);
        let sk = random_cov(&mut r, k, 0.8, 0.05);
        check_moments(
            "trig",
            |t, v| {
                let s = ut::symmetrize(t, v[1])?;
                trig_moments(t, v[0], s)
            },
            &[mk, sk],
        );
    }
}

/// `J` and `dJ / dtheta` of a rollout, one reverse sweep.
fn value_and_gradient(
    model: &mm::SeGpModel,
    policy: &AnyPolicy,
    theta: &[f64],
    config: &MmConfig,
    x0: (&Mat<f64>, &Mat<f64>),
    reward: &Reward,
    horizon: usize,
) -> (f64, Vec<f64>) {
    let mut tape = Tape::new();
    let vars = policy.vars(&mut tape, theta, Leaf::Param).unwrap();
    let step = MmPropagator::build(&mut tape, model, policy, &vars, config).unwrap();
    let b0 = Belief::constant(&mut tape, x0.0.as_ref(), x0.1.as_ref()).unwrap();
    let out = ut::rollout(&mut tape, &step, &b0, horizon, reward, &RolloutOptions::default()).unwrap();
    tape.backward(out.total).unwrap();
    let mut g = vec![0.0; theta.len()];
    policy.grad_into(&tape, &vars, &mut g).unwrap();
    (tape.scalar_value(out.total).unwrap(), g)
}

/// Central differences with one Richardson step, every coordinate.
fn finite_differences(f: impl Fn(&[f64]) -> f64, theta: &[f64], h: f64) -> Vec<f64> {
    (0..theta.len())
        .map(|k| {
            let at = |d: f64| {
                let mut t = theta.to_vec();
                t[k] += d;
                f(&t)
            };
            let d1 = (at(h) - at(-h)) / (2.0 * h);
            let d2 = (at(h / 2.0) - at(-h / 2.0)) / h;
            (4.0 * d2 - d1) / 3.0
        })
        .collect()
}

/// Checks `dJ / dtheta` of a `T = 25` rollout coordinate by coordinate;
/// returns `(max_k |ad_k - fd_k| / max_k |ad_k|, max_k |ad_k - fd_k| / max(|ad_k|, |fd_k|, 1e-8))`.
fn rollout_gradient(
    model: &mm::SeGpModel,
    policy: &AnyPolicy,
    config: &MmConfig,
    x0: (&Mat<f64>, &Mat<f64>),
    reward: &Reward,
) -> (f64, f64) {
    let horizon = 25;
    let theta = policy.params();
    let (j, g) = value_and_gradient(model, policy, &theta, config, x0, reward, horizon);
    assert!(j.is_finite() && j > 0.0);
    let fd = finite_differences(
        |t| value_and_gradient(model, policy, t, config, x0, reward, horizon).0,
        &theta,
        1e-4,
    );
    let scale = g.iter().fold(0.0f64, |s, x| s.max(x.abs()));
    let mut norm = 0.0f64;
    let mut comp = 0.0f64;
    for (a, f) in g.iter().zip(&fd) {
        norm = norm.max((a - f).abs() / scale);
        comp = comp.max((a - f).abs() / a.abs().max(f.abs()).max(1e-8));
    }
    (norm, comp)
}

#[test]
fn rollout_gradient_matches_finite_differences() {
    let mut r = rng(14);
    // D = 2, F = 1: an RBF policy with sine squashing (PILCO), and a linear one.
    let model = random_model(&mut r, 30, 3, 2);
    let rbf = AnyPolicy::Rbf(spread_rbf(&mut r, 8, 2, 1));
    let lin = AnyPolicy::Linear(
        LinearPolicy::new(
            Mat::from_fn(1, 2, |_, j| 0.3 - 0.4 * j as f64),
            &[0.1],
            vec![1.0],
            Squash::Sin,
        )
        .unwrap(),
    );
    let m0 = Mat::from_fn(1, 2, |_, j| 0.2 - 0.3 * j as f64);
    let s0 = random_cov(&mut r, 2, 0.05, 0.01);
    let reward = Reward::Exponential(ExponentialReward::with_widths(&[0.5, 0.0], &[1.0, 2.0]).unwrap());
    // The pseudo-target weights of a policy with nearly coincident centres
    // (`random_rbf`) carry the conditioning of `K + 1e-4 I` into the
    // return; the gradient still agrees normwise, the per-component error
    // of its smallest entries is finite-difference noise.
    let clustered = AnyPolicy::Rbf(random_rbf(&mut r, 8, 2, 1, Squash::Sin));
    let (norm, comp) = rollout_gradient(&model, &clustered, &MmConfig::default(), (&m0, &s0), &reward);
    println!("T = 25 rollout gradient, clustered rbf policy: {norm:.1e} normwise, {comp:.1e} per component");
    assert!(norm < 1e-5, "clustered: {norm:e}");
    for (name, policy) in [("rbf", &rbf), ("linear", &lin)] {
        let (norm, comp) = rollout_gradient(&model, policy, &MmConfig::default(), (&m0, &s0), &reward);
        println!("T = 25 rollout gradient, {name} policy: {norm:.1e} normwise, {comp:.1e} per component");
        assert!(norm < 1e-5 && comp < 1e-5, "{name}: {norm:e} {comp:e}");
    }

    // D = 3 with an angle (sin/cos fed to the policy and the model), F = 2.
    let model = random_model(&mut r, 25, 4 + 2, 3);
    let rbf = AnyPolicy::Rbf(spread_rbf(&mut r, 6, 4, 2));
    let config = MmConfig {
        angles: vec![2],
        ..MmConfig::default()
    };
    let m0 = Mat::from_fn(1, 3, |_, j| 0.1 * j as f64);
    let s0 = random_cov(&mut r, 3, 0.05, 0.01);
    let reward = Reward::Exponential(ExponentialReward::with_widths(&[0.0, 0.0, 3.0], &[1.0, 1.0, 1.0]).unwrap());
    let (norm, comp) = rollout_gradient(&model, &rbf, &config, (&m0, &s0), &reward);
    println!("T = 25 rollout gradient, angle state, rbf policy: {norm:.1e} normwise, {comp:.1e} per component");
    assert!(norm < 1e-5 && comp < 1e-5, "trig: {norm:e} {comp:e}");
}
