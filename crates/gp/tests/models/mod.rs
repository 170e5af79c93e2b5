//! Model behaviour: the cached posterior, set_data and append, transparent
//! standardisation, the posterior of a user-defined kernel.

use std::sync::Arc;

use ad_core::JitterPolicy;
use faer::Mat;
use gp::{
    ExactGp, GpConfig, Hyperparameters, Kernel, MultiOutputGp, Posterior, Predictive, StandardizeConfig, VarianceKind,
};

use crate::common::uniform;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

fn data(n: usize, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let x = uniform(n, 2, -2.0, 2.0, seed);
    let y = Mat::from_fn(n, 1, |i, _| (x[(i, 0)] * 1.5).sin() + 0.5 * x[(i, 1)]);
    (x, y)
}

#[test]
fn posterior_is_cached_until_something_changes() {
    let (x, y) = data(20, 1);
    let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    assert!(!gp.has_cached_posterior());
    let p1 = gp.posterior().unwrap();
    gp.predict(x.as_ref(), VarianceKind::Latent).unwrap();
    let p2 = gp.posterior().unwrap();
    assert!(Arc::ptr_eq(&p1, &p2), "a prediction must not refactorise");
    gp.set_hyperparameters(Hyperparameters::new(vec![1.0, 2.0], 1.0, 0.1))
        .unwrap();
    assert!(!gp.has_cached_posterior());
    let p3 = gp.posterior().unwrap();
    assert!(!Arc::ptr_eq(&p1, &p3));
    gp.fit().unwrap();
    assert!(!gp.has_cached_posterior());
}

#[test]
fn append_equals_a_model_built_on_all_the_data() {
    let (x, y) = data(30, 2);
    let h = Hyperparameters::new(vec![0.8, 1.6], 1.2, 0.02);
    let head = |m: &Mat<f64>, r: usize| m.as_ref().subrows(0, r).to_owned();
    let tail = |m: &Mat<f64>, r: usize| m.as_ref().subrows(r, m.nrows() - r).to_owned();
    let test = uniform(9, 2, -2.0, 2.0, 7);
    for cached in [false, true] {
        let mut gp = ExactGp::new(GpConfig::default(), head(&x, 22).as_ref(), head(&y, 22).as_ref()).unwrap();
        gp.set_hyperparameters(h.clone()).unwrap();
        if cached {
            gp.posterior().unwrap();
        }
        gp.append(tail(&x, 22).as_ref(), tail(&y, 22).as_ref()).unwrap();
        assert_eq!(gp.has_cached_posterior(), cached, "the block update keeps the cache");
        let mut full = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
        full.set_hyperparameters(h.clone()).unwrap();
        let (a, b) = (
            gp.predict(test.as_ref(), VarianceKind::Noisy).unwrap(),
            full.predict(test.as_ref(), VarianceKind::Noisy).unwrap(),
        );
        for j in 0..9 {
            assert!(close(a.mean[(j, 0)], b.mean[(j, 0)], 1e-10));
            assert!(close(a.variance[(j, 0)], b.variance[(j, 0)], 1e-10));
        }
        assert!(close(
            gp.log_marginal_likelihood().unwrap(),
            full.log_marginal_likelihood().unwrap(),
            1e-10
        ));
        let (pa, pb) = (gp.posterior().unwrap(), full.posterior().unwrap());
        for i in 0..30 {
            for j in 0..=i {
                assert!(close(pa.factor()[(i, j)], pb.factor()[(i, j)], 1e-10));
            }
        }
    }
}

#[test]
fn set_data_keeps_hyperparameters_in_data_units() {
    let (x, y) = data(25, 3);
    let config = GpConfig {
        standardize: StandardizeConfig {
            inputs: true,
            targets: true,
        },
        ..GpConfig::default()
    };
    let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    let h = Hyperparameters::new(vec![0.7, 1.9], 0.8, 0.03);
    gp.set_hyperparameters(h.clone()).unwrap();
    let (x2, y2) = data(17, 4);
    let y2 = Mat::from_fn(17, 1, |i, _| 10.0 * y2[(i, 0)]);
    gp.set_data(x2.as_ref(), y2.as_ref()).unwrap();
    assert_eq!(gp.len(), 17);
    let h2 = gp.hyperparameters();
    for k in 0..2 {
        assert!(close(h2.lengthscales[k], h.lengthscales[k], 1e-12));
    }
    assert!(close(h2.signal_variance, h.signal_variance, 1e-12));
    assert!(gp.set_data(x2.as_ref().subcols(0, 1), y2.as_ref()).is_err());
}

#[test]
fn standardisation_is_transparent() {
    // A standardised model equals an unstandardised one with the same
    // hyperparameters in data units and the targets' mean as prior mean.
    let x = uniform(25, 2, 10.0, 30.0, 5);
    let y = Mat::from_fn(25, 1, |i, _| 100.0 + 20.0 * (x[(i, 0)] / 4.0).sin() + x[(i, 1)]);
    let config = GpConfig {
        standardize: StandardizeConfig {
            inputs: true,
            targets: true,
        },
        ..GpConfig::default()
    };
    let mut st = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    st.fit().unwrap();
    let h = st.hyperparameters();
    let mu = st.standardization().target_mean;
    let yc = Mat::from_fn(25, 1, |i, _| y[(i, 0)] - mu);
    let mut plain = ExactGp::new(GpConfig::default(), x.as_ref(), yc.as_ref()).unwrap();
    plain.set_hyperparameters(h).unwrap();
    let test = uniform(6, 2, 10.0, 30.0, 6);
    let (a, b) = (
        st.predict(test.as_ref(), VarianceKind::Noisy).unwrap(),
        plain.predict(test.as_ref(), VarianceKind::Noisy).unwrap(),
    );
    for j in 0..6 {
        assert!(close(a.mean[(j, 0)], b.mean[(j, 0)] + mu, 1e-9));
        assert!(close(a.variance[(j, 0)], b.variance[(j, 0)], 1e-9));
    }
    // Trained to a small noise, Ky is ill-conditioned (~1e8): the two
    // computations agree to rounding times that.
    assert!(close(
        st.log_marginal_likelihood().unwrap(),
        plain.log_marginal_likelihood().unwrap(),
        1e-7
    ));
    let (ca, cb) = (
        st.predict_covariance(test.as_ref()).unwrap(),
        plain.predict_covariance(test.as_ref()).unwrap(),
    );
    for i in 0..6 {
        for j in 0..6 {
            assert!((ca[(i, j)] - cb[(i, j)]).abs() < 1e-9 * (1.0 + cb[(i, i)]));
        }
    }
}

/// A user-defined kernel: the rational quadratic with alpha = 1.
#[derive(Debug, Clone)]
struct RationalQuadratic;

impl Kernel for RationalQuadratic {
    fn name(&self) -> &'static str {
        "rq"
    }
    fn correlation(&self, t: f64) -> f64 {
        1.0 / (1.0 + 0.5 * t)
    }
    fn correlation_slope(&self, _t: f64, r: f64) -> f64 {
        -0.5 * r * r
    }
}

#[test]
fn posterior_of_a_user_kernel_and_its_likelihood_gradient() {
    let (x, y) = data(12, 8);
    let h = Hyperparameters::new(vec![0.9, 1.4], 1.1, 0.05);
    let post = Arc::new(Posterior::new(RationalQuadratic, x.clone(), y.clone(), h, &JitterPolicy::default()).unwrap());
    let (mean, var) = post.mean_and_variance(x.as_ref()).unwrap();
    for i in 0..12 {
        assert!((mean[i] - y[(i, 0)]).abs() < 0.2);
        assert!(var[i] >= 0.0 && var[i] < 1.1);
    }
    let mut tape = ad_core::Tape::new();
    let xv = tape.param(x.clone());
    let p = post.predict_on_tape(&mut tape, xv, false).unwrap();
    let s = tape.sum(p.variance).unwrap();
    tape.backward(s).unwrap();
    assert!(tape.grad(xv).is_some());
}

#[test]
fn multi_output_set_data_and_append() {
    let x = uniform(20, 2, -1.0, 1.0, 9);
    let y = Mat::from_fn(20, 2, |i, a| x[(i, a)].exp());
    let mut m = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    m.posteriors().unwrap();
    m.append(x.as_ref().subrows(0, 3), y.as_ref().subrows(0, 3)).unwrap();
    assert_eq!(m.len(), 23);
    assert!(
        m.append(x.as_ref().subrows(0, 3), y.as_ref().subrows(0, 3).subcols(0, 1))
            .is_err()
    );
    assert_eq!(m.len(), 23, "a failed append leaves the model unchanged");
    m.set_data(x.as_ref(), y.as_ref()).unwrap();
    assert_eq!(m.len(), 20);
    assert_eq!(m.predict_covariance(x.as_ref()).unwrap().len(), 2);
}
