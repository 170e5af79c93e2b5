//! Gradient checks (JAX-style `check_vjp`) of every policy's output with
//! respect to its parameter blocks and its input batch, and an end-to-end
//! check of the flat-vector gradient read-back against finite differences
//! of the fast path.

use ad_core::testing::{CheckOptions, check_vjp, random_matrix, rng};
use ad_core::{Mat, Tape};
use policies::{AnyPolicy, Leaf, Policy};
use proptest::prelude::*;

use crate::common::{ad, blocks, policy, proptest_config, squash};

const TOL: f64 = 1e-6;

fn options(p: &AnyPolicy, seed: u64) -> CheckOptions {
    // ReLU has kinks: a smaller step makes straddling one unlikely.
    let relu = matches!(p, AnyPolicy::Mlp(m) if m.activation() == policies::Activation::Relu);
    CheckOptions {
        step: if relu { 1e-6 } else { 1e-4 },
        seed,
        ..CheckOptions::default()
    }
}

/// Checks `u = pi(X)` against finite differences with respect to the
/// parameters (`params`), the inputs (`inputs`), or both.
fn check(p: &AnyPolicy, x: &Mat<f64>, seed: u64, params: bool, inputs: bool) -> f64 {
    let nblocks = p.param_shapes().len();
    let theta = p.params();
    let mut start: Vec<Mat<f64>> = Vec::new();
    if params {
        start.extend(blocks(p));
    }
    if inputs {
        start.push(x.clone());
    }
    let f = |tape: &mut Tape, v: &[ad_core::Var]| {
        let vars = if params {
            p.vars_from_blocks(tape, v[..nblocks].to_vec()).map_err(ad)?
        } else {
            p.vars(tape, &theta, Leaf::Constant).map_err(ad)?
        };
        let xv = if inputs {
            v[v.len() - 1]
        } else {
            tape.constant(x.clone())
        };
        p.forward(tape, &vars, xv).map_err(ad)
    };
    let r = check_vjp(f, &start, options(p, seed)).expect("the check runs");
    assert!(
        r.ad.abs() > 1e-12,
        "{}: a vanishing derivative checks nothing",
        p.kind()
    );
    assert!(
        r.rel_error < TOL,
        "{} ({:?}): params {params} inputs {inputs}: ad {} fd {} rel {}",
        p.kind(),
        p.squash(),
        r.ad,
        r.fd,
        r.rel_error
    );
    r.rel_error
}

proptest! {
    #![proptest_config(proptest_config(48))]

    #[test]
    fn output_gradients_match_finite_differences(
        kind in 0usize..5,
        sq in 0usize..3,
        d in 1usize..4,
        f in 1usize..3,
        n in 1usize..6,
        seed in 0u64..1_000_000,
    ) {
        let p = policy(kind, seed, d, f, squash(sq));
        let x = random_matrix(&mut rng(seed ^ 0x5), n, d);
        check(&p, &x, seed, true, false);
        check(&p, &x, seed + 1, false, true);
        check(&p, &x, seed + 2, true, true);
    }

    /// `grad_into` after `backward_with(w)` equals the directional derivative
    /// of `sum w * act(x; theta)` along a random direction, computed through
    /// `set_params` and the fast path.
    #[test]
    fn flat_gradient_matches_fast_path_differences(
        kind in 0usize..5,
        sq in 0usize..3,
        d in 1usize..4,
        f in 1usize..3,
        n in 1usize..5,
        seed in 0u64..1_000_000,
    ) {
        let p = policy(kind, seed, d, f, squash(sq));
        let mut r = rng(seed ^ 0x77);
        let x = random_matrix(&mut r, n, d);
        let w = random_matrix(&mut r, n, f);
        let dir = random_matrix(&mut r, 1, p.num_params());
        let mut tape = Tape::new();
        let vars = p.current_vars(&mut tape, Leaf::Param).unwrap();
        let xv = tape.constant(x.clone());
        let u = p.forward(&mut tape, &vars, xv).unwrap();
        tape.backward_with(u, w.as_ref()).unwrap();
        let mut g = vec![0.0; p.num_params()];
        p.grad_into(&tape, &vars, &mut g).unwrap();
        let ad: f64 = (0..g.len()).map(|k| g[k] * dir[(0, k)]).sum();

        let theta = p.params();
        let eval = |h: f64| {
            let mut q = p.clone();
            let shifted: Vec<f64> = (0..theta.len()).map(|k| theta[k] + h * dir[(0, k)]).collect();
            q.set_params(&shifted).unwrap();
            let mut s = 0.0;
            let mut out = vec![0.0; f];
            for i in 0..n {
                let row: Vec<f64> = (0..d).map(|k| x[(i, k)]).collect();
                q.act(&row, &mut out).unwrap();
                for a in 0..f {
                    s += w[(i, a)] * out[a];
                }
            }
            s
        };
        let h = options(&p, seed).step;
        let d1 = (eval(h) - eval(-h)) / (2.0 * h);
        let d2 = (eval(h / 2.0) - eval(-h / 2.0)) / h;
        let fd = (4.0 * d2 - d1) / 3.0;
        let rel = (ad - fd).abs() / ad.abs().max(fd.abs()).max(1e-8);
        prop_assert!(rel < TOL, "{}: ad {} fd {} rel {}", p.kind(), ad, fd, rel);
    }
}

/// The same variable used twice (the RBF centres enter both the kernel
/// matrix of the pseudo-targets and the cross kernel) accumulates.
#[test]
fn rbf_gradient_with_respect_to_centres_alone() {
    let p = policy(0, 11, 3, 2, squash(0));
    let x = random_matrix(&mut rng(5), 4, 3);
    let theta = p.params();
    let AnyPolicy::Rbf(rbf) = &p else { unreachable!() };
    let centres = rbf.centres().to_owned();
    let f = |tape: &mut Tape, v: &[ad_core::Var]| {
        let all = p.vars(tape, &theta, Leaf::Constant).map_err(ad)?;
        let mut blocks = all.params().to_vec();
        blocks[0] = v[0];
        let vars = p.vars_from_blocks(tape, blocks).map_err(ad)?;
        let xv = tape.constant(x.clone());
        p.forward(tape, &vars, xv).map_err(ad)
    };
    let r = check_vjp(f, &[centres], CheckOptions::default()).unwrap();
    assert!(r.rel_error < TOL, "{r:?}");
    assert!(r.ad.abs() > 1e-6);
}
