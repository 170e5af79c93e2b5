//! Determinant of a small square matrix by LU with partial pivoting, with
//! gradient `dA = g det(A) A^-T` (the cofactor matrix). Meant for the small
//! matrices of moment matching and rewards, not for kernel matrices: use
//! [`Tape::logdet_chol`] there.

use faer::Mat;

use crate::error::{AdError, Result};
use crate::linalg::SmallLu;
use crate::tape::{Ctx, Op, Tape, Var};

pub(crate) fn vjp(ctx: &mut Ctx<'_>, a: usize, out: usize, g: &Mat<f64>) -> Result<()> {
    if !ctx.wants(a) {
        return Ok(());
    }
    let values = ctx.values;
    let va = &values[a];
    let d = values[out][(0, 0)];
    let n = va.nrows();
    let lu = SmallLu::new(va.as_ref());
    let mut inv_t = Mat::<f64>::identity(n, n);
    lu.solve_transpose_in_place(&mut inv_t)?;
    let s = g[(0, 0)] * d;
    let ga = ctx.acc(a);
    for j in 0..n {
        for i in 0..n {
            ga[(i, j)] += s * inv_t[(i, j)];
        }
    }
    Ok(())
}

impl Tape {
    /// `det(a)` for a small square matrix, `1 x 1`.
    pub fn det(&mut self, a: Var) -> Result<Var> {
        let ia = self.idx(a)?;
        let (r, c) = self.shape_of(ia);
        if r != c {
            return Err(AdError::InvalidShape {
                op: "det",
                shape: (r, c),
                expected: "a square matrix".into(),
            });
        }
        let d = SmallLu::new(self.values[ia].as_ref()).det();
        let mut out = self.pool.take(1, 1);
        out[(0, 0)] = d;
        Ok(self.push(Op::Det { a: ia }, out, &[ia]))
    }
}
