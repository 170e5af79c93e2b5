//! Differentiable Cholesky factorisation `A = L L^T`.
//!
//! The input is taken to be symmetric and only its lower triangle is read.
//! The factorisation follows the tape's [`JitterPolicy`](crate::JitterPolicy)
//! (maths.md section 2); the jitter is a constant shift, so it does not change
//! the gradient.
//!
//! Backward (Murray 2016, arXiv:1602.07527), with `Phi(X)` the lower
//! triangle of `X` with its diagonal halved and `Lb` the lower triangle of
//! the cotangent:
//!
//! `P = Phi(L^T Lb)`, `S = L^-T P L^-1`, `dA = (S + S^T) / 2`
//!
//! two triangular solves and one product, never an explicit inverse. The
//! symmetric `dA` is the gradient along symmetric perturbations of `A`.

use faer::linalg::triangular_solve::solve_upper_triangular_in_place;
use faer::{Accum, Mat};

use crate::error::Result;
use crate::linalg::{cholesky_into, zero_upper};
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp(ctx: &mut Ctx<'_>, a: usize, out: usize, g: &Mat<f64>) {
    if !ctx.wants(a) {
        return;
    }
    let values = ctx.values;
    let l = values[out].as_ref();
    let n = l.nrows();
    let mut lb = ctx.temp(n, n);
    lb.copy_from(g);
    zero_upper(lb.as_mut());
    let mut p = ctx.temp(n, n);
    faer::linalg::matmul::triangular::matmul(
        p.as_mut(),
        faer::linalg::matmul::triangular::BlockStructure::TriangularLower,
        Accum::Replace,
        l.transpose(),
        faer::linalg::matmul::triangular::BlockStructure::TriangularUpper,
        lb.as_ref(),
        faer::linalg::matmul::triangular::BlockStructure::TriangularLower,
        1.0,
        ctx.par,
    );
    phi_in_place(&mut p);
    // S = L^-T P L^-1: first X = L^-T P, then S^T = L^-T X^T.
    solve_upper_triangular_in_place(l.transpose(), p.as_mut(), ctx.par);
    solve_upper_triangular_in_place(l.transpose(), p.as_mut().transpose_mut(), ctx.par);
    let ga = ctx.acc(a);
    for j in 0..n {
        for i in 0..n {
            ga[(i, j)] += 0.5 * (p[(i, j)] + p[(j, i)]);
        }
    }
    ctx.give(lb);
    ctx.give(p);
}

/// `Phi(X)`: keep the lower triangle, halve the diagonal.
pub(crate) fn phi_in_place(p: &mut Mat<f64>) {
    let n = p.nrows();
    for j in 0..n {
        for i in 0..j {
            p[(i, j)] = 0.0;
        }
        p[(j, j)] *= 0.5;
    }
}

impl Tape {
    /// The lower Cholesky factor `L` of a symmetric positive-definite `a`
    /// (only the lower triangle of `a` is read), with the tape's jitter
    /// policy. [`Tape::jitter_used`] tells how much jitter was needed.
    pub fn cholesky(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let mut out = self.pool.take(r, c);
        let res = cholesky_into(
            &mut out,
            self.values[ia].as_ref(),
            &self.jitter,
            &mut self.scratch,
            self.par,
            "cholesky",
        );
        match res {
            Ok(jitter) => Ok(self.push(Op::Cholesky { a: ia, jitter }, out, &[ia])),
            Err(e) => {
                self.pool.give(out);
                Err(e)
            }
        }
    }
}
