//! Operations with a constant scalar: `scale`, `shift`, `powi`.

use faer::Mat;

use crate::error::Result;
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp_scale(ctx: &mut Ctx<'_>, a: usize, c: f64, g: &Mat<f64>) {
    if ctx.wants(a) {
        let (ga, fresh) = ctx.slot(a);
        crate::dense::acc_scaled(ga, fresh, g, c);
    }
}

pub(crate) fn vjp_shift(ctx: &mut Ctx<'_>, a: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let (ga, fresh) = ctx.slot(a);
        crate::dense::acc_scaled(ga, fresh, g, 1.0);
    }
}

pub(crate) fn vjp_powi(ctx: &mut Ctx<'_>, a: usize, n: i32, g: &Mat<f64>) {
    if ctx.wants(a) {
        let values = ctx.values;
        let x = &values[a];
        let nf = n as f64;
        let (ga, fresh) = ctx.slot(a);
        crate::dense::acc_zip(
            ga,
            fresh,
            g,
            x,
            |g, x: f64| if n == 0 { 0.0 } else { g * nf * x.powi(n - 1) },
        );
    }
}

impl Tape {
    fn map_const(&mut self, a: Var, f: impl Fn(f64) -> f64) -> Result<(usize, Mat<f64>)> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        let mut out = self.pool.take(r, c);
        crate::dense::map_into(&mut out, &self.values[ia], f);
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
