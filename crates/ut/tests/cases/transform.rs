//! Properties of the sigma points and the transform: weights, exactness for
//! linear and quadratic maps, a node count independent of the dimension,
//! and parameter errors.

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape};
use ut::{Scheme, SigmaPoints, StepConfig, UtError, UtParams, unscented_transform};

use super::support::{diff_norm, spd};

#[test]
fn weights_sum_to_one_and_match_the_formulas() {
    for (n, p) in [
        (1usize, UtParams::default()),
        (3, UtParams::new(1.0, 2.0, 0.0)),
        (4, UtParams::new(0.5, 2.0, 1.0)),
    ] {
        let w = p.weights(n, "test").unwrap();
        assert_eq!(w.count(), 2 * n + 1);
        let lambda = p.alpha * p.alpha * (n as f64 + p.kappa) - n as f64;
        assert!((w.spread() - (n as f64 + lambda)).abs() < 1e-14);
        assert!((w.mean().iter().sum::<f64>() - 1.0).abs() < 1e-14);
        assert!((w.cov()[0] - w.mean()[0] - (1.0 - p.alpha * p.alpha + p.beta)).abs() < 1e-14);
        assert!(
            w.mean()[1..]
                .iter()
                .all(|&x| (x - 1.0 / (2.0 * w.spread())).abs() < 1e-15)
        );
    }
    assert_eq!(UtParams::default().weights(2, "t").unwrap().mean()[0], 0.0);
}

#[test]
fn sigma_points_have_the_gaussians_moments() {
    let mut r = rng(1);
    let (mu, p) = (random_matrix(&mut r, 1, 4), spd(&mut r, 4, 0.5));
    let mut tape = Tape::new();
    let (m, s) = (tape.constant(mu.clone()), tape.constant(p.clone()));
    // The identity map: mean mu, covariance P, cross-covariance P.
    let out = unscented_transform(&mut tape, m, s, &UtParams::new(0.8, 2.0, 1.0), |_, x| Ok(x)).unwrap();
    assert!(diff_norm(tape.value(out.mean).unwrap(), mu.as_ref()) < 1e-13);
    // The covariance weights' extra centre term multiplies a zero deviation.
    assert!(diff_norm(tape.value(out.cov).unwrap(), p.as_ref()) < 1e-13);
    assert!(diff_norm(tape.value(out.cross_cov).unwrap(), p.as_ref()) < 1e-13);
}

#[test]
fn linear_maps_are_exact_and_quadratic_means_too() {
    let mut r = rng(2);
    let (mu, p, a) = (
        random_matrix(&mut r, 1, 3),
        spd(&mut r, 3, 0.5),
        random_matrix(&mut r, 3, 2),
    );
    let mut tape = Tape::new();
    let (m, s, av) = (
        tape.constant(mu.clone()),
        tape.constant(p.clone()),
        tape.constant(a.clone()),
    );
    let out = unscented_transform(&mut tape, m, s, &UtParams::default(), |t, x| Ok(t.matmul(x, av)?)).unwrap();
    let want_m = &mu * &a;
    let want_s = a.transpose() * &p * &a;
    let want_c = &p * &a;
    assert!(diff_norm(tape.value(out.mean).unwrap(), want_m.as_ref()) < 1e-13);
    assert!(diff_norm(tape.value(out.cov).unwrap(), want_s.as_ref()) < 1e-13);
    assert!(diff_norm(tape.value(out.cross_cov).unwrap(), want_c.as_ref()) < 1e-13);
    // E[x_i^2] = mu_i^2 + P_ii exactly.
    let out = unscented_transform(&mut tape, m, s, &UtParams::new(1.2, 0.0, 0.5), |t, x| Ok(t.square(x)?)).unwrap();
    let want = Mat::from_fn(1, 3, |_, i| mu[(0, i)] * mu[(0, i)] + p[(i, i)]);
    assert!(diff_norm(tape.value(out.mean).unwrap(), want.as_ref()) < 1e-13);
}

#[test]
fn one_transform_adds_a_fixed_number_of_nodes() {
    let mut counts = Vec::new();
    for n in [1usize, 5, 40] {
        let mut r = rng(n as u64);
        let mut tape = Tape::new();
        let m = tape.constant(random_matrix(&mut r, 1, n));
        let s = tape.constant(spd(&mut r, n, 0.5));
        let before = tape.len();
        unscented_transform(&mut tape, m, s, &UtParams::default(), |t, x| Ok(t.exp(x)?)).unwrap();
        counts.push(tape.len() - before);
    }
    assert!(counts.iter().all(|&c| c == counts[0]), "{counts:?}");
    assert_eq!(counts[0], 6); // cholesky, points, exp, mean, covariance, cross-covariance
}

#[test]
fn invalid_parameters_and_configs_are_errors() {
    let e = UtParams::new(1.0, 0.0, -2.0).weights(2, "policy").unwrap_err();
    assert!(
        matches!(
            e,
            UtError::InvalidParams {
                stage: "policy",
                dim: 2,
                ..
            }
        ),
        "{e}"
    );
    assert!(UtParams::new(0.0, 0.0, 0.0).validate("model").is_err());
    assert!(UtParams::new(f64::NAN, 0.0, 0.0).validate("model").is_err());
    let thesis_with_variance = StepConfig {
        scheme: Scheme::ThesisAlgorithm3,
        ..StepConfig::default()
    };
    assert!(thesis_with_variance.validate().is_err());
    StepConfig::thesis_algorithm3().validate().unwrap();
    // Shapes.
    let mut tape = Tape::new();
    let m = tape.constant(faer::mat![[0.0, 0.0]]);
    let s = tape.constant(faer::mat![[1.0]]);
    assert!(matches!(
        SigmaPoints::new(&mut tape, m, s, &UtParams::default(), "t"),
        Err(UtError::Shape { .. })
    ));
    let s = tape.constant(faer::mat![[1.0, 0.0], [0.0, 1.0]]);
    let e = unscented_transform(&mut tape, m, s, &UtParams::default(), |t, x| Ok(t.rows(x, 0, 2)?)).unwrap_err();
    assert!(matches!(e, UtError::Shape { .. }), "{e}");
}

#[test]
fn step_config_round_trips_and_rejects_unknown_fields() {
    let cfg = StepConfig {
        scheme: Scheme::SingleStage,
        policy_ut: UtParams::new(0.5, 2.0, 1.0),
        ..StepConfig::default()
    };
    let text = serde_json::to_string(&cfg).unwrap();
    assert_eq!(serde_json::from_str::<StepConfig>(&text).unwrap(), cfg);
    assert_eq!(serde_json::from_str::<StepConfig>("{}").unwrap(), StepConfig::default());
    let partial: StepConfig =
        serde_json::from_str(r#"{"scheme": "thesis_algorithm3", "model_variance": false}"#).unwrap();
    assert_eq!(partial, StepConfig::thesis_algorithm3());
    assert!(serde_json::from_str::<StepConfig>(r#"{"model_variance": true, "alpha": 1}"#).is_err());
    assert!(serde_json::from_str::<UtParams>(r#"{"alpha": 1, "gamma": 1}"#).is_err());
}
