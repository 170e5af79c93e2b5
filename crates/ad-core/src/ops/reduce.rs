//! Reductions: `sum`, `sum_rows`, `sum_cols`, `dot`, `trace`.

use faer::Mat;

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

fn add_all(ga: &mut Mat<f64>, f: impl Fn(usize, usize) -> f64) {
    for j in 0..ga.ncols() {
        for i in 0..ga.nrows() {
            ga[(i, j)] += f(i, j);
        }
    }
}

pub(crate) fn vjp_sum(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let s = g[(0, 0)];
        add_all(ctx.acc(a), |_, _| s);
    }
}

pub(crate) fn vjp_sum_rows(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        add_all(ctx.acc(a), |_, j| g[(0, j)]);
    }
}

pub(crate) fn vjp_sum_cols(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        add_all(ctx.acc(a), |i, _| g[(i, 0)]);
    }
}

pub(crate) fn vjp_dot(ctx: &mut Ctx<'_>, a: usize, b: usize, g: &Mat<f64>) {
    let values = ctx.values;
    let s = g[(0, 0)];
    if ctx.wants(a) {
        let vb = &values[b];
        add_all(ctx.acc(a), |i, j| s * vb[(i, j)]);
    }
    if ctx.wants(b) {
        let va = &values[a];
        add_all(ctx.acc(b), |i, j| s * va[(i, j)]);
    }
}

pub(crate) fn vjp_trace(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let s = g[(0, 0)];
        let ga = ctx.acc(a);
        for i in 0..ga.nrows() {
            ga[(i, i)] += s;
        }
    }
}

impl Tape {
    fn scalar_node(&mut self, op: Op, value: f64, parents: &[usize]) -> Var {
        let mut out = self.pool.take(1, 1);
        out[(0, 0)] = value;
        self.push(op, out, parents)
    }

    /// Sum of all entries, `1 x 1`.
    pub fn sum(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let s = crate::dense::sum(&self.values[ia]);
        Ok(self.scalar_node(Op::Sum { a: ia }, s, &[ia]))
    }

    /// Sum over the rows: an `r x c` matrix becomes the `1 x c` row of its
    /// column sums.
    pub fn sum_rows(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let mut out = self.pool.take(1, c);
        let x = &self.values[ia];
        for j in 0..c {
            let mut s = 0.0;
            for i in 0..r {
                s += x[(i, j)];
            }
            out[(0, j)] = s;
        }
        Ok(self.push(Op::SumRows { a: ia }, out, &[ia]))
    }

    /// Sum over the columns: an `r x c` matrix becomes the `r x 1` column of
    /// its row sums.
    pub fn sum_cols(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let mut out = self.pool.take_zeroed(r, 1);
        let x = &self.values[ia];
        for j in 0..c {
            for i in 0..r {
                out[(i, 0)] += x[(i, j)];
            }
        }
        Ok(self.push(Op::SumCols { a: ia }, out, &[ia]))
    }

    /// Frobenius inner product `sum_ij a_ij b_ij` of two equal shapes, `1 x 1`.
    pub fn dot(&mut self, a: Var, b: Var) -> Result<Var> {
        let (ia, ib) = (self.idx(a)?, self.idx(b)?);
        let (sa, sb) = (self.shape_of(ia), self.shape_of(ib));
        if sa != sb {
            return Err(AdError::ShapeMismatch {
                op: "dot",
                left: sa,
                right: sb,
            });
        }
        let s = crate::dense::sum_zip(&self.values[ia], &self.values[ib], |x, y| x * y);
        Ok(self.scalar_node(Op::Dot { a: ia, b: ib }, s, &[ia, ib]))
    }

    /// Trace of a square matrix, `1 x 1`.
    pub fn trace(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        if r != c {
            return Err(AdError::InvalidShape {
                op: "trace",
                shape: (r, c),
                expected: "a square matrix".into(),
            });
        }
        let x = &self.values[ia];
        let s = (0..r).map(|i| x[(i, i)]).sum();
        Ok(self.scalar_node(Op::Trace { a: ia }, s, &[ia]))
    }
}
