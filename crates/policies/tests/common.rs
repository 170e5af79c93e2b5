//! Random policies of every kind for the tests.

use ad_core::testing::{random_matrix, rng};
use faer::Mat;
use policies::{
    Activation, AnyPolicy, Layer, LinearPolicy, MlpPolicy, Policy, PolicyError, RbfOptions, RbfPolicy, RbfWeights,
    Squash,
};
use rand::RngExt;

/// A proptest configuration with a fixed seed and no persistence files.
pub fn proptest_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0006),
        failure_persistence: None,
        ..proptest::test_runner::Config::default()
    }
}

/// Action limits in `[0.5, 3]`.
pub fn action_max(seed: u64, f: usize) -> Vec<f64> {
    let mut r = rng(seed ^ 0xa);
    (0..f).map(|_| r.random_range(0.5..3.0)).collect()
}

/// An RBF policy with centres in `[-1, 1]`, targets in `[-1, 1]` and
/// lengthscales in `[0.4, 1.2]`.
pub fn rbf(seed: u64, d: usize, f: usize, nb: usize, weights: RbfWeights, squash: Squash) -> RbfPolicy {
    let mut r = rng(seed);
    let centres = random_matrix(&mut r, nb, d);
    let targets = random_matrix(&mut r, nb, f);
    let ls = Mat::from_fn(f, d, |_, _| r.random_range(0.4..1.2));
    let options = RbfOptions {
        squash,
        weights,
        ..RbfOptions::default()
    };
    RbfPolicy::new(centres, targets, ls.as_ref(), action_max(seed, f), options).expect("a valid RBF policy")
}

/// A linear policy with entries in `[-1, 1]`.
pub fn linear(seed: u64, d: usize, f: usize, squash: Squash) -> LinearPolicy {
    let mut r = rng(seed);
    let w = random_matrix(&mut r, f, d);
    let b: Vec<f64> = (0..f).map(|_| r.random_range(-0.5..0.5)).collect();
    LinearPolicy::new(w, &b, action_max(seed, f), squash).expect("a valid linear policy")
}

/// An MLP `d -> hidden... -> f` with entries in `[-1, 1]`.
pub fn mlp(seed: u64, d: usize, hidden: &[usize], f: usize, act: Activation, squash: Squash) -> MlpPolicy {
    let mut r = rng(seed);
    let mut widths = vec![d];
    widths.extend_from_slice(hidden);
    widths.push(f);
    let layers = widths
        .windows(2)
        .map(|w| Layer {
            weight: random_matrix(&mut r, w[1], w[0]),
            bias: random_matrix(&mut r, 1, w[1]),
        })
        .collect();
    MlpPolicy::new(layers, act, action_max(seed, f), squash).expect("a valid MLP policy")
}

/// The squashings, by index.
pub fn squash(i: usize) -> Squash {
    [Squash::Tanh, Squash::Sin, Squash::None][i % 3]
}

/// One policy of every variant: `kind` picks RBF with pseudo-targets, RBF
/// with direct weights, linear, MLP with tanh, MLP with ReLU.
pub fn policy(kind: usize, seed: u64, d: usize, f: usize, sq: Squash) -> AnyPolicy {
    match kind % 5 {
        0 => rbf(seed, d, f, 5, RbfWeights::PseudoTargets, sq).into(),
        1 => rbf(seed, d, f, 4, RbfWeights::Direct, sq).into(),
        2 => linear(seed, d, f, sq).into(),
        3 => mlp(seed, d, &[6, 4], f, Activation::Tanh, sq).into(),
        _ => mlp(seed, d, &[5], f, Activation::Relu, sq).into(),
    }
}

/// Every variant with every squashing, for one seed and shape.
pub fn all_policies(seed: u64, d: usize, f: usize) -> Vec<AnyPolicy> {
    let mut out = Vec::new();
    for kind in 0..5 {
        for s in 0..3 {
            out.push(policy(kind, seed + kind as u64, d, f, squash(s)));
        }
    }
    out
}

/// A policy error as an `AdError` for the `check_vjp` closures (the tests
/// never produce another kind).
pub fn ad(e: PolicyError) -> ad_core::AdError {
    match e {
        PolicyError::Ad(e) => e,
        other => panic!("unexpected policy error: {other}"),
    }
}

/// The parameter blocks of `p` as matrices, in layout order.
pub fn blocks(p: &impl Policy) -> Vec<Mat<f64>> {
    let theta = p.params();
    let mut off = 0;
    p.param_shapes()
        .into_iter()
        .map(|(r, c)| {
            let m = Mat::from_fn(r, c, |i, j| theta[off + i * c + j]);
            off += r * c;
            m
        })
        .collect()
}
