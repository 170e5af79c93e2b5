//! Seeded, portable randomness: one `Xoshiro256PlusPlus` per purpose,
//! derived from `(seed, stream)` so that the noise of one wrapper never
//! shifts the draws of another.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Stream numbers of the generators this crate derives from one seed.
pub(crate) mod stream {
    /// Initial-state range override.
    pub const INITIAL_STATE: u64 = 1;
    /// Action noise.
    pub const ACTION_NOISE: u64 = 2;
    /// Observation noise.
    pub const OBSERVATION_NOISE: u64 = 3;
    /// Random-action rollouts.
    pub const RANDOM_ACTIONS: u64 = 4;
}

/// A seed for stream `stream` of base seed `seed`: two rounds of the
/// SplitMix64 finaliser over a combination of both, so nearby inputs give
/// unrelated outputs. Use it for per-seed and per-worker generators whose
/// draws must not depend on scheduling.
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17);
    for _ in 0..2 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

/// The generator of stream `stream` of `seed`.
pub(crate) fn stream_rng(seed: u64, stream: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(derive_seed(seed, stream))
}

/// The environment's own generator for `reset(seed)`.
pub(crate) fn reset_rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// Uniform in `[low, high)` (`low` if the range is empty).
pub(crate) fn uniform(rng: &mut Xoshiro256PlusPlus, low: f64, high: f64) -> f64 {
    let u: f64 = rng.random();
    low + (high - low) * u
}

/// Uniform in `[-sigma, sigma)`.
pub(crate) fn symmetric(rng: &mut Xoshiro256PlusPlus, sigma: f64) -> f64 {
    let u: f64 = rng.random();
    sigma * (2.0 * u - 1.0)
}

/// Standard normal by the Box-Muller transform (one of the pair): the
/// seeded Gaussian draw of the environments' noise, also used by callers
/// that sample initial states.
pub fn standard_normal(rng: &mut Xoshiro256PlusPlus) -> f64 {
    // 1 - u lies in (0, 1], so the logarithm is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_and_repeat() {
        assert_eq!(derive_seed(7, 1), derive_seed(7, 1));
        assert_ne!(derive_seed(7, 1), derive_seed(7, 2));
        assert_ne!(derive_seed(7, 1), derive_seed(8, 1));
    }

    #[test]
    fn draws_stay_in_range() {
        let mut rng = reset_rng(3);
        for _ in 0..1000 {
            let u = uniform(&mut rng, -0.6, -0.4);
            assert!((-0.6..-0.4).contains(&u));
            let s = symmetric(&mut rng, 0.5);
            assert!((-0.5..0.5).contains(&s));
            assert!(standard_normal(&mut rng).is_finite());
        }
    }

    #[test]
    fn normal_moments() {
        let mut rng = reset_rng(11);
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|_| standard_normal(&mut rng)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
    }
}
