//! Matrix product `op(a) op(b)` with optional transposes.
//!
//! For `C = op(A) op(B)` with cotangent `G`:
//! `d op(A) = G op(B)^T`, `d op(B) = op(A)^T G`, transposed back when the
//! operand entered transposed.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef};

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

fn view(m: &Mat<f64>, t: bool) -> MatRef<'_, f64> {
    if t { m.as_ref().transpose() } else { m.as_ref() }
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, a: usize, b: usize, ta: bool, tb: bool, g: &Mat<f64>) {
    let values = ctx.values;
    let par = ctx.par;
    let (va, vb) = (&values[a], &values[b]);
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        if ta {
            // A^T = G op(B)^T  =>  A = op(B) G^T
            matmul(ga.as_mut(), Accum::Add, view(vb, tb), g.as_ref().transpose(), 1.0, par);
        } else {
            matmul(ga.as_mut(), Accum::Add, g.as_ref(), view(vb, tb).transpose(), 1.0, par);
        }
    }
    if ctx.wants(b) {
        let gb = ctx.acc(b);
        if tb {
            // B^T = op(A)^T G  =>  B = G^T op(A)
            matmul(gb.as_mut(), Accum::Add, g.as_ref().transpose(), view(va, ta), 1.0, par);
        } else {
            matmul(gb.as_mut(), Accum::Add, view(va, ta).transpose(), g.as_ref(), 1.0, par);
        }
    }
}

impl Tape {
    /// `op(a) op(b)` where `op` transposes when `ta` / `tb` is set.
    pub fn matmul_t(&mut self, a: Var, b: Var, ta: bool, tb: bool) -> Result<Var> {
        let (ia, ib) = (self.idx(a)?, self.idx(b)?);
        let (va, vb) = (view(&self.values[ia], ta), view(&self.values[ib], tb));
        if va.ncols() != vb.nrows() {
            return Err(AdError::ShapeMismatch {
                op: "matmul",
                left: (va.nrows(), va.ncols()),
                right: (vb.nrows(), vb.ncols()),
            });
        }
        let mut out = self.pool.take(va.nrows(), vb.ncols());
        let (va, vb) = (view(&self.values[ia], ta), view(&self.values[ib], tb));
        matmul(out.as_mut(), Accum::Replace, va, vb, 1.0, self.par);
        Ok(self.push(Op::MatMul { a: ia, b: ib, ta, tb }, out, &[ia, ib]))
    }

    /// `a b`.
    pub fn matmul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_t(a, b, false, false)
    }

    /// `a^T b`.
    pub fn matmul_tn(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_t(a, b, true, false)
    }

    /// `a b^T`.
    pub fn matmul_nt(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_t(a, b, false, true)
    }
}
