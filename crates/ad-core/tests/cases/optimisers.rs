//! L-BFGS on Rosenbrock (2 and 10 dimensions) and a random SPD quadratic of
//! dimension 50; Adam on the quadratic.

use ad_core::AdError;
use ad_core::optim::{Adam, AdamConfig, Lbfgs, LbfgsConfig, StopReason};
use ad_core::testing::{random_spd, rng};
use faer::linalg::solvers::Solve;

/// The extended Rosenbrock function `sum 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2`.
fn rosenbrock(x: &[f64], g: &mut [f64]) -> Result<f64, AdError> {
    g.fill(0.0);
    let mut f = 0.0;
    for i in 0..x.len() - 1 {
        let a = x[i + 1] - x[i] * x[i];
        let b = 1.0 - x[i];
        f += 100.0 * a * a + b * b;
        g[i] += -400.0 * a * x[i] - 2.0 * b;
        g[i + 1] += 200.0 * a;
    }
    Ok(f)
}

fn quadratic(n: usize) -> (faer::Mat<f64>, Vec<f64>) {
    let mut r = rng(50);
    let a = random_spd(&mut r, n, 0.5);
    let b: Vec<f64> = (0..n).map(|i| ((i * 7) % 11) as f64 / 11.0 - 0.5).collect();
    (a, b)
}

/// `1/2 x^T A x - b^T x`, minimum at `A^-1 b`.
fn quad_value(a: &faer::Mat<f64>, b: &[f64], x: &[f64], g: &mut [f64]) -> f64 {
    let n = b.len();
    let mut f = 0.0;
    for i in 0..n {
        let ax: f64 = (0..n).map(|j| a[(i, j)] * x[j]).sum();
        g[i] = ax - b[i];
        f += 0.5 * x[i] * ax - b[i] * x[i];
    }
    f
}

fn quad_minimum(a: &faer::Mat<f64>, b: &[f64]) -> (Vec<f64>, f64) {
    let n = b.len();
    let rhs = faer::Mat::from_fn(n, 1, |i, _| b[i]);
    let x = a.llt(faer::Side::Lower).expect("SPD").solve(&rhs);
    let xs: Vec<f64> = (0..n).map(|i| x[(i, 0)]).collect();
    let mut g = vec![0.0; n];
    let f = quad_value(a, b, &xs, &mut g);
    (xs, f)
}

#[test]
fn lbfgs_solves_rosenbrock() {
    for n in [2usize, 10] {
        let x0: Vec<f64> = (0..n).map(|i| if i % 2 == 0 { -1.2 } else { 1.0 }).collect();
        let config = LbfgsConfig {
            max_iters: 1000,
            grad_tolerance: 1e-12,
            cost_tolerance: 0.0,
            ..LbfgsConfig::default()
        };
        let report = Lbfgs::new(config).minimize(rosenbrock, &x0).unwrap();
        assert!(
            report.value < 1e-10,
            "n = {n}: f = {} after {} its ({})",
            report.value,
            report.iterations,
            report.stop
        );
        for xi in &report.x {
            assert!((xi - 1.0).abs() < 1e-5, "n = {n}: x = {:?}", report.x);
        }
    }
}

#[test]
fn lbfgs_solves_a_quadratic_in_under_100_iterations() {
    let (a, b) = quadratic(50);
    let (xs, fmin) = quad_minimum(&a, &b);
    let config = LbfgsConfig {
        max_iters: 100,
        grad_tolerance: 1e-10,
        ..LbfgsConfig::default()
    };
    let report = Lbfgs::new(config)
        .minimize(
            |x: &[f64], g: &mut [f64]| Ok::<_, AdError>(quad_value(&a, &b, x, g)),
            &vec![0.0; 50],
        )
        .unwrap();
    assert!(report.iterations < 100, "{} iterations", report.iterations);
    assert!(report.value - fmin < 1e-10, "gap {}", report.value - fmin);
    let err = report.x.iter().zip(&xs).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
    assert!(err < 1e-6, "max |x - x*| = {err}");
    assert!(report.converged());
}

#[test]
fn adam_solves_the_quadratic() {
    let (a, b) = quadratic(50);
    let (_, fmin) = quad_minimum(&a, &b);
    let config = AdamConfig {
        learning_rate: 0.05,
        max_iters: 20_000,
        ..AdamConfig::default()
    };
    let report = Adam::new(config)
        .with_schedule(|t| 0.9995f64.powi(t as i32).max(1e-3))
        .minimize(
            |x: &[f64], g: &mut [f64]| Ok::<_, AdError>(quad_value(&a, &b, x, g)),
            &vec![0.0; 50],
        )
        .unwrap();
    assert!(report.value - fmin < 1e-8, "gap {}", report.value - fmin);
}

#[test]
fn objective_errors_pass_through_and_bad_settings_are_named() {
    #[derive(Debug)]
    enum MyError {
        Ad(AdError),
        Mine,
    }
    impl From<AdError> for MyError {
        fn from(e: AdError) -> Self {
            MyError::Ad(e)
        }
    }
    let r =
        Lbfgs::new(LbfgsConfig::default()).minimize(|_: &[f64], _: &mut [f64]| Err::<f64, _>(MyError::Mine), &[1.0]);
    assert!(matches!(r, Err(MyError::Mine)));
    let r = Adam::new(AdamConfig {
        learning_rate: -1.0,
        ..AdamConfig::default()
    })
    .minimize(|_: &[f64], _: &mut [f64]| Ok::<_, MyError>(0.0), &[1.0]);
    match r {
        Err(MyError::Ad(AdError::InvalidSetting { name, .. })) => assert_eq!(name, "learning_rate"),
        other => panic!("unexpected {other:?}"),
    }
    let r = Lbfgs::new(LbfgsConfig::default()).minimize(|_: &[f64], _: &mut [f64]| Ok::<_, AdError>(f64::NAN), &[1.0]);
    assert!(matches!(r, Err(AdError::NonFiniteObjective { .. })));
}

#[test]
fn observers_can_stop_and_reports_say_why() {
    let (a, b) = quadratic(10);
    let mut seen = 0;
    let report = Adam::new(AdamConfig {
        max_iters: 100,
        ..AdamConfig::default()
    })
    .minimize_observed(
        |x: &[f64], g: &mut [f64]| Ok::<_, AdError>(quad_value(&a, &b, x, g)),
        &[0.0; 10],
        |p| {
            seen = p.iteration;
            if p.iteration == 5 {
                ad_core::optim::Control::Stop
            } else {
                ad_core::optim::Control::Continue
            }
        },
    )
    .unwrap();
    assert_eq!(seen, 5);
    assert_eq!(report.stop, StopReason::Interrupted);
}
