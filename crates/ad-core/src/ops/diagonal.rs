//! `a + diag(d)`: adding a scalar or a vector to the diagonal of a square
//! matrix in one node (the noise term of a kernel matrix), without building
//! an `n x n` diagonal matrix.
//!
//! Gradients: `da = g`; `dd = diag(g)` (or `tr(g)` for a scalar `d`).

use faer::Mat;

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp(ctx: &mut Ctx<'_>, a: usize, d: usize, g: &Mat<f64>) {
    if ctx.wants(a) {
        let (ga, fresh) = ctx.slot(a);
        crate::dense::acc_scaled(ga, fresh, g, 1.0);
    }
    if ctx.wants(d) {
        let gd = ctx.acc(d);
        let n = g.nrows();
        if gd.nrows() == 1 && gd.ncols() == 1 {
            gd[(0, 0)] += (0..n).map(|i| g[(i, i)]).sum::<f64>();
        } else {
            for i in 0..n {
                gd[(i, 0)] += g[(i, i)];
            }
        }
    }
}

impl Tape {
    /// `a + diag(d)` for a square `a` and `d` either `1 x 1` (added to every
    /// diagonal entry) or `n x 1`.
    pub fn add_diag(&mut self, a: Var, d: Var) -> Result<Var> {
        let (ia, id) = (self.idx(a)?, self.idx(d)?);
        let (sa, sd) = (self.shape_of(ia), self.shape_of(id));
        if sa.0 != sa.1 || !(sd == (1, 1) || sd == (sa.0, 1)) {
            return Err(AdError::ShapeMismatch {
                op: "add_diag",
                left: sa,
                right: sd,
            });
        }
        let n = sa.0;
        let mut out = self.pool.take(n, n);
        out.copy_from(&self.values[ia]);
        let vd = &self.values[id];
        for i in 0..n {
            out[(i, i)] += if sd == (1, 1) { vd[(0, 0)] } else { vd[(i, 0)] };
        }
        Ok(self.push(Op::AddDiag { a: ia, d: id }, out, &[ia, id]))
    }
}
