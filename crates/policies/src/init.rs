//! Seeded initialisation: the initial-state distribution the RBF centres are
//! drawn from, and the few random draws the constructors need.
//!
//! Every draw comes from a `rand_xoshiro::Xoshiro256PlusPlus` (portable: its
//! stream does not change between versions) seeded by the caller, so a seed
//! fixes the initial policy on every platform.

use faer::{Mat, MatRef};
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::error::{PolicyError, Result};

/// The generator a config build uses for `seed`.
pub fn policy_rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// A standard normal draw by the Box-Muller transform (the cosine half of
/// the pair; the other half is discarded, so each call uses two uniforms).
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    // 1 - u lies in (0, 1], so the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A Gaussian `N(m0, S0)` over the policy's input, e.g. the initial-state
/// distribution PILCO draws its RBF centres from.
///
/// `S0` may be singular (a state component known exactly): it is factorised
/// as `S0 = L L^T` by a semi-definite Cholesky that zeroes a column whose
/// pivot is below `1e-12 * max(diag S0)`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateDistribution {
    mean: Vec<f64>,
    cov: Mat<f64>,
    chol: Mat<f64>,
}

impl StateDistribution {
    /// `N(mean, cov)`; an error unless `cov` is a finite, symmetric, positive
    /// semi-definite `D x D` matrix with `D = mean.len()`.
    pub fn new(mean: Vec<f64>, cov: MatRef<'_, f64>) -> Result<Self> {
        let d = mean.len();
        if d == 0 {
            return Err(PolicyError::InitialState {
                reason: "the mean is empty".into(),
            });
        }
        if (cov.nrows(), cov.ncols()) != (d, d) {
            return Err(PolicyError::InitialState {
                reason: format!(
                    "covariance is {} x {}, the mean has {} components",
                    cov.nrows(),
                    cov.ncols(),
                    d
                ),
            });
        }
        if let Some(i) = mean.iter().position(|v| !v.is_finite()) {
            return Err(PolicyError::InitialState {
                reason: format!("mean[{i}] is {}", mean[i]),
            });
        }
        let mut scale = 0.0f64;
        for i in 0..d {
            for j in 0..d {
                let v = cov[(i, j)];
                if !v.is_finite() {
                    return Err(PolicyError::InitialState {
                        reason: format!("covariance[{i}][{j}] is {v}"),
                    });
                }
                scale = scale.max(v.abs());
            }
        }
        for i in 0..d {
            for j in 0..i {
                if (cov[(i, j)] - cov[(j, i)]).abs() > 1e-12 * scale {
                    return Err(PolicyError::InitialState {
                        reason: format!(
                            "covariance is not symmetric: [{i}][{j}] = {} but [{j}][{i}] = {}",
                            cov[(i, j)],
                            cov[(j, i)]
                        ),
                    });
                }
            }
        }
        let chol = psd_cholesky(cov)?;
        Ok(Self {
            mean,
            cov: cov.to_owned(),
            chol,
        })
    }

    /// `N(mean, diag(variances))`.
    pub fn diagonal(mean: Vec<f64>, variances: &[f64]) -> Result<Self> {
        if variances.len() != mean.len() {
            return Err(PolicyError::InitialState {
                reason: format!("{} variances for a mean of {} components", variances.len(), mean.len()),
            });
        }
        let cov = Mat::from_fn(mean.len(), mean.len(), |i, j| if i == j { variances[i] } else { 0.0 });
        Self::new(mean, cov.as_ref())
    }

    /// Dimension `D`.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The mean `m0`.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The covariance `S0`.
    pub fn cov(&self) -> MatRef<'_, f64> {
        self.cov.as_ref()
    }

    /// One draw `m0 + L z` with `z` standard normal (drawn in order
    /// `z_0 .. z_{D-1}`), written into `out` (length `D`).
    pub fn sample_into<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [f64]) {
        let d = self.dim();
        let mut z = vec![0.0; d];
        for zi in z.iter_mut() {
            *zi = standard_normal(rng);
        }
        for i in 0..d {
            let mut s = self.mean[i];
            for k in 0..=i {
                s += self.chol[(i, k)] * z[k];
            }
            out[i] = s;
        }
    }
}

/// Lower Cholesky factor of a symmetric positive semi-definite matrix; a
/// pivot below `1e-12 * max diag` zeroes its column, one below
/// `-1e-9 * max diag` is an error.
fn psd_cholesky(a: MatRef<'_, f64>) -> Result<Mat<f64>> {
    let n = a.nrows();
    let max_diag = (0..n).map(|i| a[(i, i)]).fold(0.0f64, f64::max);
    let tol = 1e-12 * max_diag;
    let mut l = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        let mut pivot = a[(j, j)];
        for k in 0..j {
            pivot -= l[(j, k)] * l[(j, k)];
        }
        if pivot < -1e3 * tol {
            return Err(PolicyError::InitialState {
                reason: format!("covariance is not positive semi-definite (pivot {j} is {pivot:e})"),
            });
        }
        if pivot <= tol {
            continue;
        }
        let ljj = pivot.sqrt();
        l[(j, j)] = ljj;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / ljj;
        }
    }
    Ok(l)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psd_cholesky_reconstructs_and_tolerates_zero_variance() {
        let a = faer::mat![[4.0, 2.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 0.0]];
        let l = psd_cholesky(a.as_ref()).unwrap();
        let back = &l * l.transpose();
        for i in 0..3 {
            for j in 0..3 {
                assert!((back[(i, j)] - a[(i, j)]).abs() < 1e-14);
            }
        }
        let bad = faer::mat![[1.0, 2.0], [2.0, 1.0]];
        assert!(psd_cholesky(bad.as_ref()).is_err());
    }

    #[test]
    fn normal_draws_have_unit_moments() {
        let mut rng = policy_rng(3);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| standard_normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
    }
}
