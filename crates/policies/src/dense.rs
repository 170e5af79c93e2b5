//! The affine layer `Y = X W^T + b` as one fused tape node, with a forward
//! kernel shared by the tape and the fast path.
//!
//! For `X` (`n x p`), `W` (`q x p`), `b` (`1 x q`) and cotangent `G`
//! (`n x q`):
//!
//! - `dX = G W`
//! - `dW = G^T X`
//! - `db = sum_i G_i` (the column sums of `G`)
//!
//! Why a custom node rather than `matmul` then `add`: the fast path
//! ([`Policy::act`](crate::Policy::act)) must equal the tape to 1e-14, and a
//! blocked matrix product may sum in a different order for a batch of `n`
//! rows than for one row. Here both paths call [`affine_into`], which sums
//! each output in the same fixed order whatever `n` is.

use ad_core::{AdError, CustomBackward, CustomOp, Tape, Var};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::error::Result;

/// `y = x w^T + b`, each entry `b_o + sum_k w_ok x_ik` summed over `k` in
/// order (the sum first, then the bias).
pub(crate) fn affine_into(x: MatRef<'_, f64>, w: MatRef<'_, f64>, b: MatRef<'_, f64>, mut y: MatMut<'_, f64>) {
    let (n, p, q) = (x.nrows(), x.ncols(), w.nrows());
    for i in 0..n {
        for o in 0..q {
            let mut s = 0.0;
            for k in 0..p {
                s += w[(o, k)] * x[(i, k)];
            }
            y[(i, o)] = s + b[(0, o)];
        }
    }
}

/// The backward half of the affine node (zero-sized: nothing is saved).
struct Affine;

impl CustomOp for Affine {
    fn name(&self) -> &'static str {
        "policies::affine"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, _saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (x, w, g) = (ctx.input(0), ctx.input(1), ctx.grad_output());
        if let Some(gx) = ctx.grad(0) {
            matmul(gx, Accum::Add, g, w, 1.0, Par::Seq);
        }
        if let Some(gw) = ctx.grad(1) {
            matmul(gw, Accum::Add, g.transpose(), x, 1.0, Par::Seq);
        }
        if let Some(mut gb) = ctx.grad(2) {
            for o in 0..g.ncols() {
                let mut s = 0.0;
                for i in 0..g.nrows() {
                    s += g[(i, o)];
                }
                gb[(0, o)] += s;
            }
        }
        Ok(())
    }
}

/// Records `x w^T + b` on the tape (`x`: `n x p`, `w`: `q x p`, `b`: `1 x q`).
pub(crate) fn affine(tape: &mut Tape, x: Var, w: Var, b: Var) -> Result<Var> {
    let (xs, ws, bs) = (tape.shape(x)?, tape.shape(w)?, tape.shape(b)?);
    if xs.1 != ws.1 {
        return Err(AdError::ShapeMismatch {
            op: "policies::affine",
            left: xs,
            right: ws,
        }
        .into());
    }
    if bs != (1, ws.0) {
        return Err(AdError::ShapeMismatch {
            op: "policies::affine",
            left: ws,
            right: bs,
        }
        .into());
    }
    tape.custom(Affine, [x, w, b], |f| {
        let mut y = f.take(xs.0, ws.0);
        affine_into(f.input(0), f.input(1), f.input(2), y.as_mut());
        Ok(y)
    })
}
