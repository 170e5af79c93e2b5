//! Fused pairwise scaled squared distances, the core of every ARD kernel.
//!
//! For `A` (`n x d`), `B` (`m x d`) and a scale row `s` (`1 x d`, all ones
//! when absent):
//!
//! `D_ij = sum_k s_k (A_ik - B_jk)^2`
//!
//! With cotangent `G` (`n x m`):
//! - `dA_ik = 2 s_k (A_ik sum_j G_ij - (G B)_ik)`
//! - `dB_jk = 2 s_k (B_jk sum_i G_ij - (G^T A)_jk)`
//! - `ds_k  = sum_ij G_ij (A_ik - B_jk)^2`
//!
//! The distances are computed directly (not as `|a|^2 + |b|^2 - 2 a.b`), so
//! duplicated points give exactly zero and nothing cancels.

use faer::Mat;

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

fn scale_at(s: Option<&Mat<f64>>, k: usize) -> f64 {
    s.map_or(1.0, |s| s[(0, k)])
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, a: usize, b: usize, s: Option<usize>, g: &Mat<f64>) {
    let values = ctx.values;
    let (va, vb) = (&values[a], &values[b]);
    let vs = s.map(|s| &values[s]);
    let (n, m, d) = (va.nrows(), vb.nrows(), va.ncols());
    let wants_a = ctx.wants(a);
    let wants_b = ctx.wants(b);
    if wants_a || wants_b {
        // Row and column sums of G.
        let mut row_sum = ctx.temp(n, 1);
        let mut col_sum = ctx.temp(m, 1);
        row_sum.fill(0.0);
        for j in 0..m {
            let mut cs = 0.0;
            for (r, &gij) in row_sum.col_as_slice_mut(0).iter_mut().zip(g.col_as_slice(j)) {
                *r += gij;
                cs += gij;
            }
            col_sum[(j, 0)] = cs;
        }
        if wants_a {
            let mut gb = ctx.temp(n, d);
            faer::linalg::matmul::matmul(gb.as_mut(), faer::Accum::Replace, g.as_ref(), vb.as_ref(), 1.0, ctx.par);
            let ga = ctx.acc(a);
            for k in 0..d {
                let sk = 2.0 * scale_at(vs, k);
                for i in 0..n {
                    ga[(i, k)] += sk * (va[(i, k)] * row_sum[(i, 0)] - gb[(i, k)]);
                }
            }
            ctx.give(gb);
        }
        if wants_b {
            let mut ga_t = ctx.temp(m, d);
            faer::linalg::matmul::matmul(
                ga_t.as_mut(),
                faer::Accum::Replace,
                g.as_ref().transpose(),
                va.as_ref(),
                1.0,
                ctx.par,
            );
            let gbm = ctx.acc(b);
            for k in 0..d {
                let sk = 2.0 * scale_at(vs, k);
                for j in 0..m {
                    gbm[(j, k)] += sk * (vb[(j, k)] * col_sum[(j, 0)] - ga_t[(j, k)]);
                }
            }
            ctx.give(ga_t);
        }
        ctx.give(row_sum);
        ctx.give(col_sum);
    }
    if let Some(s) = s.filter(|&s| ctx.wants(s)) {
        {
            let gs = ctx.acc(s);
            for k in 0..d {
                let mut acc = 0.0;
                let ak = va.col_as_slice(k);
                for j in 0..m {
                    let bjk = vb[(j, k)];
                    for (&gij, &aik) in g.col_as_slice(j).iter().zip(ak) {
                        let diff = aik - bjk;
                        acc += gij * diff * diff;
                    }
                }
                gs[(0, k)] += acc;
            }
        }
    }
}

impl Tape {
    /// Pairwise squared distances between the rows of `a` (`n x d`) and `b`
    /// (`m x d`), each column `k` weighted by `scale[k]` (`1 x d`; all ones if
    /// `None`). For an ARD kernel pass `scale = 1 / lengthscale^2`.
    pub fn sqdist(&mut self, a: Var, b: Var, scale: Option<Var>) -> Result<Var> {
        let (ia, ib) = (self.idx(a)?, self.idx(b)?);
        let (sa, sb) = (self.shape_of(ia), self.shape_of(ib));
        if sa.1 != sb.1 {
            return Err(AdError::ShapeMismatch {
                op: "sqdist",
                left: sa,
                right: sb,
            });
        }
        let is = match scale {
            Some(s) => {
                let is = self.idx(s)?;
                let ss = self.shape_of(is);
                if ss != (1, sa.1) {
                    return Err(AdError::InvalidShape {
                        op: "sqdist",
                        shape: ss,
                        expected: format!("a 1 x {} scale row", sa.1),
                    });
                }
                Some(is)
            }
            None => None,
        };
        let (n, m, d) = (sa.0, sb.0, sa.1);
        let mut out = self.pool.take_zeroed(n, m);
        {
            let (va, vb) = (&self.values[ia], &self.values[ib]);
            let vs = is.map(|s| &self.values[s]);
            for j in 0..m {
                let col = out.col_as_slice_mut(j);
                for k in 0..d {
                    let bjk = vb[(j, k)];
                    let sk = scale_at(vs, k);
                    for (o, &aik) in col.iter_mut().zip(va.col_as_slice(k)) {
                        let diff = aik - bjk;
                        *o += sk * diff * diff;
                    }
                }
            }
        }
        let mut parents = [ia, ib, ia];
        let np = if let Some(s) = is {
            parents[2] = s;
            3
        } else {
            2
        };
        Ok(self.push(Op::SqDist { a: ia, b: ib, s: is }, out, &parents[..np]))
    }
}
