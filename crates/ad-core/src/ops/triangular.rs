//! Triangular solves, left or right, lower or upper, optionally transposed.
//!
//! With `U = op(A)` the triangular matrix actually applied:
//! - left, `X = U^-1 B`: `dB = U^-T G`, `dU = -dB X^T`;
//! - right, `X = B U^-1`: `dB = G U^-T`, `dU = -X^T dB`;
//!
//! then `dA = dU` (or `dU^T` when transposed), restricted to the triangle of
//! `A` that is read.

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

/// On which side the triangular matrix stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Solve `op(A) X = B`.
    Left,
    /// Solve `X op(A) = B`.
    Right,
}

/// Which triangle of `A` is read (the other is ignored, as if zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Triangle {
    /// The lower triangle and the diagonal.
    Lower,
    /// The upper triangle and the diagonal.
    Upper,
}

/// A triangular solve: side, triangle, and whether `A` enters transposed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TriSolveSpec {
    /// Side of the triangular matrix.
    pub side: Side,
    /// Triangle of `A` that is read.
    pub triangle: Triangle,
    /// Apply `A^T` instead of `A`.
    pub transpose: bool,
}

impl TriSolveSpec {
    /// `L X = B` with `L` lower.
    pub const LOWER_LEFT: Self = Self {
        side: Side::Left,
        triangle: Triangle::Lower,
        transpose: false,
    };

    /// Whether `op(A)` is lower triangular.
    fn applied_lower(self) -> bool {
        (self.triangle == Triangle::Lower) != self.transpose
    }
}

fn left_solve(u: MatRef<'_, f64>, u_lower: bool, rhs: MatMut<'_, f64>, par: Par) {
    if u_lower {
        solve_lower_triangular_in_place(u, rhs, par);
    } else {
        solve_upper_triangular_in_place(u, rhs, par);
    }
}

fn right_solve(u: MatRef<'_, f64>, u_lower: bool, rhs: MatMut<'_, f64>, par: Par) {
    // X U = B  <=>  U^T X^T = B^T
    left_solve(u.transpose(), !u_lower, rhs.transpose_mut(), par);
}

fn applied(a: &Mat<f64>, spec: TriSolveSpec) -> MatRef<'_, f64> {
    if spec.transpose {
        a.as_ref().transpose()
    } else {
        a.as_ref()
    }
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, l: usize, b: usize, spec: TriSolveSpec, out: usize, g: &Mat<f64>) {
    if !ctx.wants(l) && !ctx.wants(b) {
        return;
    }
    let values = ctx.values;
    let par = ctx.par;
    let u = applied(&values[l], spec);
    let u_lower = spec.applied_lower();
    let x = &values[out];
    let mut bb = ctx.temp(g.nrows(), g.ncols());
    bb.copy_from(g);
    match spec.side {
        Side::Left => left_solve(u.transpose(), !u_lower, bb.as_mut(), par),
        Side::Right => right_solve(u.transpose(), !u_lower, bb.as_mut(), par),
    }
    if ctx.wants(l) {
        let n = u.nrows();
        let mut ub = ctx.temp(n, n);
        match spec.side {
            Side::Left => matmul(
                ub.as_mut(),
                Accum::Replace,
                bb.as_ref(),
                x.as_ref().transpose(),
                -1.0,
                par,
            ),
            Side::Right => matmul(
                ub.as_mut(),
                Accum::Replace,
                x.as_ref().transpose(),
                bb.as_ref(),
                -1.0,
                par,
            ),
        }
        let lower = spec.triangle == Triangle::Lower;
        let ga = ctx.acc(l);
        for j in 0..n {
            let range = if lower { j..n } else { 0..j + 1 };
            for i in range {
                ga[(i, j)] += if spec.transpose { ub[(j, i)] } else { ub[(i, j)] };
            }
        }
        ctx.give(ub);
    }
    if ctx.wants(b) {
        let gb = ctx.acc(b);
        for j in 0..gb.ncols() {
            for i in 0..gb.nrows() {
                gb[(i, j)] += bb[(i, j)];
            }
        }
    }
    ctx.give(bb);
}

impl Tape {
    /// Solves a triangular system: `op(a) X = b` or `X op(a) = b` as `spec`
    /// says. `a` must be square with a non-zero diagonal.
    pub fn tri_solve(&mut self, a: Var, b: Var, spec: TriSolveSpec) -> Result<Var> {
        let (ia, ib) = (self.idx(a)?, self.idx(b)?);
        let (sa, sb) = (self.shape_of(ia), self.shape_of(ib));
        if sa.0 != sa.1 {
            return Err(AdError::InvalidShape {
                op: "tri_solve",
                shape: sa,
                expected: "a square triangular matrix".into(),
            });
        }
        let fits = match spec.side {
            Side::Left => sb.0 == sa.0,
            Side::Right => sb.1 == sa.0,
        };
        if !fits {
            return Err(AdError::ShapeMismatch {
                op: "tri_solve",
                left: sa,
                right: sb,
            });
        }
        if (0..sa.0).any(|i| self.values[ia][(i, i)] == 0.0) {
            return Err(AdError::Singular { op: "tri_solve" });
        }
        let mut out = self.pool.take(sb.0, sb.1);
        out.copy_from(&self.values[ib]);
        let u = applied(&self.values[ia], spec);
        match spec.side {
            Side::Left => left_solve(u, spec.applied_lower(), out.as_mut(), self.par),
            Side::Right => right_solve(u, spec.applied_lower(), out.as_mut(), self.par),
        }
        Ok(self.push(Op::TriSolve { l: ia, b: ib, spec }, out, &[ia, ib]))
    }

    /// `L^-1 b` for a lower-triangular `l`.
    pub fn solve_lower(&mut self, l: Var, b: Var) -> Result<Var> {
        self.tri_solve(l, b, TriSolveSpec::LOWER_LEFT)
    }

    /// `L^-T b` for a lower-triangular `l`.
    pub fn solve_lower_transpose(&mut self, l: Var, b: Var) -> Result<Var> {
        self.tri_solve(
            l,
            b,
            TriSolveSpec {
                side: Side::Left,
                triangle: Triangle::Lower,
                transpose: true,
            },
        )
    }
}
