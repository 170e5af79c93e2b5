//! The observation filter: its update is the Kalman update, it follows
//! noise-free observations exactly, and under observation noise its
//! estimate is closer to the state than the observation is.

use pilco::{BeliefFilter, DynamicsModel, Learner, PilcoError, RunConfig, run_filtered_policy_on, run_policy_on};
use proptest::prelude::*;
use proptest::test_runner::TestRunner;

use super::{model_after_a_random_trial, shipped};

/// The mountain-car PILCO config (an SE-GP model: quick to train) and the
/// learner and model after its random trial.
fn mountain_car() -> (RunConfig, Learner, DynamicsModel) {
    let config = shipped("mountain_car_pilco.toml");
    let (learner, model) = model_after_a_random_trial(&config);
    (config, learner, model)
}

/// `m + K (y - m)` and `P - K P` with `K = P (P + R)^-1`, by the explicit
/// 2 x 2 inverse (the reference the filter's Cholesky solve is checked
/// against).
fn kalman_2x2(m: [f64; 2], p: [[f64; 2]; 2], r: [f64; 2], y: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
    let s = [[p[0][0] + r[0], p[0][1]], [p[1][0], p[1][1] + r[1]]];
    let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
    let si = [[s[1][1] / det, -s[0][1] / det], [-s[1][0] / det, s[0][0] / det]];
    let k = |i: usize, j: usize| p[i][0] * si[0][j] + p[i][1] * si[1][j];
    let v = [y[0] - m[0], y[1] - m[1]];
    let mean = [
        m[0] + k(0, 0) * v[0] + k(0, 1) * v[1],
        m[1] + k(1, 0) * v[0] + k(1, 1) * v[1],
    ];
    let mut cov = [[0.0; 2]; 2];
    for (i, row) in cov.iter_mut().enumerate() {
        for (j, c) in row.iter_mut().enumerate() {
            *c = p[i][j] - (k(i, 0) * p[0][j] + k(i, 1) * p[1][j]);
        }
    }
    (mean, cov)
}

/// The update against the explicit 2 x 2 Kalman update, for random priors
/// (`P = A A^T + 0.01 I`), noise variances, means and observations (one
/// trained model for all cases).
#[test]
fn the_update_is_the_kalman_update() {
    let (_, learner, model) = mountain_car();
    let strategy = (
        prop::array::uniform4(-1.0f64..1.0),
        prop::array::uniform2(0.0f64..0.5),
        prop::array::uniform2(-1.0f64..1.0),
        prop::array::uniform2(-1.0f64..1.0),
    );
    let mut runner = TestRunner::new(ProptestConfig {
        cases: 64,
        ..ProptestConfig::default()
    });
    runner
        .run(&strategy, |(a, r, m, y)| {
            let p = [
                [a[0] * a[0] + a[1] * a[1] + 0.01, a[0] * a[2] + a[1] * a[3]],
                [a[0] * a[2] + a[1] * a[3], a[2] * a[2] + a[3] * a[3] + 0.01],
            ];
            let cov = vec![p[0].to_vec(), p[1].to_vec()];
            let mut f = BeliefFilter::new(&model, learner.features(), &m, &cov, &r).expect("filter");
            f.update(&y).expect("update");
            let (mean, post) = kalman_2x2(m, p, r, y);
            for i in 0..2 {
                prop_assert!(
                    (f.mean()[i] - mean[i]).abs() <= 1e-10 * (1.0 + mean[i].abs()),
                    "{:?} vs {mean:?}",
                    f.mean()
                );
                for j in 0..2 {
                    prop_assert!((f.cov()[(i, j)] - post[i][j]).abs() <= 1e-10 * (1.0 + p[i][j].abs()));
                }
            }
            // The posterior is a covariance and no wider than the prior.
            let c = f.cov();
            prop_assert_eq!(c[(0, 1)], c[(1, 0)]);
            prop_assert!(c[(0, 0)] >= 0.0 && c[(1, 1)] >= 0.0);
            prop_assert!(c[(0, 0)] * c[(1, 1)] - c[(0, 1)] * c[(0, 1)] >= -1e-12);
            let d = [
                [p[0][0] - c[(0, 0)], p[0][1] - c[(0, 1)]],
                [p[1][0] - c[(1, 0)], p[1][1] - c[(1, 1)]],
            ];
            prop_assert!(d[0][0] >= -1e-12 && d[1][1] >= -1e-12);
            prop_assert!(d[0][0] * d[1][1] - d[0][1] * d[1][0] >= -1e-10);
            Ok(())
        })
        .expect("the Kalman update");
}

#[test]
fn without_observation_noise_the_filter_follows_the_observations() {
    let (config, learner, model) = mountain_car();
    let p = &config.planning;
    let mut f =
        BeliefFilter::new(&model, learner.features(), &p.initial_mean, &p.initial_cov, &[0.0, 0.0]).expect("filter");
    let mut env = config.env.build().expect("env");
    let raw = run_policy_on(env.as_mut(), learner.policy(), learner.features(), 5, 30).expect("raw");
    let filtered = run_filtered_policy_on(env.as_mut(), learner.policy(), &mut f, 5, 30).expect("filtered");
    assert_eq!(raw.len(), filtered.len());
    for (a, b) in raw.actions.iter().zip(&filtered.actions) {
        assert!((a[0] - b[0]).abs() <= 1e-9, "{a:?} vs {b:?}");
    }
}

#[test]
fn under_observation_noise_the_filtered_state_is_closer_than_the_observation() {
    let (mut config, learner, model) = mountain_car();
    let half_width = 0.3;
    config.env.disturbances.observation_noise = half_width;
    config.env.disturbances.noise_seed = 11;
    let mut env = config.env.build().expect("env");
    let p = &config.planning;
    let r = pilco::uniform_noise_variance(half_width);
    let mut f =
        BeliefFilter::new(&model, learner.features(), &p.initial_mean, &p.initial_cov, &[r, r]).expect("filter");
    let trial = run_filtered_policy_on(env.as_mut(), learner.policy(), &mut f, 3, 30).expect("filtered");
    assert_eq!(trial.len(), 30);
    // Replay the filter along the recorded trial: its mean after each
    // update against the true state, beside the observation's error.
    f.reset();
    let (mut filter_sq, mut obs_sq) = ([0.0; 2], [0.0; 2]);
    for t in 0..trial.len() {
        if t > 0 {
            f.predict(&trial.actions[t - 1]).expect("predict");
        }
        f.update(&trial.observations[t]).expect("update");
        for k in 0..2 {
            let x = trial.states[t][k];
            filter_sq[k] += (f.mean()[k] - x).powi(2);
            obs_sq[k] += (trial.observations[t][k] - x).powi(2);
        }
    }
    for k in 0..2 {
        // The noise's sd is 0.17; the belief starts with a position sd of
        // 0.058 that each observation narrows only a little, so the
        // filter's error stays of that order (measured: 0.092 against
        // 0.936 for the position, squared errors summed over 31 states).
        assert!(
            filter_sq[k] < 0.2 * obs_sq[k],
            "coordinate {k}: filter {} vs observation {}",
            filter_sq[k],
            obs_sq[k]
        );
    }
}

#[test]
fn bad_filter_inputs_are_named() {
    let (config, learner, model) = mountain_car();
    let p = &config.planning;
    let features = learner.features();
    let message = |r: Result<BeliefFilter<'_>, PilcoError>| match r {
        Err(e) => e.to_string(),
        Ok(_) => panic!("accepted"),
    };
    let m = message(BeliefFilter::new(&model, features, &[0.0], &p.initial_cov, &[0.0, 0.0]));
    assert!(m.contains("initial mean has 1 entries"), "{m}");
    let m = message(BeliefFilter::new(
        &model,
        features,
        &p.initial_mean,
        &p.initial_cov,
        &[0.1, -1.0],
    ));
    assert!(m.contains("variance 1 is -1"), "{m}");
    let asym = vec![vec![1.0, 0.5], vec![0.0, 1.0]];
    let m = message(BeliefFilter::new(&model, features, &p.initial_mean, &asym, &[0.1, 0.1]));
    assert!(m.contains("not symmetric at (0, 1)"), "{m}");
    let mut f = BeliefFilter::new(&model, features, &p.initial_mean, &p.initial_cov, &[0.1, 0.1]).expect("filter");
    let e = f.update(&[f64::NAN, 0.0]).expect_err("NaN observation");
    assert!(e.to_string().contains("observation entry 0 is NaN"), "{e}");
    let e = f.update(&[0.0]).expect_err("short observation");
    assert!(e.to_string().contains("observation has 1 entries"), "{e}");
    let e = f.predict(&[f64::INFINITY]).expect_err("infinite action");
    assert!(e.to_string().contains("action entry 0 is inf"), "{e}");
}
