//! The fused Gaussian negative log marginal likelihood.
//!
//! For `Ky` (`n x n`, symmetric positive definite) and targets `Y`
//! (`n x k`, `k` independent columns sharing `Ky`):
//!
//! `nlml = 1/2 sum_c y_c^T Ky^-1 y_c + k/2 log|Ky| + n k/2 log(2 pi)`
//!
//! computed through `Ky = L L^T` (tape jitter policy) with `alpha = Ky^-1 Y`.
//! Gradients: `dKy = g/2 (k Ky^-1 - alpha alpha^T)` (the one place an
//! inverse is formed, from the factor, because the gradient is that matrix),
//! `dY = g alpha`.
//!
//! # Cost
//!
//! Forward: one Cholesky (`n^3 / 3` flops) of a copy of the lower triangle
//! of `Ky` (the saved factor's strict upper triangle is never written or
//! read) and one triangular solve, `V = L^-1 Y`, since
//! `y^T Ky^-1 y = |V|^2`. Backward: `alpha = L^-T V`; the lower triangle of
//! `Ky^-1 = L^-T L^-1` from the factor (faer's triangular inverse and
//! triangular product, `2 n^3 / 3` flops, about two Choleskys on one
//! thread), written straight into the gradient buffer; the rank-`k`
//! correction on that lower triangle, mirrored onto the upper triangle panel
//! by panel while each panel of columns is in cache. Besides the gradient
//! buffer one `n x n` workspace holds `L^-1` (both from the tape's pool). The two `O(n^3)` steps run with the tape's faer
//! `Par` ([`Tape::set_par`]; sequential by default).

use faer::Mat;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};

use crate::error::{AdError, Result};
use crate::linalg::{PANEL, cholesky_lower_into, inverse_lower_from_factor, mirror_panel};
use crate::tape::{Ctx, Op, Tape, Var};
use crate::vexp::madd;

pub(crate) fn vjp(ctx: &mut Ctx<'_>, ky: usize, y: usize, factor: usize, half: usize, g: &Mat<f64>) {
    let saved = ctx.saved;
    let l = &saved[factor];
    let s = g[(0, 0)];
    let (n, k) = (saved[half].nrows(), saved[half].ncols());
    if !(ctx.wants(ky) || ctx.wants(y)) {
        return;
    }
    // alpha = Ky^-1 Y = L^-T V.
    let mut al = ctx.temp(n, k);
    al.copy_from(&saved[half]);
    solve_upper_triangular_in_place(l.as_ref().transpose(), al.as_mut(), ctx.par);
    let al = al;
    if ctx.wants(ky) {
        // W = Ky^-1, lower triangle, straight into the gradient buffer; then
        // dKy = s/2 (k W - alpha alpha^T) on the lower triangle, mirrored.
        let mut w = ctx.temp(n, n);
        let mut z = ctx.temp(n, n);
        inverse_lower_from_factor(&mut w, l.as_ref(), &mut z, ctx.par);
        ctx.give(z);
        let (half, kf) = (0.5 * s, k as f64);
        for jb in (0..n).step_by(PANEL) {
            let je = (jb + PANEL).min(n);
            for j in jb..je {
                let col = &mut w.col_as_slice_mut(j)[j..];
                if k == 1 {
                    let (at, aj) = (&al.col_as_slice(0)[j..], al[(j, 0)]);
                    for (wij, &ai) in col.iter_mut().zip(at) {
                        *wij = half * madd(-ai, aj, *wij);
                    }
                } else {
                    for wij in col.iter_mut() {
                        *wij *= kf;
                    }
                    for c in 0..k {
                        let (at, aj) = (&al.col_as_slice(c)[j..], al[(j, c)]);
                        for (wij, &ai) in col.iter_mut().zip(at) {
                            *wij = madd(-ai, aj, *wij);
                        }
                    }
                    for wij in col.iter_mut() {
                        *wij *= half;
                    }
                }
            }
            // Mirrored while the panel is in cache.
            mirror_panel(&mut w, jb, je);
        }
        if ctx.grads[ky].is_none() {
            ctx.grads[ky] = Some(w);
        } else {
            let (ga, _) = ctx.slot(ky);
            crate::dense::acc_scaled(ga, false, &w, 1.0);
            ctx.give(w);
        }
    }
    if ctx.wants(y) {
        let gy = ctx.acc(y);
        for c in 0..k {
            for i in 0..n {
                gy[(i, c)] += s * al[(i, c)];
            }
        }
    }
    ctx.give(al);
}

impl Tape {
    /// The Gaussian negative log marginal likelihood of the columns of `y`
    /// under `N(0, ky)`, including the `n/2 log(2 pi)` constant, `1 x 1`.
    /// One node; see the module docs for the gradient.
    pub fn neg_log_marginal_likelihood(&mut self, ky: Var, y: Var) -> Result<Var> {
        let (ik, iy) = (self.idx(ky)?, self.idx(y)?);
        let (sk, sy) = (self.shape_of(ik), self.shape_of(iy));
        if sk.0 != sk.1 || sy.0 != sk.0 {
            return Err(AdError::ShapeMismatch {
                op: "neg_log_marginal_likelihood",
                left: sk,
                right: sy,
            });
        }
        if !crate::linalg::all_finite(self.values[iy].as_ref()) {
            return Err(AdError::NonFinite {
                op: "neg_log_marginal_likelihood",
                what: "the targets",
            });
        }
        let n = sk.0;
        let mut l = self.pool.take(n, n);
        let jitter = match cholesky_lower_into(
            &mut l,
            self.values[ik].as_ref(),
            &self.jitter,
            &mut self.scratch,
            self.par,
            "neg_log_marginal_likelihood",
        ) {
            Ok(j) => j,
            Err(e) => {
                self.pool.give(l);
                return Err(e);
            }
        };
        // V = L^-1 Y: the quadratic form is |V|^2; the backward pass finishes
        // alpha = L^-T V (so a forward-only evaluation reads L once).
        let mut half = self.pool.take(sy.0, sy.1);
        half.copy_from(&self.values[iy]);
        solve_lower_triangular_in_place(l.as_ref(), half.as_mut(), self.par);
        let quad: f64 = (0..sy.1)
            .map(|c| half.col_as_slice(c).iter().map(|v| v * v).sum::<f64>())
            .sum();
        let logdet: f64 = 2.0 * (0..n).map(|i| l[(i, i)].ln()).sum::<f64>();
        let k = sy.1 as f64;
        let value = 0.5 * quad + 0.5 * k * logdet + 0.5 * (n as f64) * k * (2.0 * std::f64::consts::PI).ln();
        let factor = self.save(l);
        let half = self.save(half);
        let mut out = self.pool.take(1, 1);
        out[(0, 0)] = value;
        Ok(self.push(
            Op::Nlml {
                ky: ik,
                y: iy,
                factor,
                half,
                jitter,
            },
            out,
            &[ik, iy],
        ))
    }
}
