//! Gradient-check helpers shared by the tests of every crate (feature
//! `testing`).
//!
//! [`check_vjp`] follows JAX's `check_vjp`: draw a random cotangent `w` of
//! the output's shape and a random tangent `v` for every input; the
//! reverse-mode number `<grad_x <w, f(x)>, v>` must equal the directional
//! derivative `d/dh <w, f(x + h v)>` at `h = 0`, estimated by a central
//! difference with Richardson extrapolation (error `O(h^4)`).
//!
//! The rule for the comparison: `|ad - fd| <= tol * max(|ad|, |fd|, floor)`,
//! where `floor` (default 1e-8) keeps a derivative that is zero up to
//! rounding from failing on noise. Ill-conditioned inputs (an SPD matrix
//! with condition number `kappa`) lose about `log10(kappa)` digits in the
//! finite difference, so generators here keep `kappa` moderate (diagonal
//! loading) rather than loosening the tolerance.

use faer::Mat;
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::error::Result;
use crate::tape::{Tape, Var};

/// A proptest configuration with a fixed seed (so every run tests the same
/// cases) and no failure-persistence files.
pub fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_d1c0),
        failure_persistence: None,
        ..proptest::test_runner::Config::default()
    }
}

/// CPU time consumed by the calling thread so far (Linux:
/// `utime + stime` of `/proc/thread-self/stat`, in 10 ms ticks; `None`
/// elsewhere). Benchmarks on a machine shared with other jobs measure this
/// instead of the wall clock (with samples long enough for the tick).
pub fn thread_cpu_time() -> Option<std::time::Duration> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    let after = stat.get(stat.rfind(')')? + 2..)?;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(std::time::Duration::from_millis(ticks * 10))
}

/// A seeded, portable generator for tests.
pub fn rng(seed: u64) -> Xoshiro256PlusPlus {
    Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// An `r x c` matrix with entries uniform in `[-1, 1]`.
pub fn random_matrix(rng: &mut impl Rng, r: usize, c: usize) -> Mat<f64> {
    Mat::from_fn(r, c, |_, _| rng.random_range(-1.0..1.0))
}

/// A random symmetric positive-definite `n x n` matrix `B B^T / n + load I`.
pub fn random_spd(rng: &mut impl Rng, n: usize, load: f64) -> Mat<f64> {
    let b = random_matrix(rng, n, n);
    let mut a = &b * b.transpose() * (1.0 / n as f64);
    for i in 0..n {
        a[(i, i)] += load;
    }
    a
}

/// The outcome of one gradient check.
#[derive(Debug, Clone, Copy)]
pub struct GradCheck {
    /// Reverse-mode directional derivative.
    pub ad: f64,
    /// Finite-difference directional derivative.
    pub fd: f64,
    /// `|ad - fd| / max(|ad|, |fd|, floor)`.
    pub rel_error: f64,
}

/// Settings of [`check_vjp`].
#[derive(Debug, Clone, Copy)]
pub struct CheckOptions {
    /// Finite-difference step (relative to the tangent, which has entries in [-1, 1]).
    pub step: f64,
    /// Floor of the relative-error denominator.
    pub floor: f64,
    /// Seed for the cotangent and tangents.
    pub seed: u64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            step: 1e-4,
            floor: 1e-8,
            seed: 0,
        }
    }
}

/// Checks the reverse-mode gradient of `f` at `inputs` (all parameters)
/// against finite differences along a random direction.
pub fn check_vjp<F>(f: F, inputs: &[Mat<f64>], opts: CheckOptions) -> Result<GradCheck>
where
    F: Fn(&mut Tape, &[Var]) -> Result<Var>,
{
    let mut r = rng(opts.seed);
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|m| tape.param(m.clone())).collect();
    let out = f(&mut tape, &vars)?;
    let (or, oc) = tape.shape(out)?;
    let w = random_matrix(&mut r, or, oc);
    let tangents: Vec<Mat<f64>> = inputs
        .iter()
        .map(|m| random_matrix(&mut r, m.nrows(), m.ncols()))
        .collect();
    tape.backward_with(out, w.as_ref())?;
    let mut ad = 0.0;
    for (v, t) in vars.iter().zip(&tangents) {
        if let Some(g) = tape.grad(*v) {
            for j in 0..t.ncols() {
                for i in 0..t.nrows() {
                    ad += g[(i, j)] * t[(i, j)];
                }
            }
        }
    }
    let eval = |h: f64| -> Result<f64> {
        let mut tape = Tape::new();
        let vars: Vec<Var> = inputs
            .iter()
            .zip(&tangents)
            .map(|(m, t)| tape.constant(Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] + h * t[(i, j)])))
            .collect();
        let out = f(&mut tape, &vars)?;
        let y = tape.value(out)?;
        let mut s = 0.0;
        for j in 0..oc {
            for i in 0..or {
                s += w[(i, j)] * y[(i, j)];
            }
        }
        Ok(s)
    };
    let h = opts.step;
    let d1 = (eval(h)? - eval(-h)?) / (2.0 * h);
    let d2 = (eval(h / 2.0)? - eval(-h / 2.0)?) / h;
    let fd = (4.0 * d2 - d1) / 3.0;
    let denom = ad.abs().max(fd.abs()).max(opts.floor);
    Ok(GradCheck {
        ad,
        fd,
        rel_error: (ad - fd).abs() / denom,
    })
}

/// The Gaussian negative log marginal likelihood composed of the tape's
/// generic ops, the reference the fused likelihoods of other crates are
/// tested against: for `Ky` (`n x n`, only its lower triangle read) and one
/// target column `y` (`n x 1`),
///
/// `1/2 y^T Ky^-1 y + 1/2 log|Ky| + n/2 log(2 pi)`
///
/// through `Ky = L L^T` (the tape's jitter policy), `alpha = Ky^-1 y`.
pub fn composed_nlml(tape: &mut Tape, ky: Var, y: Var) -> Result<Var> {
    let n = tape.shape(ky)?.0;
    let l = tape.cholesky(ky)?;
    let alpha = tape.chol_solve(l, y)?;
    let quad = tape.dot(y, alpha)?;
    let logdet = tape.logdet_chol(l)?;
    let s = tape.add(quad, logdet)?;
    let half = tape.scale(s, 0.5)?;
    tape.shift(half, 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln())
}
