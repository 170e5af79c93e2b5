//! Solves with symmetric positive-definite matrices: from a Cholesky factor
//! (`chol_solve`) or from the matrix itself (`spd_solve`).
//!
//! For `X = A^-1 B` with `A` symmetric and cotangent `G`:
//! `dB = A^-1 G` and `dA = -(dB X^T + X dB^T) / 2` (the symmetric gradient).
//! When `A = L L^T` enters through its factor, `dL = tril((dA + dA^T) L)`.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat};

use crate::error::{AdError, Result};
use crate::linalg::{cholesky_into, cholesky_solve_in_place};
use crate::tape::{Ctx, Op, Tape, Var};

/// `dB = A^-1 G` from the factor `L`.
fn rhs_grad(ctx: &mut Ctx<'_>, l: &Mat<f64>, g: &Mat<f64>) -> Mat<f64> {
    let mut bb = ctx.temp(g.nrows(), g.ncols());
    bb.copy_from(g);
    cholesky_solve_in_place(l.as_ref(), bb.as_mut(), ctx.par);
    bb
}

pub(crate) fn vjp_chol_solve(ctx: &mut Ctx<'_>, l: usize, b: usize, out: usize, g: &Mat<f64>) {
    if !ctx.wants(l) && !ctx.wants(b) {
        return;
    }
    let values = ctx.values;
    let (vl, x) = (&values[l], &values[out]);
    let bb = rhs_grad(ctx, vl, g);
    if ctx.wants(l) {
        let n = vl.nrows();
        // dA = -dB X^T (not yet symmetrised); dL = tril((dA + dA^T) L).
        let mut sym = ctx.temp(n, n);
        matmul(
            sym.as_mut(),
            Accum::Replace,
            bb.as_ref(),
            x.as_ref().transpose(),
            -1.0,
            ctx.par,
        );
        for j in 0..n {
            for i in (j + 1)..n {
                let s = sym[(i, j)] + sym[(j, i)];
                sym[(i, j)] = s;
                sym[(j, i)] = s;
            }
            sym[(j, j)] *= 2.0;
        }
        let mut lb = ctx.temp(n, n);
        matmul(lb.as_mut(), Accum::Replace, sym.as_ref(), vl.as_ref(), 1.0, ctx.par);
        let ga = ctx.acc(l);
        for j in 0..n {
            for i in j..n {
                ga[(i, j)] += lb[(i, j)];
            }
        }
        ctx.give(sym);
        ctx.give(lb);
    }
    if ctx.wants(b) {
        add_into(ctx.acc(b), &bb);
    }
    ctx.give(bb);
}

pub(crate) fn vjp_spd_solve(ctx: &mut Ctx<'_>, a: usize, b: usize, factor: usize, out: usize, g: &Mat<f64>) {
    if !ctx.wants(a) && !ctx.wants(b) {
        return;
    }
    let values = ctx.values;
    let saved = ctx.saved;
    let (vl, x) = (&saved[factor], &values[out]);
    let bb = rhs_grad(ctx, vl, g);
    if ctx.wants(a) {
        let n = vl.nrows();
        let mut p = ctx.temp(n, n);
        matmul(
            p.as_mut(),
            Accum::Replace,
            bb.as_ref(),
            x.as_ref().transpose(),
            1.0,
            ctx.par,
        );
        let ga = ctx.acc(a);
        for j in 0..n {
            for i in 0..n {
                ga[(i, j)] -= 0.5 * (p[(i, j)] + p[(j, i)]);
            }
        }
        ctx.give(p);
    }
    if ctx.wants(b) {
        add_into(ctx.acc(b), &bb);
    }
    ctx.give(bb);
}

fn add_into(acc: &mut Mat<f64>, m: &Mat<f64>) {
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            acc[(i, j)] += m[(i, j)];
        }
    }
}

impl Tape {
    fn check_solve_shapes(&self, op: &'static str, ia: usize, ib: usize) -> Result<()> {
        let (sa, sb) = (self.shape_of(ia), self.shape_of(ib));
        if sa.0 != sa.1 {
            return Err(AdError::InvalidShape {
                op,
                shape: sa,
                expected: "a square matrix".into(),
            });
        }
        if sb.0 != sa.0 {
            return Err(AdError::ShapeMismatch {
                op,
                left: sa,
                right: sb,
            });
        }
        Ok(())
    }

    /// `(L L^T)^-1 b` from a lower Cholesky factor `l`.
    pub fn chol_solve(&mut self, l: Var, b: Var) -> Result<Var> {
        let (il, ib) = (self.idx(l)?, self.idx(b)?);
        self.check_solve_shapes("chol_solve", il, ib)?;
        let n = self.shape_of(il).0;
        if (0..n).any(|i| self.values[il][(i, i)] == 0.0) {
            return Err(AdError::Singular { op: "chol_solve" });
        }
        let mut out = self.pool.take(self.shape_of(ib).0, self.shape_of(ib).1);
        out.copy_from(&self.values[ib]);
        cholesky_solve_in_place(self.values[il].as_ref(), out.as_mut(), self.par);
        Ok(self.push(Op::CholSolve { l: il, b: ib }, out, &[il, ib]))
    }

    /// `a^-1 b` for a symmetric positive-definite `a` (lower triangle read),
    /// through a Cholesky factorisation with the tape's jitter policy.
    pub fn spd_solve(&mut self, a: Var, b: Var) -> Result<Var> {
        let (ia, ib) = (self.idx(a)?, self.idx(b)?);
        self.check_solve_shapes("spd_solve", ia, ib)?;
        let n = self.shape_of(ia).0;
        let mut l = self.pool.take(n, n);
        let jitter = match cholesky_into(
            &mut l,
            self.values[ia].as_ref(),
            &self.jitter,
            &mut self.scratch,
            self.par,
            "spd_solve",
        ) {
            Ok(j) => j,
            Err(e) => {
                self.pool.give(l);
                return Err(e);
            }
        };
        let mut out = self.pool.take(self.shape_of(ib).0, self.shape_of(ib).1);
        out.copy_from(&self.values[ib]);
        cholesky_solve_in_place(l.as_ref(), out.as_mut(), self.par);
        let factor = self.save(l);
        Ok(self.push(
            Op::SpdSolve {
                a: ia,
                b: ib,
                factor,
                jitter,
            },
            out,
            &[ia, ib],
        ))
    }
}
