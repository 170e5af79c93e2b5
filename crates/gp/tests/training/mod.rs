//! Training sanity: a noisy sine (50 points, noise sd 0.1), restarts never worse, Adam,
//! fixed and MAP hyperparameters, parallel multi-output training, observers.

use std::sync::atomic::{AtomicUsize, Ordering};

use ad_core::optim::{AdamConfig, Control};
use faer::Mat;
use gp::{
    ExactGp, FixedHyperparameters, GpConfig, HyperPriors, InitialHyperparameters, MultiOutputGp, OptimizerConfig,
    Predictive, TrainingConfig, VarianceKind,
};

use rand::SeedableRng;

use crate::common::{noisy_sine, uniform};

const KINDS: [gp::KernelKind; 3] = [
    gp::KernelKind::SquaredExponential,
    gp::KernelKind::Matern32,
    gp::KernelKind::Matern52,
];

/// RMSE of the predictive mean against `sin` on 401 points of `[-3, 3]`.
fn grid_rmse(gp: &ExactGp) -> f64 {
    let g = Mat::from_fn(401, 1, |i, _| -3.0 + 6.0 * i as f64 / 400.0);
    let p = gp.predict(g.as_ref(), VarianceKind::Latent).unwrap();
    let se: f64 = (0..401).map(|i| (p.mean[(i, 0)] - g[(i, 0)].sin()).powi(2)).sum();
    (se / 401.0).sqrt()
}

#[test]
fn noisy_sine_learns_the_noise_and_the_function() {
    // n = 50, noise sd 0.1 (variance 0.01), several data seeds.
    for seed in 0..5 {
        let (x, y) = noisy_sine(50, 0.1, seed);
        let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
        let report = gp.fit().unwrap();
        let h = gp.hyperparameters();
        let rmse = grid_rmse(&gp);
        eprintln!(
            "noisy sine seed {seed}: noise variance {:.5}, lengthscale {:.3}, sf2 {:.3}, \
             grid RMSE {rmse:.4}, {} iterations, |grad| {:.1e}, {}",
            h.noise_variance, h.lengthscales[0], h.signal_variance, report.iterations, report.grad_norm, report.stop
        );
        assert!(
            (0.005..=0.02).contains(&h.noise_variance),
            "seed {seed}: noise variance {}",
            h.noise_variance
        );
        assert!(rmse < 0.15, "seed {seed}: RMSE {rmse}");
        // L-BFGS stops on a convergence test or in a line search at
        // rounding level; either way the gradient is flat there.
        assert!(
            report.grad_norm < 1e-4,
            "seed {seed}: {} ({})",
            report.grad_norm,
            report.stop
        );
        assert!((report.log_marginal_likelihood - gp.log_marginal_likelihood().unwrap()).abs() < 1e-8);
    }
}

#[test]
fn restarts_never_return_a_worse_objective() {
    for seed in 0..4 {
        // A bumpy 2-D function: several local optima of the likelihood.
        let x = uniform(40, 2, -3.0, 3.0, 100 + seed);
        let y = Mat::from_fn(40, 1, |i, _| {
            (3.0 * x[(i, 0)]).sin() + 0.3 * x[(i, 1)] + 0.05 * ((i * 7919) % 13) as f64 / 13.0
        });
        let fit = |restarts: usize| {
            let config = GpConfig {
                training: TrainingConfig {
                    restarts,
                    seed,
                    ..TrainingConfig::default()
                },
                ..GpConfig::default()
            };
            let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
            gp.fit().unwrap()
        };
        let none = fit(0);
        let some = fit(4);
        eprintln!(
            "restarts, seed {seed}: without {:.6}, with 4 {:.6} (best start {})",
            none.objective, some.objective, some.best_start
        );
        assert_eq!(some.starts.len(), 5);
        assert!(
            some.objective <= none.objective,
            "{} > {}",
            some.objective,
            none.objective
        );
        // Start 0 of the restarted run is the run without restarts.
        assert_eq!(some.starts[0].objective, Some(none.objective));
        // Same seed, same result.
        assert_eq!(fit(4).objective, some.objective);
    }
}

#[test]
fn adam_reaches_the_lbfgs_optimum_neighbourhood() {
    let (x, y) = noisy_sine(50, 0.1, 3);
    let mut lbfgs = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    let best = lbfgs.fit().unwrap().objective;
    let config = GpConfig {
        training: TrainingConfig {
            optimizer: OptimizerConfig::Adam(AdamConfig {
                learning_rate: 0.05,
                max_iters: 600,
                ..AdamConfig::default()
            }),
            ..TrainingConfig::default()
        },
        ..GpConfig::default()
    };
    let mut adam = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    let report = adam.fit().unwrap();
    assert!(report.objective < best + 0.05, "{} vs {best}", report.objective);
}

#[test]
fn fixed_noise_stays_fixed_and_map_moves_the_optimum() {
    let (x, y) = noisy_sine(30, 0.1, 9);
    let config = GpConfig {
        initial: InitialHyperparameters {
            noise_variance: Some(0.05),
            ..InitialHyperparameters::default()
        },
        fixed: FixedHyperparameters {
            noise_variance: true,
            ..FixedHyperparameters::default()
        },
        ..GpConfig::default()
    };
    let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    let before = gp.hyperparameters();
    gp.fit().unwrap();
    let after = gp.hyperparameters();
    assert_eq!(after.noise_variance, 0.05);
    assert_ne!(after.lengthscales, before.lengthscales);

    let mut ml = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    let r_ml = ml.fit().unwrap();
    let map_config = GpConfig {
        priors: Some(HyperPriors::default()),
        ..GpConfig::default()
    };
    let mut map = ExactGp::new(map_config, x.as_ref(), y.as_ref()).unwrap();
    let r_map = map.fit().unwrap();
    assert!(r_map.log_prior != 0.0);
    assert!((r_map.objective + r_map.log_marginal_likelihood + r_map.log_prior).abs() < 1e-9);
    // The MAP point has a lower likelihood than the ML point, but a better posterior.
    assert!(r_map.log_marginal_likelihood <= r_ml.log_marginal_likelihood + 1e-9);
}

#[test]
fn everything_fixed_is_one_evaluation() {
    let (x, y) = noisy_sine(10, 0.1, 1);
    let config = GpConfig {
        fixed: FixedHyperparameters {
            lengthscales: true,
            signal_variance: true,
            noise_variance: true,
        },
        ..GpConfig::default()
    };
    let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    let h = gp.hyperparameters();
    let r = gp.fit().unwrap();
    assert_eq!(r.evaluations, 1);
    assert_eq!(gp.hyperparameters(), h);
    assert!((r.log_marginal_likelihood - gp.log_marginal_likelihood().unwrap()).abs() < 1e-10);
}

#[test]
fn multi_output_parallel_training_equals_output_by_output_training() {
    let x = uniform(30, 3, -2.0, 2.0, 5);
    let y = Mat::from_fn(30, 3, |i, a| match a {
        0 => x[(i, 0)].sin(),
        1 => x[(i, 1)] * x[(i, 2)],
        _ => (x[(i, 0)] + x[(i, 2)]).cos(),
    });
    let config = GpConfig {
        training: TrainingConfig {
            restarts: 2,
            seed: 17,
            ..TrainingConfig::default()
        },
        ..GpConfig::default()
    };
    let mut multi = MultiOutputGp::new(config.clone(), x.as_ref(), y.as_ref()).unwrap();
    let reports = multi.fit().unwrap();
    assert_eq!(reports.len(), 3);
    let p = multi.predict(x.as_ref(), VarianceKind::Latent).unwrap();
    // The same result as a second parallel run (scheduling-independent).
    let mut again = MultiOutputGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    let reports2 = again.fit().unwrap();
    for a in 0..3 {
        assert_eq!(reports[a].objective, reports2[a].objective);
        assert_eq!(reports[a].output, a);
        let single = multi.output(a);
        let ps = single.predict(x.as_ref(), VarianceKind::Latent).unwrap();
        for i in 0..30 {
            assert_eq!(p.mean[(i, a)], ps.mean[(i, 0)]);
        }
    }
}

#[test]
fn observers_see_progress_and_can_stop() {
    let (x, y) = noisy_sine(20, 0.1, 2);
    let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    let mut seen = 0;
    let r = gp
        .fit_observed(|p| {
            seen += 1;
            assert!(p.objective.is_finite());
            if seen >= 3 { Control::Stop } else { Control::Continue }
        })
        .unwrap();
    assert_eq!(seen, 3);
    assert!(!r.converged);

    let x2 = uniform(20, 2, -1.0, 1.0, 3);
    let y2 = Mat::from_fn(20, 2, |i, a| x2[(i, a)].sin());
    let mut multi = MultiOutputGp::new(GpConfig::default(), x2.as_ref(), y2.as_ref()).unwrap();
    let count = AtomicUsize::new(0);
    multi
        .fit_observed(&|_| {
            count.fetch_add(1, Ordering::Relaxed);
            Control::Continue
        })
        .unwrap();
    assert!(count.load(Ordering::Relaxed) > 2);
}

#[test]
fn duplicated_training_points_do_not_break_training() {
    // Every input twice, each copy with its own noisy target.
    let (x, _) = noisy_sine(20, 0.1, 4);
    let xd = Mat::from_fn(40, 1, |i, _| x[(i % 20, 0)]);
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(44);
    let yd = Mat::from_fn(40, 1, |i, _| xd[(i, 0)].sin() + 0.1 * crate::common::normal(&mut rng));
    for kind in KINDS {
        let mut gp = ExactGp::new(GpConfig::with_kernel(kind), xd.as_ref(), yd.as_ref()).unwrap();
        let r = gp.fit().unwrap();
        assert!(r.objective.is_finite(), "{kind}");
        let rmse = grid_rmse(&gp);
        assert!(rmse < 0.15, "{kind}: RMSE {rmse}");
        let noise = gp.hyperparameters().noise_variance;
        assert!((0.004..0.025).contains(&noise), "{kind}: noise {noise}");
    }
    // Exact copies with identical targets: the likelihood grows without
    // bound as the noise and lengthscales shrink (each copy predicts its
    // twin exactly), so training may run to the lower bounds; it must still
    // end with a finite objective and usable predictions, not an error.
    let (x, y) = noisy_sine(20, 0.1, 5);
    let xd = Mat::from_fn(40, 1, |i, _| x[(i % 20, 0)]);
    let yd = Mat::from_fn(40, 1, |i, _| y[(i % 20, 0)]);
    for kind in KINDS {
        let mut gp = ExactGp::new(GpConfig::with_kernel(kind), xd.as_ref(), yd.as_ref()).unwrap();
        let r = gp.fit().unwrap();
        assert!(r.objective.is_finite(), "{kind}");
        let p = gp.predict(xd.as_ref(), VarianceKind::Noisy).unwrap();
        assert!((0..40).all(|i| p.mean[(i, 0)].is_finite() && p.variance[(i, 0)] >= 0.0));
    }
}
