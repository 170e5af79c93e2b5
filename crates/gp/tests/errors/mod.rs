//! Bad input is a typed error that names the problem, never a panic.

use ad_core::{JitterPolicy, Tape};
use faer::Mat;
use gp::{
    ExactGp, FixedHyperparameters, GpConfig, GpError, Hyperparameters, InitialHyperparameters, Kernel, MultiOutputGp,
    Posterior, Predictive, VarianceKind,
};

fn ok_data() -> (Mat<f64>, Mat<f64>) {
    let x = Mat::from_fn(6, 2, |i, k| (i + k) as f64 * 0.3);
    let y = Mat::from_fn(6, 1, |i, _| (i as f64).sin());
    (x, y)
}

#[test]
fn non_finite_data_names_the_entry() {
    let (mut x, y) = ok_data();
    x[(4, 1)] = f64::NAN;
    let e = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap_err();
    assert!(
        matches!(
            e,
            GpError::NonFiniteData {
                what: "training inputs",
                row: 4,
                col: 1,
                ..
            }
        ),
        "{e}"
    );
    let (x, mut y) = ok_data();
    y[(2, 0)] = f64::INFINITY;
    let e = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap_err();
    assert!(e.to_string().contains("training targets"), "{e}");
    let gp = ExactGp::new(GpConfig::default(), ok_data().0.as_ref(), ok_data().1.as_ref()).unwrap();
    let t = faer::mat![[0.0, f64::NAN]];
    let e = gp.predict(t.as_ref(), VarianceKind::Latent).unwrap_err();
    assert!(e.to_string().contains("test inputs"), "{e}");
}

#[test]
fn empty_and_mismatched_shapes() {
    let (x, y) = ok_data();
    let e = ExactGp::new(GpConfig::default(), x.as_ref().subrows(0, 0), y.as_ref().subrows(0, 0)).unwrap_err();
    assert!(matches!(e, GpError::NoData { .. }), "{e}");
    let e = ExactGp::new(GpConfig::default(), x.as_ref().subcols(0, 0), y.as_ref()).unwrap_err();
    assert!(matches!(e, GpError::NoInputDimensions { .. }), "{e}");
    let e = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref().subrows(0, 5)).unwrap_err();
    assert!(
        matches!(
            e,
            GpError::DimensionMismatch {
                expected: 6,
                got: 5,
                ..
            }
        ),
        "{e}"
    );
    let gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    let e = gp
        .predict(Mat::<f64>::zeros(0, 2).as_ref(), VarianceKind::Latent)
        .unwrap_err();
    assert!(matches!(e, GpError::EmptyTestSet), "{e}");
    let e = gp
        .predict(Mat::<f64>::zeros(3, 3).as_ref(), VarianceKind::Latent)
        .unwrap_err();
    assert!(
        matches!(
            e,
            GpError::DimensionMismatch {
                expected: 2,
                got: 3,
                ..
            }
        ),
        "{e}"
    );
    let mut tape = Tape::new();
    let xv = tape.param(Mat::zeros(2, 5));
    assert!(gp.predict_on_tape(&mut tape, xv, VarianceKind::Latent).is_err());
    let e = MultiOutputGp::new(GpConfig::default(), x.as_ref(), Mat::<f64>::zeros(6, 0).as_ref()).unwrap_err();
    assert!(e.to_string().contains("at least one output"), "{e}");
}

#[test]
fn bad_hyperparameters_and_configs() {
    let (x, y) = ok_data();
    let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    let e = gp
        .set_hyperparameters(Hyperparameters::new(vec![1.0, 0.0], 1.0, 0.1))
        .unwrap_err();
    assert!(e.to_string().contains("lengthscales[1]"), "{e}");
    let e = gp
        .set_hyperparameters(Hyperparameters::new(vec![1.0], 1.0, 0.1))
        .unwrap_err();
    assert!(matches!(e, GpError::DimensionMismatch { .. }), "{e}");
    let e = gp
        .set_hyperparameters(Hyperparameters::new(vec![1.0, 1.0], 1.0, 1e-9))
        .unwrap_err();
    assert!(e.to_string().contains("lower bound"), "{e}");
    let config = GpConfig {
        initial: InitialHyperparameters {
            lengthscales: Some(vec![1.0, 2.0, 3.0]),
            ..Default::default()
        },
        ..GpConfig::default()
    };
    let e = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap_err();
    assert!(e.to_string().contains("initial.lengthscales"), "{e}");
    let mut config = GpConfig::default();
    config.training.restart_spread = -1.0;
    let e = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap_err();
    assert!(e.to_string().contains("restart_spread"), "{e}");
}

/// Two identical inputs, a noise below the rounding of 1 + noise and no
/// jitter: `Ky` is exactly singular.
fn singular_output_config() -> GpConfig {
    GpConfig {
        initial: InitialHyperparameters {
            lengthscales: Some(vec![1.0]),
            signal_variance: Some(1.0),
            noise_variance: Some(1e-20),
        },
        fixed: FixedHyperparameters {
            noise_variance: true,
            ..Default::default()
        },
        ..GpConfig::default()
    }
}

#[test]
fn failed_cholesky_names_the_output_and_the_largest_jitter() {
    let x = faer::mat![[0.0], [0.0], [1.0]];
    let y = faer::mat![[1.0, 0.5], [1.0, 0.5], [0.0, 0.2]];
    let mut m = MultiOutputGp::new(singular_output_config(), x.as_ref(), y.as_ref()).unwrap();
    // The default ladder rescues it (that is what it is for)...
    assert!(m.predict(x.as_ref(), VarianceKind::Latent).is_ok());
    assert!(m.output(0).posterior().unwrap().jitter() > 0.0);
    // ... without jitter, output 1 cannot be factorised.
    m.output_mut(1).set_jitter_policy(JitterPolicy::strict());
    let e = m.predict(x.as_ref(), VarianceKind::Latent).unwrap_err();
    match &e {
        GpError::NotPositiveDefinite { output, max_jitter, .. } => {
            assert_eq!(*output, 1);
            assert_eq!(*max_jitter, 0.0);
        }
        other => panic!("{other}"),
    }
    let msg = e.to_string();
    assert!(msg.contains("output dimension 1") && msg.contains("jitter"), "{msg}");
    let e = m.fit().unwrap_err();
    assert!(e.to_string().contains("output dimension 1"), "{e}");
}

/// Not a positive-definite kernel: `cos` of the distance.
#[derive(Debug, Clone)]
struct NotPd;

impl Kernel for NotPd {
    fn name(&self) -> &'static str {
        "not-pd"
    }
    fn correlation(&self, t: f64) -> f64 {
        (3.0 * t.sqrt()).cos() * 1.5 - 0.5
    }
    fn correlation_slope(&self, _t: f64, _r: f64) -> f64 {
        0.0
    }
}

#[test]
fn the_whole_jitter_ladder_is_tried_before_giving_up() {
    let x = Mat::from_fn(8, 1, |i, _| i as f64 * 0.5);
    let y = Mat::from_fn(8, 1, |i, _| i as f64);
    let h = Hyperparameters::new(vec![1.0], 2.0, 1e-3);
    let e = Posterior::new(NotPd, x, y, h, &JitterPolicy::default()).unwrap_err();
    match e {
        GpError::NotPositiveDefinite {
            output,
            size,
            max_jitter,
            ..
        } => {
            assert_eq!((output, size), (0, 8));
            // 1e-4 times the mean diagonal (2 + 1e-3).
            assert!((max_jitter - 1e-4 * 2.001).abs() < 1e-15, "{max_jitter}");
        }
        other => panic!("{other}"),
    }
}
