//! The random draws of the model stage's points: rotations of a fixed set
//! ([`crate::UnscentedPoints::rotate`]) and the draws of
//! `N(0, I)` a random symmetric set is made from ([`crate::StagePoints::RandomSymmetric`]).

use ad_core::Mat;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// A Haar-distributed `n x n` orthogonal matrix from `seed`: the `Q` of the
/// QR factorisation of a standard Gaussian matrix, its columns signed so
/// that `R` has a positive diagonal (without the signs `Q` is not uniform
/// over the orthogonal group).
pub(crate) fn random_rotation(seed: u64, n: usize) -> Mat<f64> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let g = Mat::from_fn(n, n, |_, _| envs::standard_normal(&mut rng));
    let qr = g.qr();
    let q = qr.compute_Q();
    let r = qr.R();
    Mat::from_fn(n, n, |i, j| if r[(j, j)] < 0.0 { -q[(i, j)] } else { q[(i, j)] })
}

/// `pairs x n` independent draws of `N(0, 1)` from `seed`, for a random
/// symmetric point set (`ut` makes them antithetic and whitens them).
pub(crate) fn standard_normal_draws(seed: u64, pairs: usize, n: usize) -> Mat<f64> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    Mat::from_fn(pairs, n, |_, _| envs::standard_normal(&mut rng))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_are_orthogonal_repeatable_and_differ_by_seed() {
        for n in 1..=6 {
            let r = random_rotation(11, n);
            let rrt = &r * r.transpose();
            for i in 0..n {
                for j in 0..n {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!(
                        (rrt[(i, j)] - want).abs() < 1e-13,
                        "n {n}: (R R^T)[{i}][{j}] = {}",
                        rrt[(i, j)]
                    );
                }
            }
            assert_eq!(r, random_rotation(11, n));
        }
        assert_ne!(random_rotation(11, 3), random_rotation(12, 3));
    }

    #[test]
    fn rotations_are_uniform_in_their_first_column() {
        // Haar: each entry of a column of a 3 x 3 rotation has mean 0 and
        // variance 1/3; the unsigned QR would bias the diagonal positive.
        let k = 20_000;
        let (mut mean, mut var) = (0.0, 0.0);
        for s in 0..k {
            let r = random_rotation(s, 3);
            mean += r[(0, 0)] / k as f64;
            var += r[(0, 0)] * r[(0, 0)] / k as f64;
        }
        assert!(mean.abs() < 0.02, "mean of R_00 {mean}");
        assert!((var - 1.0 / 3.0).abs() < 0.02, "E[R_00^2] {var}");
    }
}
