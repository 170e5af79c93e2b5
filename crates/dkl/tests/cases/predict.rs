//! Predictions through `gp::Predictive`, on and off the tape, for the
//! single- and multi-output models alike.

use ad_core::Tape;
use dkl::{DklGp, MultiDkl};
use faer::Mat;
use gp::{Predictive, VarianceKind};

use super::common::{max_abs_diff, small_config, toy_data, trained_small};

/// Generic over the trait, as propagation code is.
fn on_and_off_agree<M: Predictive>(model: &M, x: &Mat<f64>) -> (f64, f64)
where
    M::Error: std::fmt::Debug,
{
    let off = model.predict(x.as_ref(), VarianceKind::Noisy).unwrap();
    let mut tape = Tape::new();
    let xv = tape.param(x.clone());
    let on = model.predict_on_tape(&mut tape, xv, VarianceKind::Noisy).unwrap();
    assert_eq!(tape.shape(on.mean).unwrap(), (x.nrows(), model.output_dim()));
    (
        max_abs_diff(tape.value(on.mean).unwrap(), off.mean.as_ref()),
        max_abs_diff(tape.value(on.variance).unwrap(), off.variance.as_ref()),
    )
}

#[test]
fn tape_and_plain_predictions_agree() {
    let m = trained_small(30, 3, 2);
    let (xt, _) = toy_data(11, 3, 50);
    let (dm, dv) = on_and_off_agree(&m, &xt);
    assert!(dm < 1e-12 && dv < 1e-12, "{dm:e} {dv:e}");
    let (x, y1) = toy_data(30, 3, 3);
    let y = Mat::from_fn(30, 3, |i, a| y1[(i, 0)] * (a as f64 + 1.0));
    for shared in [false, true] {
        let mut c = small_config();
        c.shared_network = shared;
        c.training.batch_size = 10;
        let mut mm = MultiDkl::new(c, x.as_ref(), y.as_ref()).unwrap();
        mm.fit().unwrap();
        let (dm, dv) = on_and_off_agree(&mm, &xt);
        assert!(dm < 1e-12 && dv < 1e-12, "shared {shared}: {dm:e} {dv:e}");
        assert_eq!(mm.networks().len(), if shared { 1 } else { 3 });
    }
}

#[test]
fn variances_and_covariance_are_consistent() {
    let m = trained_small(30, 2, 4);
    let (xt, _) = toy_data(6, 2, 40);
    let latent = m.predict(xt.as_ref(), VarianceKind::Latent).unwrap();
    let noisy = m.predict(xt.as_ref(), VarianceKind::Noisy).unwrap();
    let sn2 = m.hyperparameters().noise_variance;
    let cov = m.predict_covariance(xt.as_ref()).unwrap();
    for j in 0..6 {
        assert!(latent.variance[(j, 0)] >= 0.0);
        assert!((noisy.variance[(j, 0)] - latent.variance[(j, 0)] - sn2).abs() < 1e-12);
        assert!((cov[(j, j)] - latent.variance[(j, 0)]).abs() < 1e-10);
    }
    // Predictions are in data units: shifting the targets shifts the means
    // (untrained models with the same network: training would amplify the
    // rounding the shift brings into the standardised targets).
    let (x, y) = toy_data(30, 2, 4);
    let y_shift = Mat::from_fn(30, 1, |i, _| y[(i, 0)] + 100.0);
    let mut c = small_config();
    c.training.batch_size = 8;
    c.network.seed = 4;
    let a = DklGp::new(c.clone(), x.as_ref(), y.as_ref()).unwrap();
    let b = DklGp::new(c, x.as_ref(), y_shift.as_ref()).unwrap();
    let (pa, pb) = (
        a.predict(xt.as_ref(), VarianceKind::Latent).unwrap(),
        b.predict(xt.as_ref(), VarianceKind::Latent).unwrap(),
    );
    for j in 0..6 {
        assert!((pb.mean[(j, 0)] - pa.mean[(j, 0)] - 100.0).abs() < 1e-10);
        let (va, vb) = (pa.variance[(j, 0)], pb.variance[(j, 0)]);
        assert!((vb - va).abs() < 1e-10 * va.max(1.0), "{va} vs {vb}");
    }
}
