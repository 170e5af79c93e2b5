//! Moving entries around: transpose, block slicing, concatenation, diagonal
//! extraction and construction. Their gradients move the entries
//! back.

use faer::Mat;

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp_transpose(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        for j in 0..ga.ncols() {
            for i in 0..ga.nrows() {
                ga[(i, j)] += g[(j, i)];
            }
        }
    }
}

pub(crate) fn vjp_block(ctx: &mut Ctx<'_>, a: usize, r0: usize, c0: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        for j in 0..g.ncols() {
            for i in 0..g.nrows() {
                ga[(r0 + i, c0 + j)] += g[(i, j)];
            }
        }
    }
}

pub(crate) fn vjp_concat(ctx: &mut Ctx<'_>, start: usize, len: usize, horizontal: bool, g: &Mat<f64>) {
    let extra = ctx.extra;
    let mut offset = 0;
    for &p in &extra[start..start + len] {
        let (r, c) = (ctx.values[p].nrows(), ctx.values[p].ncols());
        if ctx.wants(p) {
            let gp = ctx.acc(p);
            for j in 0..c {
                for i in 0..r {
                    gp[(i, j)] += if horizontal {
                        g[(i, offset + j)]
                    } else {
                        g[(offset + i, j)]
                    };
                }
            }
        }
        offset += if horizontal { c } else { r };
    }
}

pub(crate) fn vjp_diag(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        for i in 0..g.nrows() {
            ga[(i, i)] += g[(i, 0)];
        }
    }
}

pub(crate) fn vjp_diag_mat(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        let column = ga.ncols() == 1;
        for i in 0..g.nrows() {
            if column {
                ga[(i, 0)] += g[(i, i)];
            } else {
                ga[(0, i)] += g[(i, i)];
            }
        }
    }
}

impl Tape {
    /// `a^T`.
    pub fn transpose(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let mut out = self.pool.take(c, r);
        out.copy_from(self.values[ia].as_ref().transpose());
        Ok(self.push(Op::Transpose { a: ia }, out, &[ia]))
    }

    /// The `rows x cols` block of `a` starting at `(r0, c0)`.
    pub fn block(&mut self, a: Var, r0: usize, c0: usize, rows: usize, cols: usize) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        if r0 + rows > r || c0 + cols > c {
            return Err(AdError::InvalidShape {
                op: "block",
                shape: (r, c),
                expected: format!(
                    "at least {} x {} for the block at ({r0}, {c0}) of size {rows} x {cols}",
                    r0 + rows,
                    c0 + cols
                ),
            });
        }
        let mut out = self.pool.take(rows, cols);
        out.copy_from(self.values[ia].as_ref().submatrix(r0, c0, rows, cols));
        Ok(self.push(Op::Block { a: ia, r0, c0 }, out, &[ia]))
    }

    /// Rows `r0 .. r0 + rows` of `a`.
    pub fn rows(&mut self, a: Var, r0: usize, rows: usize) -> Result<Var> {
        let (_, c) = self.shape(a)?;
        self.block(a, r0, 0, rows, c)
    }

    /// Columns `c0 .. c0 + cols` of `a`.
    pub fn cols(&mut self, a: Var, c0: usize, cols: usize) -> Result<Var> {
        let (r, _) = self.shape(a)?;
        self.block(a, 0, c0, r, cols)
    }

    fn concat(&mut self, parts: &[Var], horizontal: bool) -> Result<Var> {
        let op = if horizontal { "hcat" } else { "vcat" };
        let Some(&first) = parts.first() else {
            return Err(AdError::InvalidShape {
                op,
                shape: (0, 0),
                expected: "at least one matrix".into(),
            });
        };
        let first_shape = self.shape(first)?;
        let start = self.extra.len();
        let (mut r, mut c) = if horizontal {
            (first_shape.0, 0)
        } else {
            (0, first_shape.1)
        };
        for &p in parts {
            let ip = self.idx(p)?;
            let s = self.shape_of(ip);
            let fits = if horizontal {
                s.0 == first_shape.0
            } else {
                s.1 == first_shape.1
            };
            if !fits {
                self.extra.truncate(start);
                return Err(AdError::ShapeMismatch {
                    op,
                    left: first_shape,
                    right: s,
                });
            }
            if horizontal {
                c += s.1;
            } else {
                r += s.0;
            }
            self.extra.push(ip);
        }
        let mut out = self.pool.take(r, c);
        let mut offset = 0;
        for k in start..self.extra.len() {
            let v = &self.values[self.extra[k]];
            if horizontal {
                out.as_mut().submatrix_mut(0, offset, v.nrows(), v.ncols()).copy_from(v);
                offset += v.ncols();
            } else {
                out.as_mut().submatrix_mut(offset, 0, v.nrows(), v.ncols()).copy_from(v);
                offset += v.nrows();
            }
        }
        let len = parts.len();
        let needs = self.extra[start..].iter().any(|&p| self.nodes[p].needs_grad);
        Ok(self.push_raw(Op::Concat { start, len, horizontal }, out, needs))
    }

    /// Side-by-side concatenation `[a, b, ...]` (equal row counts).
    pub fn hcat(&mut self, parts: &[Var]) -> Result<Var> {
        self.concat(parts, true)
    }

    /// Stacked concatenation `[a; b; ...]` (equal column counts).
    pub fn vcat(&mut self, parts: &[Var]) -> Result<Var> {
        self.concat(parts, false)
    }

    /// The diagonal of `a` as a `min(r, c) x 1` column.
    pub fn diag(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let n = r.min(c);
        let mut out = self.pool.take(n, 1);
        for i in 0..n {
            out[(i, 0)] = self.values[ia][(i, i)];
        }
        Ok(self.push(Op::Diag { a: ia }, out, &[ia]))
    }

    /// The square diagonal matrix whose diagonal is the vector `a` (`n x 1`
    /// or `1 x n`).
    pub fn diag_mat(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        if r != 1 && c != 1 {
            return Err(AdError::InvalidShape {
                op: "diag_mat",
                shape: (r, c),
                expected: "a row or column vector".into(),
            });
        }
        let n = r.max(c);
        let mut out = self.pool.take_zeroed(n, n);
        for i in 0..n {
            out[(i, i)] = if c == 1 {
                self.values[ia][(i, 0)]
            } else {
                self.values[ia][(0, i)]
            };
        }
        Ok(self.push(Op::DiagMat { a: ia }, out, &[ia]))
    }
}
