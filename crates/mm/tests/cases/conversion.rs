//! The `gp` crate's trained models as `SeGpModel`s, and the deterministic
//! limit of moment matching: at `Sigma = 0` the predicted mean and
//! covariance are the GP's own `m(x)` and `diag v(x)` (latent), and
//! `SeGpModel::predict` agrees with `gp`'s prediction.

use ad_core::testing::rng;
use ad_core::{Mat, Tape};
use gp::{GpConfig, MultiOutputGp, Predictive, VarianceKind};
use mm::{MmError, SeGpModel, gp_moments};

use super::support::uniform;

fn data(seed: u64, n: usize) -> (Mat<f64>, Mat<f64>) {
    let mut r = rng(seed);
    let x = Mat::from_fn(n, 3, |_, _| uniform(&mut r, -2.0, 2.0));
    let y = Mat::from_fn(n, 2, |i, a| {
        (x[(i, a)] + 0.5 * x[(i, 2)]).sin() + 3.0 * a as f64 + 0.01 * uniform(&mut r, -1.0, 1.0)
    });
    (x, y)
}

fn check_against_gp(config: GpConfig, seed: u64) {
    let (x, y) = data(seed, 25);
    let mut model = MultiOutputGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    model.fit().unwrap();
    let se = SeGpModel::try_from(&model).unwrap();
    let test = faer::mat![[0.3, -0.4, 1.1], [-1.2, 0.7, 0.0]];
    let want = model.predict(test.as_ref(), VarianceKind::Latent).unwrap();
    for t in 0..test.nrows() {
        let xt: Vec<f64> = (0..3).map(|k| test[(t, k)]).collect();
        let (m, v) = se.predict(&xt).unwrap();
        let mut tape = Tape::new();
        let gp = se.on_tape(&mut tape);
        let mv = tape.constant(test.subrows(t, 1).to_owned());
        let sv = tape.constant(Mat::zeros(3, 3));
        let out = gp_moments(&mut tape, &gp, mv, sv).unwrap();
        let got_m = tape.value(out.mean).unwrap().to_owned();
        let got_s = tape.value(out.cov).unwrap().to_owned();
        for a in 0..2 {
            let (wm, wv) = (want.mean[(t, a)], want.variance[(t, a)]);
            assert!(
                (m[a] - wm).abs() <= 1e-8 * wm.abs().max(1.0),
                "mean {a}: {} vs {wm}",
                m[a]
            );
            // The latent variance sf2 - k Ky^-1 k cancels to a small number:
            // compare it on the scale of sf2.
            let sf2 = se.signal_variance()[a];
            assert!((v[a] - wv).abs() <= 1e-8 * sf2, "variance {a}: {} vs {wv}", v[a]);
            assert!((got_m[(0, a)] - m[a]).abs() <= 1e-10 * m[a].abs().max(1.0));
            // Moment matching reaches the same number through the variance
            // term <Ky^-1, Q> of PILCO (and GPflow): a sum whose terms are up
            // to |Ky^-1| sf2^2 in size and cancel to about sf2, so its
            // rounding error is bounded by a few eps sum_ij |Ky^-1_ij| sf2^2
            // (here Ky has condition number ~1e6, and that is ~1e-8).
            let kinv = se.ky_inv(a);
            let mass: f64 = (0..kinv.nrows())
                .flat_map(|i| (0..kinv.ncols()).map(move |j| (i, j)))
                .map(|(i, j)| kinv[(i, j)].abs())
                .sum();
            let bound = 4.0 * f64::EPSILON * mass * sf2 * sf2 + 1e-12 * sf2;
            assert!(
                (got_s[(a, a)] - v[a]).abs() <= bound,
                "{} vs {} (bound {bound:e})",
                got_s[(a, a)],
                v[a]
            );
        }
        // Independent outputs at a deterministic input: no covariance.
        let scale = (se.signal_variance()[0] * se.signal_variance()[1]).sqrt();
        assert!(got_s[(0, 1)].abs() <= 1e-9 * scale, "{}", got_s[(0, 1)]);
    }
}

#[test]
fn from_a_trained_gp_model() {
    check_against_gp(GpConfig::default(), 31);
}

#[test]
fn from_a_standardised_gp_model() {
    let mut config = GpConfig::default();
    config.standardize.inputs = true;
    config.standardize.targets = true;
    check_against_gp(config, 32);
}

#[test]
fn matern_models_are_refused() {
    let (x, y) = data(33, 10);
    let model = MultiOutputGp::new(GpConfig::with_kernel(gp::KernelKind::Matern52), x.as_ref(), y.as_ref()).unwrap();
    assert!(matches!(SeGpModel::try_from(&model), Err(MmError::Unsupported { .. })));
}
