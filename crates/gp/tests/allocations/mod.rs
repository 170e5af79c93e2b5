//! The training objective allocates nothing once its tape is warm: the pass
//! that `gp`'s optimiser repeats (clear the tape, hyperparameters as leaves,
//! the fused marginal likelihood of [`MarginalLikelihood`], the reverse
//! sweep, the gradients read out), counted by the `allocation-counter`
//! crate's global allocator (per thread, so tests running beside this one
//! do not count).

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape};
use gp::{GpVars, KernelKind, MarginalLikelihood};

/// One objective-and-gradient pass; `h` is `[l_1..l_d, sf2, sn2]`, `grad`
/// receives the gradient with respect to `h` and then to `x` when `x_param`.
fn pass(
    tape: &mut Tape,
    kind: KernelKind,
    x: &Mat<f64>,
    y: &Mat<f64>,
    x_param: bool,
    h: &[f64],
    grad: &mut [f64],
) -> f64 {
    let d = x.ncols();
    tape.clear();
    let xv = if x_param {
        tape.param_ref(x.as_ref())
    } else {
        tape.constant_ref(x.as_ref())
    };
    let yv = tape.constant_ref(y.as_ref());
    let vars = GpVars {
        lengthscales: tape.param_slice(1, d, &h[..d]).unwrap(),
        signal_variance: tape.param_scalar(h[d]),
        noise_variance: tape.param_scalar(h[d + 1]),
    };
    let nlml = MarginalLikelihood::new()
        .neg_log_marginal_likelihood(tape, &kind, xv, yv, &vars)
        .unwrap();
    let value = tape.scalar_value(nlml).unwrap();
    tape.backward(nlml).unwrap();
    tape.grad_into(vars.lengthscales, &mut grad[..d]).unwrap();
    tape.grad_into(vars.signal_variance, &mut grad[d..d + 1]).unwrap();
    tape.grad_into(vars.noise_variance, &mut grad[d + 1..d + 2]).unwrap();
    if x_param {
        tape.grad_into(xv, &mut grad[d + 2..]).unwrap();
    }
    value
}

#[test]
fn a_warm_training_pass_allocates_nothing() {
    let mut r = rng(11);
    let (n, d) = (40, 3);
    let x = random_matrix(&mut r, n, d);
    let y = random_matrix(&mut r, n, 1);
    let h = [0.8, 1.1, 0.9, 1.3, 0.05];
    for kind in [
        KernelKind::SquaredExponential,
        KernelKind::Matern32,
        KernelKind::Matern52,
    ] {
        for x_param in [false, true] {
            let mut grad = vec![0.0; d + 2 + if x_param { n * d } else { 0 }];
            let mut tape = Tape::new();
            let first = pass(&mut tape, kind, &x, &y, x_param, &h, &mut grad);
            let first_grad = grad.clone();
            // The first `clear` fills the pool; from the pass after it on,
            // every buffer comes out of it.
            pass(&mut tape, kind, &x, &y, x_param, &h, &mut grad);
            let mut value = 0.0;
            let info = allocation_counter::measure(|| {
                value = pass(&mut tape, kind, &x, &y, x_param, &h, &mut grad);
            });
            assert_eq!(value, first, "{kind}");
            assert_eq!(grad, first_grad, "{kind}");
            assert_eq!(
                info.count_total, 0,
                "{kind} (x a parameter: {x_param}): the warm pass allocated {} times",
                info.count_total
            );
        }
    }
}
