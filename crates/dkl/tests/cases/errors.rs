//! Bad input is a typed error that says what is wrong, never a panic or NaN.

use ad_core::Tape;
use dkl::{DeepKernel, DklConfig, DklError, DklGp, DklTrainer, Mlp, MultiDkl, NetworkConfig};
use faer::{Mat, mat};
use gp::{Hyperparameters, KernelKind, Predictive, VarianceKind};

use super::common::{small_config, toy_data};

#[test]
fn a_training_batch_of_one_sample_is_an_error() {
    let (x, y) = toy_data(10, 2, 1);
    let mut c = small_config();
    c.training.batch_size = 1;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let e = m.fit().unwrap_err();
    assert!(matches!(e, DklError::BatchTooSmall { size: 1 }), "{e}");
    assert!(e.to_string().contains("at least two"));
    // One training point at all.
    let mut one = DklGp::new(small_config(), x.subrows(0, 1), y.subrows(0, 1)).unwrap();
    assert!(matches!(one.fit(), Err(DklError::BatchTooSmall { size: 1 })));
    // A hand-driven step on one row.
    let mut m = DklGp::new(small_config(), x.as_ref(), y.as_ref()).unwrap();
    let mut t = DklTrainer::new(&mut m).unwrap();
    assert!(matches!(t.step(&mut m, &[3]), Err(DklError::BatchTooSmall { size: 1 })));
    let e = t.step(&mut m, &[3, 10]).unwrap_err();
    assert!(e.to_string().contains("row index"), "{e}");
    // Without batch norm, one sample per batch is fine.
    let mut c = small_config();
    c.network.batch_norm = false;
    c.training.batch_size = 1;
    c.training.epochs = 1;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let r = m.fit().unwrap();
    assert_eq!(r.steps, 10);
    // A trailing single sample is merged into the previous batch.
    let mut c = small_config();
    c.training.batch_size = 3;
    c.training.epochs = 1;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    assert_eq!(m.fit().unwrap().steps, 3);
}

#[test]
fn an_architecture_that_does_not_fit_the_kernel_is_an_error_at_construction() {
    let (x, y) = toy_data(10, 3, 2);
    let mut c = small_config();
    c.network.output_dim = Some(4);
    c.initial.lengthscales = Some(vec![1.0, 1.0, 1.0]);
    let e = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap_err();
    match &e {
        DklError::ArchitectureMismatch {
            network_output,
            kernel_input,
            ..
        } => assert_eq!((*network_output, *kernel_input), (4, 3)),
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("outputs 4 features"), "{e}");
    // A deep kernel declared with another input dimension.
    let net = Mlp::new(3, &NetworkConfig::default()).unwrap();
    assert!(matches!(
        DeepKernel::with_input_dim(KernelKind::SquaredExponential, net.clone(), 5),
        Err(DklError::ArchitectureMismatch { .. })
    ));
    // Hyperparameters with the wrong number of lengthscales.
    let mut m = DklGp::new(small_config(), x.as_ref(), y.as_ref()).unwrap();
    let e = m
        .set_hyperparameters(Hyperparameters::new(vec![1.0; 2], 1.0, 0.1))
        .unwrap_err();
    assert!(matches!(e, DklError::ArchitectureMismatch { .. }), "{e}");
    // A network with another input width than the data.
    let other = Mlp::new(2, &NetworkConfig::default()).unwrap();
    assert!(m.set_network(other).is_err());
    // Output width different from E works when the kernel agrees.
    let mut c = small_config();
    c.network.output_dim = Some(2);
    let m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    assert_eq!(m.feature_dim(), 2);
    assert_eq!(m.hyperparameters().lengthscales.len(), 2);
}

#[test]
fn bad_data_and_test_inputs() {
    let (x, y) = toy_data(10, 2, 3);
    let e = DklGp::new(small_config(), x.subrows(0, 0), y.subrows(0, 0)).unwrap_err();
    assert!(matches!(e, DklError::NoData { .. }), "{e}");
    let e = DklGp::new(small_config(), x.as_ref(), y.subrows(0, 9)).unwrap_err();
    assert!(e.to_string().contains("expected 10, got 9"), "{e}");
    let mut bad = x.clone();
    bad[(4, 1)] = f64::NAN;
    let e = DklGp::new(small_config(), bad.as_ref(), y.as_ref()).unwrap_err();
    assert!(e.to_string().contains("row 4, column 1"), "{e}");
    let m = DklGp::new(small_config(), x.as_ref(), y.as_ref()).unwrap();
    assert!(matches!(
        m.predict(Mat::<f64>::zeros(0, 2).as_ref(), VarianceKind::Latent),
        Err(DklError::EmptyTestSet)
    ));
    let e = m
        .predict(mat![[1.0, 2.0, 3.0]].as_ref(), VarianceKind::Latent)
        .unwrap_err();
    assert!(e.to_string().contains("expected 2, got 3"), "{e}");
    let e = m
        .predict(mat![[f64::INFINITY, 0.0]].as_ref(), VarianceKind::Latent)
        .unwrap_err();
    assert!(e.to_string().contains("test inputs"), "{e}");
    let mut tape = Tape::new();
    let xv = tape.param(mat![[1.0, 2.0, 3.0]]);
    assert!(m.predict_on_tape(&mut tape, xv, VarianceKind::Latent).is_err());
    // Multi-output: targets with no columns; wrong target width on set_data.
    assert!(MultiDkl::new(small_config(), x.as_ref(), Mat::<f64>::zeros(10, 0).as_ref()).is_err());
    let y2 = Mat::from_fn(10, 2, |i, a| y[(i, 0)] + a as f64);
    let mut mm = MultiDkl::new(small_config(), x.as_ref(), y2.as_ref()).unwrap();
    assert!(mm.set_data(x.as_ref(), y.as_ref()).is_err());
    // An invalid configuration is refused before anything is built.
    let mut c = DklConfig::default();
    c.training.beta1 = 1.0;
    assert!(matches!(
        DklGp::new(c, x.as_ref(), y.as_ref()),
        Err(DklError::InvalidConfig {
            field: "training.beta1",
            ..
        })
    ));
    // Non-finite network parameters.
    let mut net = Mlp::new(2, &NetworkConfig::default()).unwrap();
    let mut p = net.parameters();
    p[3] = f64::NAN;
    assert!(net.set_parameters(&p).is_err());
    assert!(net.set_parameters(&p[1..]).is_err());
}

#[test]
fn a_learning_rate_that_diverges_is_reported() {
    let (x, y) = toy_data(20, 2, 4);
    let mut c = small_config();
    c.training.learning_rate = Some(1e200);
    c.training.epochs = 3;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    match m.fit() {
        Err(e) => {
            let s = e.to_string();
            assert!(!s.is_empty());
        }
        Ok(r) => panic!("training with learning rate 1e200 should fail, got {r:?}"),
    }
}
