//! Shared data and models.

use ad_core::testing::{random_matrix, rng};
use dkl::{DklConfig, DklGp};
use faer::Mat;

/// `n x e` inputs in `[-1, 1]` and a smooth noisy target (`n x 1`).
pub fn toy_data(n: usize, e: usize, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let mut r = rng(seed);
    let x = random_matrix(&mut r, n, e);
    let noise = random_matrix(&mut r, n, 1);
    let y = Mat::from_fn(n, 1, |i, _| {
        let s: f64 = (0..e).map(|k| (k as f64 + 1.0) * x[(i, k)]).sum();
        s.sin() + 0.3 * x[(i, 0)] * x[(i, 0)] + 0.01 * noise[(i, 0)]
    });
    (x, y)
}

/// A small network configuration (fast tests).
pub fn small_config() -> DklConfig {
    let mut c = DklConfig::default();
    c.network.hidden = vec![6, 5];
    c.training.epochs = 5;
    c
}

/// A small model with a few training epochs behind it (non-trivial running
/// statistics).
pub fn trained_small(n: usize, e: usize, seed: u64) -> DklGp {
    let (x, y) = toy_data(n, e, seed);
    let mut c = small_config();
    c.training.batch_size = 8;
    c.network.seed = seed;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    m.fit().unwrap();
    m
}

/// `max |a - b|` over two matrices of the same shape.
pub fn max_abs_diff(a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>) -> f64 {
    assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()));
    let mut m: f64 = 0.0;
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            m = m.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    m
}
