//! Learning the mountain car (maths.md 8.1, thesis Table 4-7): train on one
//! random 80-step trial, then the one-step predictive MSE over 100 fresh
//! random episodes. The deep kernel must beat the plain SE-GP of `gp` (its
//! default configuration, the PILCO peers' setting) on the velocity
//! differences, the direction of Table 4-7.

use dkl::{DklConfig, MultiDkl};
use envs::{MountainCar, random_rollout, training_pairs};
use faer::Mat;
use gp::{GpConfig, MultiOutputGp, Predictive, StandardizeConfig, VarianceKind};

fn to_mat(m: &envs::Matrix) -> Mat<f64> {
    Mat::from_fn(m.rows, m.cols, |i, j| m.data[i * m.cols + j])
}

fn mse(p: &Mat<f64>, y: &Mat<f64>, a: usize) -> f64 {
    (0..y.nrows()).map(|i| (p[(i, a)] - y[(i, a)]).powi(2)).sum::<f64>() / y.nrows() as f64
}

#[test]
fn mountain_car_one_step_predictions_beat_the_plain_gp_on_velocity() {
    let mut env = MountainCar::new();
    let trial = random_rollout(&mut env, 80, 1).unwrap();
    let train = training_pairs(&[trial]).unwrap();
    let (x, y) = (to_mat(&train.inputs), to_mat(&train.targets));
    assert_eq!((x.nrows(), x.ncols(), y.ncols()), (80, 3, 2));
    let tests: Vec<_> = (0..100)
        .map(|k| random_rollout(&mut env, 80, 1000 + k).unwrap())
        .collect();
    let test = training_pairs(&tests).unwrap();
    let (xt, yt) = (to_mat(&test.inputs), to_mat(&test.targets));

    // The thesis setting: default network, Algorithm 5 with mini-batches of 64.
    let mut dkl = MultiDkl::new(DklConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    let reports = dkl.fit().unwrap();
    assert!(reports.iter().all(|r| r.steps == 2 * r.epochs.len()));
    let pd = dkl.predict(xt.as_ref(), VarianceKind::Latent).unwrap();

    let mut gp = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    gp.fit().unwrap();
    let pg = gp.predict(xt.as_ref(), VarianceKind::Latent).unwrap();

    // For the record: the plain GP with standardised data (not the baseline).
    let cs = GpConfig {
        standardize: StandardizeConfig {
            inputs: true,
            targets: true,
        },
        ..GpConfig::default()
    };
    let mut gps = MultiOutputGp::new(cs, x.as_ref(), y.as_ref()).unwrap();
    gps.fit().unwrap();
    let ps = gps.predict(xt.as_ref(), VarianceKind::Latent).unwrap();

    for (a, name) in [(0, "position"), (1, "velocity")] {
        println!(
            "mountain car one-step MSE, {name} difference ({} test points): DKL {:.3e}, SE-GP {:.3e} \
             (SE-GP with standardised data {:.3e})",
            xt.nrows(),
            mse(&pd.mean, &yt, a),
            mse(&pg.mean, &yt, a),
            mse(&ps.mean, &yt, a)
        );
    }
    let (dv, gv) = (mse(&pd.mean, &yt, 1), mse(&pg.mean, &yt, 1));
    assert!(dv < gv, "velocity: DKL MSE {dv:e} is not below the SE-GP's {gv:e}");
}
