//! `log |A|` from the Cholesky factor of `A`: `2 sum_i log L_ii`, with
//! gradient `dL_ii = 2 g / L_ii`.

use faer::Mat;

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp(ctx: &mut Ctx<'_>, l: usize, g: &Mat<f64>) {
    if ctx.wants(l) {
        let values = ctx.values;
        let vl = &values[l];
        let s = g[(0, 0)];
        let ga = ctx.acc(l);
        for i in 0..vl.nrows() {
            ga[(i, i)] += 2.0 * s / vl[(i, i)];
        }
    }
}

impl Tape {
    /// `log |L L^T| = 2 sum_i log L_ii` for a Cholesky factor `l`, `1 x 1`.
    pub fn logdet_chol(&mut self, l: Var) -> Result<Var> {
        let il = self.idx(l)?;
        let (r, c) = self.shape_of(il);
        if r != c {
            return Err(AdError::InvalidShape {
                op: "logdet_chol",
                shape: (r, c),
                expected: "a square Cholesky factor".into(),
            });
        }
        let vl = &self.values[il];
        if (0..r).any(|i| !(vl[(i, i)] > 0.0)) {
            return Err(AdError::NonFinite {
                op: "logdet_chol",
                what: "the log of a non-positive diagonal entry of the factor",
            });
        }
        let v = 2.0 * (0..r).map(|i| vl[(i, i)].ln()).sum::<f64>();
        let mut out = self.pool.take(1, 1);
        out[(0, 0)] = v;
        Ok(self.push(Op::LogDetChol { l: il }, out, &[il]))
    }
}
