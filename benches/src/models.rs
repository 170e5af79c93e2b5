//! The GP models of the `models` benchmark on one data set: an SE-ARD GP
//! (`gp`) and a deep-kernel GP (`dkl`) on the same `n` points with three
//! inputs, so their costs at one data size compare directly.

use dkl::{DklConfig, DklGp, DklTrainer};
use faer::Mat;
use gp::{ExactGp, GpConfig, Hyperparameters, MultiOutputGp};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Input columns of the data.
pub const INPUTS: usize = 3;

/// `n` inputs uniform in `[-2, 2]^3` and one smooth noisy target,
/// `sin(1.3 x_0) + 0.5 x_1 x_2 + U(-0.1, 0.1)`, from `seed`.
pub fn regression_data(n: usize, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let x = Mat::from_fn(n, INPUTS, |_, _| rng.random_range(-2.0..2.0f64));
    let y = Mat::from_fn(n, 1, |i, _| {
        (x[(i, 0)] * 1.3).sin() + 0.5 * x[(i, 1)] * x[(i, 2)] + 0.1 * rng.random_range(-1.0..1.0)
    });
    (x, y)
}

/// The SE-ARD hyperparameters every GP of the benchmark uses (moderate
/// lengthscales, signal variance 1.2, noise 0.05).
pub fn hyperparameters() -> Hyperparameters {
    Hyperparameters::new(vec![0.9, 1.4, 2.1], 1.2, 0.05)
}

/// An SE-ARD GP on [`regression_data`]`(n, n)` with [`hyperparameters`]
/// and its posterior computed.
///
/// # Panics
///
/// If the GP rejects the data (it does not).
pub fn se_gp(n: usize) -> ExactGp {
    let (x, y) = regression_data(n, n as u64);
    let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).expect("valid data");
    gp.set_hyperparameters(hyperparameters())
        .expect("valid hyperparameters");
    gp.posterior().expect("positive definite kernel matrix");
    gp
}

/// A GP of two outputs on `n` points (the first output
/// [`regression_data`]'s, the second `cos(x_0)`), posteriors computed: the
/// model one propagation step asks about.
///
/// # Panics
///
/// If the GP rejects the data (it does not).
pub fn two_output_gp(n: usize) -> MultiOutputGp {
    let (x, y1) = regression_data(n, 1);
    let y = Mat::from_fn(n, 2, |i, a| if a == 0 { y1[(i, 0)] } else { x[(i, 0)].cos() });
    let mut model = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).expect("valid data");
    for a in 0..2 {
        model
            .output_mut(a)
            .set_hyperparameters(hyperparameters())
            .expect("valid hyperparameters");
    }
    model.posteriors().expect("positive definite kernel matrices");
    model
}

/// A deep-kernel GP (the thesis network `3-32-64-16-3`, SE-ARD kernel) on
/// [`regression_data`]`(n, n)` and its trainer two steps into training
/// (warm buffers); full batch or mini-batches, the backward's inverse on
/// one thread or two.
///
/// # Panics
///
/// If the model rejects the data or a step fails (they do not).
pub fn dkl_model(n: usize, full_batch: bool, two_threads: bool) -> (DklGp, DklTrainer) {
    let (x, y) = regression_data(n, n as u64);
    let mut c = DklConfig::default();
    c.training.full_batch = full_batch;
    c.training.two_threads = two_threads;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).expect("valid data");
    let mut t = DklTrainer::new(&mut m).expect("trainer");
    let rows: Vec<usize> = (0..n).collect();
    for _ in 0..2 {
        t.step(&mut m, &rows).expect("training step");
    }
    (m, t)
}
