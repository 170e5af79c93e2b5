//! Operations with a constant scalar: `scale`, `shift`, `powi`.

use faer::Mat;

use crate::error::Result;
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp_scale(ctx: &mut Ctx<'_>, a: usize, c: f64, g: &Mat<f64>) {
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        for j in 0..g.ncols() {
            for i in 0..g.nrows() {
                ga[(i, j)] += c * g[(i, j)];
            }
        }
    }
}

pub(crate) fn vjp_shift(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        for j in 0..g.ncols() {
            for i in 0..g.nrows() {
                ga[(i, j)] += g[(i, j)];
            }
        }
    }
}

pub(crate) fn vjp_powi(ctx: &mut Ctx<'_>, a: usize, n: i32, g: &Mat<f64>) {
    if ctx.wants(a) {
        let values = ctx.values;
        let x = &values[a];
        let ga = ctx.acc(a);
        for j in 0..g.ncols() {
            for i in 0..g.nrows() {
                let d = if n == 0 { 0.0 } else { n as f64 * x[(i, j)].powi(n - 1) };
                ga[(i, j)] += g[(i, j)] * d;
            }
        }
    }
}

impl Tape {
    fn map_const(&mut self, a: Var, f: impl Fn(f64) -> f64) -> Result<(usize, Mat<f64>)> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let mut out = self.pool.take(r, c);
        let x = &self.values[ia];
        for j in 0..c {
            for i in 0..r {
                out[(i, j)] = f(x[(i, j)]);
            }
        }
        Ok((ia, out))
    }

    /// `c * a` for a constant `c`.
    pub fn scale(&mut self, a: Var, c: f64) -> Result<Var> {
        let (ia, out) = self.map_const(a, |x| c * x)?;
        Ok(self.push(Op::Scale { a: ia, c }, out, &[ia]))
    }

    /// `a + c` for a constant `c`.
    pub fn shift(&mut self, a: Var, c: f64) -> Result<Var> {
        let (ia, out) = self.map_const(a, |x| x + c)?;
        Ok(self.push(Op::Shift { a: ia }, out, &[ia]))
    }

    /// `a^n` elementwise for an integer `n`.
    pub fn powi(&mut self, a: Var, n: i32) -> Result<Var> {
        let (ia, out) = self.map_const(a, |x| x.powi(n))?;
        Ok(self.push(Op::Powi { a: ia, n }, out, &[ia]))
    }
}
