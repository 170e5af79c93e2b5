//! A cleared tape reuses its buffers: once the pool has been filled by the
//! first `clear`, a pass of the same computation performs no heap allocation (counted by the
//! `allocation-counter` crate's global allocator).

use ad_core::testing::{composed_nlml, random_matrix, rng};
use ad_core::{Mat, Tape};

/// One objective-and-gradient pass of an SE-GP marginal likelihood, generic
/// ops only (the fused likelihoods of `gp` have their own such tests).
fn pass(t: &mut Tape, x: &Mat<f64>, y: &Mat<f64>, params: &[f64], grad: &mut [f64]) -> f64 {
    t.clear();
    let xv = t.constant_ref(x.as_ref());
    let yv = t.constant_ref(y.as_ref());
    let ls = t.param_slice(1, 3, &params[..3]).unwrap();
    let sf2 = t.param_scalar(params[3]);
    let one = t.scalar(1.0);
    let l2 = t.square(ls).unwrap();
    let inv = t.div(one, l2).unwrap();
    let d2 = t.sqdist(xv, xv, Some(inv)).unwrap();
    let e = t.scale(d2, -0.5).unwrap();
    let k = t.exp(e).unwrap();
    let k = t.mul(k, sf2).unwrap();
    let dg = t.diag(k).unwrap();
    let noise = t.shift(dg, 0.1).unwrap();
    let noise = t.sub(noise, dg).unwrap();
    let noise = t.diag_mat(noise).unwrap();
    let ky = t.add(k, noise).unwrap();
    let nlml = composed_nlml(t, ky, yv).unwrap();
    t.backward(nlml).unwrap();
    t.grad_into(ls, &mut grad[..3]).unwrap();
    t.grad_into(sf2, &mut grad[3..]).unwrap();
    t.scalar_value(nlml).unwrap()
}

#[test]
fn steady_state_pass_allocates_nothing() {
    let mut r = rng(3);
    let x = random_matrix(&mut r, 30, 3);
    let y = random_matrix(&mut r, 30, 1);
    let params = [0.8, 1.1, 0.9, 1.3];
    let mut grad = [0.0; 4];
    let mut t = Tape::new();
    let v1 = pass(&mut t, &x, &y, &params, &mut grad);
    let g1 = grad;
    // The first `clear` fills the pool (its per-shape lists are allocated
    // then); from the pass after it on, nothing is allocated.
    pass(&mut t, &x, &y, &params, &mut grad);
    let mut v2 = 0.0;
    let info = allocation_counter::measure(|| {
        v2 = pass(&mut t, &x, &y, &params, &mut grad);
    });
    assert_eq!(v1, v2);
    assert_eq!(g1, grad);
    assert_eq!(
        info.count_total, 0,
        "the second pass allocated {} times",
        info.count_total
    );
}

/// `y = c x` with `c` saved on the node and a pooled temporary in the
/// backward pass: the shape of every fused node of the workspace.
struct Scaled;

impl ad_core::CustomOp for Scaled {
    fn name(&self) -> &'static str {
        "scaled"
    }

    fn backward(&self, ctx: &mut ad_core::CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (c, g) = (saved[0][(0, 0)], ctx.grad_output());
        let mut t = ctx.take(g.nrows(), g.ncols());
        for j in 0..g.ncols() {
            for i in 0..g.nrows() {
                t[(i, j)] = c * g[(i, j)];
            }
        }
        if let Some(mut gx) = ctx.grad(0) {
            for j in 0..g.ncols() {
                for i in 0..g.nrows() {
                    gx[(i, j)] += t[(i, j)];
                }
            }
        }
        ctx.give(t);
        Ok(())
    }
}

fn custom_pass(t: &mut Tape, x: &Mat<f64>, grad: &mut [f64]) -> f64 {
    t.clear();
    let xv = t.param_ref(x.as_ref());
    let y = t
        .custom(Scaled, [xv], |f| {
            let xs = f.input(0);
            let mut y = f.take(xs.nrows(), xs.ncols());
            for j in 0..xs.ncols() {
                for i in 0..xs.nrows() {
                    y[(i, j)] = 3.0 * xs[(i, j)];
                }
            }
            f.save_scalars(&[3.0]);
            Ok::<_, ad_core::AdError>(y)
        })
        .unwrap();
    let s = t.sum(y).unwrap();
    t.backward(s).unwrap();
    t.grad_into(xv, grad).unwrap();
    t.scalar_value(s).unwrap()
}

#[test]
fn a_warm_custom_node_allocates_nothing() {
    let x = random_matrix(&mut rng(5), 6, 4);
    let mut grad = [0.0; 24];
    let mut t = Tape::new();
    custom_pass(&mut t, &x, &mut grad);
    custom_pass(&mut t, &x, &mut grad);
    let info = allocation_counter::measure(|| {
        custom_pass(&mut t, &x, &mut grad);
    });
    assert!(grad.iter().all(|&g| g == 3.0));
    assert_eq!(
        info.count_total, 0,
        "the warm pass allocated {} times",
        info.count_total
    );
}
