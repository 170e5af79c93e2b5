//! Shared helpers: the GPyTorch reference file, data generators.

use faer::Mat;
use gp::KernelKind;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Deserialize;

/// Path of the GPyTorch reference file.
pub const GPYTORCH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../testdata/gpytorch/gp_gpytorch.json");

/// One case of the GPyTorch reference.
#[derive(Debug, Deserialize)]
pub struct Case {
    pub kernel: String,
    pub n: usize,
    pub input_dim: usize,
    #[serde(rename = "X")]
    pub x: Vec<Vec<f64>>,
    pub y: Vec<f64>,
    pub lengthscales: Vec<f64>,
    pub signal_variance: f64,
    pub noise_variance: f64,
    pub log_marginal_likelihood: f64,
    pub grad_lengthscales: Vec<f64>,
    pub grad_signal_variance: f64,
    pub grad_noise_variance: f64,
    #[serde(rename = "X_test")]
    pub x_test: Vec<Vec<f64>>,
    pub pred_mean: Vec<f64>,
    pub pred_var_latent: Vec<f64>,
    pub pred_var_noisy: Vec<f64>,
    pub pred_cov_latent: Vec<Vec<f64>>,
}

impl Case {
    pub fn kind(&self) -> KernelKind {
        match self.kernel.as_str() {
            "se_ard" => KernelKind::SquaredExponential,
            "matern52" => KernelKind::Matern52,
            "matern32" => KernelKind::Matern32,
            k => panic!("unknown kernel {k}"),
        }
    }

    pub fn name(&self) -> String {
        format!("{} n={} d={}", self.kernel, self.n, self.input_dim)
    }
}

#[derive(Debug, Deserialize)]
struct File {
    cases: Vec<Case>,
}

/// Every case of the reference file.
pub fn gpytorch_cases() -> Vec<Case> {
    let text = std::fs::read_to_string(GPYTORCH).expect("reference file is readable");
    let f: File = serde_json::from_str(&text).expect("reference file parses");
    f.cases
}

/// Rows to a matrix.
pub fn mat(rows: &[Vec<f64>]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

/// A column vector.
pub fn column(v: &[f64]) -> Mat<f64> {
    Mat::from_fn(v.len(), 1, |i, _| v[i])
}

/// `|a - b| / |b|` (b nonzero in the reference data).
pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(f64::MIN_POSITIVE)
}

/// The 1-D noisy sine of the training checks: `n` inputs uniform in
/// `[-3, 3]`, targets `sin(x) + N(0, sd^2)`.
pub fn noisy_sine(n: usize, sd: f64, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let x = Mat::from_fn(n, 1, |_, _| rng.random_range(-3.0..3.0f64));
    let y = Mat::from_fn(n, 1, |i, _| x[(i, 0)].sin() + sd * normal(&mut rng));
    (x, y)
}

/// A standard normal draw (Box-Muller).
pub fn normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Uniform random `r x c` matrix in `[lo, hi)`.
pub fn uniform(r: usize, c: usize, lo: f64, hi: f64, seed: u64) -> Mat<f64> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    Mat::from_fn(r, c, |_, _| rng.random_range(lo..hi))
}
