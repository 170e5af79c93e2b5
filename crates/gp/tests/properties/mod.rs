//! Property tests of the posterior: variances between 0 and the prior
//! variance, interpolation with tiny noise, invariance to the order of the
//! training rows.

use faer::Mat;
use gp::{ExactGp, GpConfig, Hyperparameters, KernelKind, LowerBounds, Predictive, VarianceKind};
use proptest::prelude::*;

/// A kernel kind.
fn kind() -> impl Strategy<Value = KernelKind> {
    prop_oneof![
        Just(KernelKind::SquaredExponential),
        Just(KernelKind::Matern32),
        Just(KernelKind::Matern52),
    ]
}

/// A data set: `n x d` inputs in `[-2, 2]`, targets in `[-3, 3]`, and `m`
/// test points.
fn data() -> impl Strategy<Value = (Mat<f64>, Mat<f64>, Mat<f64>)> {
    (1usize..14, 1usize..4, 1usize..6).prop_flat_map(|(n, d, m)| {
        (
            prop::collection::vec(-2.0..2.0f64, n * d),
            prop::collection::vec(-3.0..3.0f64, n),
            prop::collection::vec(-3.0..3.0f64, m * d),
        )
            .prop_map(move |(x, y, t)| {
                (
                    Mat::from_fn(n, d, |i, k| x[i * d + k]),
                    Mat::from_fn(n, 1, |i, _| y[i]),
                    Mat::from_fn(m, d, |i, k| t[i * d + k]),
                )
            })
    })
}

fn hypers(d: usize) -> impl Strategy<Value = Hyperparameters> {
    (prop::collection::vec(0.2..3.0f64, d), 0.1..5.0f64, 1e-4..1.0f64)
        .prop_map(|(l, s, n)| Hyperparameters::new(l, s, n))
}

fn model(kind: KernelKind, x: &Mat<f64>, y: &Mat<f64>, h: Hyperparameters) -> ExactGp {
    let config = GpConfig {
        kernel: kind,
        lower_bounds: LowerBounds {
            noise_variance: 0.0,
            ..LowerBounds::default()
        },
        ..GpConfig::default()
    };
    let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    gp.set_hyperparameters(h).unwrap();
    gp
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn variance_is_between_zero_and_the_prior_variance(
        kind in kind(),
        ((x, y, t), h) in data().prop_flat_map(|xyt| {
            let d = xyt.0.ncols();
            (Just(xyt), hypers(d))
        }),
    ) {
        let (sf2, sn2) = (h.signal_variance, h.noise_variance);
        let gp = model(kind, &x, &y, h);
        // Test points and the training points themselves.
        for pts in [&t, &x] {
            let latent = gp.predict(pts.as_ref(), VarianceKind::Latent).unwrap();
            let noisy = gp.predict(pts.as_ref(), VarianceKind::Noisy).unwrap();
            for j in 0..pts.nrows() {
                let v = latent.variance[(j, 0)];
                prop_assert!(v >= 0.0, "latent variance {v}");
                prop_assert!(v <= sf2 * (1.0 + 1e-12), "latent variance {v} above sf2 {sf2}");
                let vn = noisy.variance[(j, 0)];
                prop_assert!((vn - v - sn2).abs() <= 1e-12 * (sf2 + sn2));
            }
            let cov = gp.predict_covariance(pts.as_ref()).unwrap();
            for j in 0..pts.nrows() {
                prop_assert!(cov[(j, j)] <= sf2 * (1.0 + 1e-12));
                prop_assert!(cov[(j, j)] >= -1e-10 * sf2);
            }
        }
    }

    #[test]
    fn tiny_noise_interpolates_the_training_targets(
        kind in kind(),
        n in 2usize..10,
        gaps in prop::collection::vec(0.4..1.0f64, 10),
        ys in prop::collection::vec(-2.0..2.0f64, 10),
        l in 0.3..0.8f64,
    ) {
        // Distinct 1-D inputs at least 0.4 apart.
        let mut pos = 0.0;
        let x = Mat::from_fn(n, 1, |i, _| { if i > 0 { pos += gaps[i]; } pos });
        let y = Mat::from_fn(n, 1, |i, _| ys[i]);
        let gp = model(kind, &x, &y, Hyperparameters::new(vec![l], 1.0, 1e-10));
        let p = gp.predict(x.as_ref(), VarianceKind::Latent).unwrap();
        for i in 0..n {
            prop_assert!((p.mean[(i, 0)] - y[(i, 0)]).abs() < 1e-6,
                "{kind}: mean {} at target {}", p.mean[(i, 0)], y[(i, 0)]);
            prop_assert!(p.variance[(i, 0)] < 1e-6);
        }
    }

    #[test]
    fn predictions_do_not_depend_on_the_order_of_the_training_rows(
        kind in kind(),
        (x, y, t) in data(),
        perm_seed in any::<u64>(),
    ) {
        let n = x.nrows();
        let mut perm: Vec<usize> = (0..n).collect();
        // Fisher-Yates with a small LCG from the seed.
        let mut s = perm_seed | 1;
        for i in (1..n).rev() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (s >> 33) as usize % (i + 1));
        }
        let xp = Mat::from_fn(n, x.ncols(), |i, k| x[(perm[i], k)]);
        let yp = Mat::from_fn(n, 1, |i, _| y[(perm[i], 0)]);
        let h = Hyperparameters::new(vec![0.9; x.ncols()], 1.3, 0.05);
        let a = model(kind, &x, &y, h.clone());
        let b = model(kind, &xp, &yp, h);
        let (pa, pb) = (
            a.predict(t.as_ref(), VarianceKind::Noisy).unwrap(),
            b.predict(t.as_ref(), VarianceKind::Noisy).unwrap(),
        );
        for j in 0..t.nrows() {
            prop_assert!((pa.mean[(j, 0)] - pb.mean[(j, 0)]).abs() <= 1e-9 * (1.0 + pa.mean[(j, 0)].abs()));
            prop_assert!((pa.variance[(j, 0)] - pb.variance[(j, 0)]).abs() <= 1e-9);
        }
        let (la, lb) = (a.log_marginal_likelihood().unwrap(), b.log_marginal_likelihood().unwrap());
        prop_assert!((la - lb).abs() <= 1e-9 * la.abs().max(1.0));
    }
}
