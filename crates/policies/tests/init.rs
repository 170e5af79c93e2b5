//! Seeded initialisation: reproducible, and drawn as documented.

use ad_core::Mat;
use policies::{
    LENGTHSCALE_MIN, LinearConfig, MlpConfig, Policy, PolicyConfig, RbfConfig, RbfPolicy, StateDistribution, policy_rng,
};

fn initial() -> StateDistribution {
    let cov = faer::mat![[0.5, 0.1, 0.0], [0.1, 0.2, 0.0], [0.0, 0.0, 0.0]];
    StateDistribution::new(vec![1.0, -2.0, 0.5], cov.as_ref()).unwrap()
}

fn configs() -> Vec<PolicyConfig> {
    vec![
        PolicyConfig::Rbf(RbfConfig::default()),
        PolicyConfig::Linear(LinearConfig::default()),
        PolicyConfig::Mlp(MlpConfig::default()),
    ]
}

#[test]
fn same_seed_same_policy_other_seed_other_policy() {
    for c in configs() {
        let a = c.build(&[1.0, 2.0], &initial(), 5).unwrap();
        let b = c.build(&[1.0, 2.0], &initial(), 5).unwrap();
        let other = c.build(&[1.0, 2.0], &initial(), 6).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.params(), other.params());
        assert_eq!(a.state_dim(), 3);
        assert_eq!(a.action_dim(), 2);
    }
}

#[test]
fn rbf_init_draws_centres_from_the_initial_state_distribution() {
    let config = RbfConfig {
        num_basis: 4000,
        ..RbfConfig::default()
    };
    let init = initial();
    let p = RbfPolicy::init(&config, &[1.0], &init, &mut policy_rng(1)).unwrap();
    let c = p.centres();
    let n = c.nrows() as f64;
    let mean: Vec<f64> = (0..3)
        .map(|k| (0..c.nrows()).map(|j| c[(j, k)]).sum::<f64>() / n)
        .collect();
    for k in 0..3 {
        assert!((mean[k] - init.mean()[k]).abs() < 0.05, "{mean:?}");
        for l in 0..3 {
            let cov = (0..c.nrows())
                .map(|j| (c[(j, k)] - mean[k]) * (c[(j, l)] - mean[l]))
                .sum::<f64>()
                / n;
            assert!((cov - init.cov()[(k, l)]).abs() < 0.04, "cov[{k}][{l}] = {cov}");
        }
    }
    // The zero-variance component is exactly the mean.
    assert!((0..c.nrows()).all(|j| c[(j, 2)] == 0.5));
    // Targets N(0, 0.1^2); lengthscales all 1.
    let t = p.targets();
    let var = (0..t.nrows()).map(|j| t[(j, 0)].powi(2)).sum::<f64>() / n;
    assert!((var.sqrt() - 0.1).abs() < 0.005, "{var}");
    let l = p.lengthscales();
    assert!((0..3).all(|k| (l[(0, k)] - 1.0).abs() < 1e-14));
    assert!(l[(0, 0)] > LENGTHSCALE_MIN);
}

#[test]
fn custom_centres_and_lengthscale_transform() {
    let centres = Mat::from_fn(3, 2, |i, j| (i + j) as f64);
    let config = RbfConfig {
        num_basis: 3,
        init_lengthscale: 0.25,
        ..RbfConfig::default()
    };
    let p = RbfPolicy::init_from_centres(&config, centres.clone(), &[2.0], &mut policy_rng(0)).unwrap();
    assert_eq!(p.centres(), centres.as_ref());
    for k in 0..2 {
        assert!((p.lengthscales()[(0, k)] - 0.25).abs() < 1e-15);
        let back = policies::lengthscale_from_param(p.lengthscale_params()[(0, k)]);
        assert_eq!(back, p.lengthscales()[(0, k)]);
        assert_eq!(p.inv_lengthscales_sq()[(0, k)], back.powi(-2));
    }
    assert!(policies::lengthscale_to_param(LENGTHSCALE_MIN).is_err());
    assert!(policies::lengthscale_to_param(1e6).unwrap().is_finite());
    let big = policies::lengthscale_to_param(100.0).unwrap();
    assert!((policies::lengthscale_from_param(big) - 100.0).abs() < 1e-12);
}

#[test]
fn pseudo_target_weights_solve_the_regularised_system() {
    let mut r = ad_core::testing::rng(4);
    let centres = ad_core::testing::random_matrix(&mut r, 6, 2);
    let targets = ad_core::testing::random_matrix(&mut r, 6, 2);
    let ls = faer::mat![[0.7, 1.3], [0.5, 0.9]];
    let p = RbfPolicy::new(
        centres.clone(),
        targets.clone(),
        ls.as_ref(),
        vec![1.0, 1.0],
        policies::RbfOptions {
            target_noise: policies::GPFLOW_TARGET_NOISE,
            ..Default::default()
        },
    )
    .unwrap();
    for a in 0..2 {
        // (K_a + sn2 I) beta_a = y_a.
        for i in 0..6 {
            let mut s = policies::GPFLOW_TARGET_NOISE * p.beta()[(i, a)];
            for j in 0..6 {
                let d2: f64 = (0..2)
                    .map(|k| ((centres[(i, k)] - centres[(j, k)]) / p.lengthscales()[(a, k)]).powi(2))
                    .sum();
                s += (-0.5 * d2).exp() * p.beta()[(j, a)];
            }
            assert!((s - targets[(i, a)]).abs() < 1e-9, "{s} vs {}", targets[(i, a)]);
        }
    }
}

#[test]
fn bad_initial_state_distributions_are_errors() {
    let not_psd = faer::mat![[1.0, 2.0], [2.0, 1.0]];
    assert!(StateDistribution::new(vec![0.0, 0.0], not_psd.as_ref()).is_err());
    let asym = faer::mat![[1.0, 0.5], [0.0, 1.0]];
    assert!(StateDistribution::new(vec![0.0, 0.0], asym.as_ref()).is_err());
    let wrong = faer::mat![[1.0]];
    assert!(StateDistribution::new(vec![0.0, 0.0], wrong.as_ref()).is_err());
    assert!(StateDistribution::diagonal(vec![f64::NAN], &[1.0]).is_err());
    assert!(StateDistribution::diagonal(vec![0.0], &[1.0, 2.0]).is_err());
    // A point mass is fine: every centre is the mean.
    let point = StateDistribution::diagonal(vec![0.3, 0.4], &[0.0, 0.0]).unwrap();
    let p = RbfPolicy::init(&RbfConfig::default(), &[1.0], &point, &mut policy_rng(2)).unwrap();
    let c = p.centres();
    assert!((0..c.nrows()).all(|j| c[(j, 0)] == 0.3 && c[(j, 1)] == 0.4));
}
