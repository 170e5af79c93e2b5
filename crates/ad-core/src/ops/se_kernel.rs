//! The fused squared-exponential ARD kernel matrix, one node.
//!
//! For `A` (`n x d`), `B` (`m x d`), lengthscales `l` (`1 x d`) and signal
//! variance `sf2` (`1 x 1`), with `s_k = 1 / l_k^2`:
//!
//! `K_ij = sf2 exp(-1/2 t_ij)`, `t_ij = sum_k s_k (A_ik - B_jk)^2`
//!
//! (maths.md section 2). It replaces the chain `sqdist`, `scale`, `exp`, `mul`
//! (four nodes and four `n x m` passes each way) by one node.
//!
//! # Forward
//!
//! Column by column: the scaled squared distances of one column, then a
//! branch-free vectorised `exp` over it (`crate::vexp`, within 2 ulp of
//! libm). When `B` is the same node as `A` the matrix is symmetric: only the
//! lower triangle is computed (`n (n + 1) / 2` exponentials) and mirrored.
//!
//! # Backward
//!
//! With cotangent `G` (`n x m`), `T_ij = G_ij K_ij` and
//! `D_ijk = A_ik - B_jk`:
//!
//! - `dsf2 = sum_ij G_ij K_ij / sf2`
//! - `dl_k = 1 / l_k^3 sum_ij T_ij D_ijk^2` (from `dK_ij/dl_k = K_ij D_ijk^2 / l_k^3`)
//! - `dA_ik = -s_k sum_j T_ij D_ijk = -s_k (A_ik sum_j T_ij - (T B)_ik)`
//! - `dB_jk = s_k sum_i T_ij D_ijk = s_k ((T^T A)_jk - B_jk sum_i T_ij)`
//!
//! and `dX = dA + dB` when `A` and `B` are the same node. All of it is one
//! pass over the columns of `G` and `K`: each column gives `T_:j`, its
//! contributions to the `d + 1` hyperparameter sums and to the row sums of
//! `T D` (the products `T B` and `T^T A` accumulated as rank-one column
//! updates, so `T` is never stored). The differences `D_ijk` are formed
//! directly rather than through `A_ik sum_j T_ij - (T B)_ik`, which would
//! cancel for inputs far from the origin. For a Gram matrix (`B` the same
//! node as `A`) the pass runs over the lower triangle only, with the
//! symmetrised cotangent `G + G^T` (see `vjp_gram`): half the arithmetic,
//! and `K` is read on its lower triangle. Workspace: `O((n + m) d)` and one
//! `n x 32` panel from the tape's pool.
//!
//! When `|sf2| < 1e-150` the kernel values carry too few digits for
//! `K / sf2`; the backward pass then recomputes the correlations
//! `exp(-1/2 t_ij)` column by column (slower, exact).

use faer::Mat;

use crate::error::{AdError, Result};
use crate::linalg::{PANEL, mirror_panel};
use crate::tape::{Ctx, Op, Tape, Var};
use crate::vexp::{exp, madd};

/// Partial sums per reduction, so the reductions vectorise.
const LANES: usize = 8;

/// Below this `|sf2|` the backward pass recomputes the correlations.
const TINY_SF2: f64 = 1e-150;

/// `1 / l_k^2`.
#[inline]
fn inv_sq(l: &Mat<f64>, k: usize) -> f64 {
    let v = l[(0, k)];
    1.0 / (v * v)
}

/// `out_i = exp(-1/2 sum_k s_k (A_{r0+i,k} - B_jk)^2) * sf2` for the rows
/// `r0..` of `a` against row `j` of `b`.
#[inline]
fn kernel_col(out: &mut [f64], a: &Mat<f64>, r0: usize, b: &Mat<f64>, j: usize, l: &Mat<f64>, sf2: f64) {
    out.fill(0.0);
    for k in 0..a.ncols() {
        let (ak, bjk, sk) = (&a.col_as_slice(k)[r0..], b[(j, k)], inv_sq(l, k));
        for (o, &x) in out.iter_mut().zip(ak) {
            let diff = x - bjk;
            *o = madd(sk * diff, diff, *o);
        }
    }
    for o in out.iter_mut() {
        *o = sf2 * exp(-0.5 * *o);
    }
}

/// `t_i = mult * g_i * c_i`; returns `sum_i g_i c_i`.
#[inline]
fn weights(t: &mut [f64], g: &[f64], c: &[f64], mult: f64) -> f64 {
    let mut acc = [0.0; LANES];
    let (tc, tr) = t.as_chunks_mut::<LANES>();
    let (gc, gr) = g.as_chunks::<LANES>();
    let (cc, cr) = c.as_chunks::<LANES>();
    for ((t, g), c) in tc.iter_mut().zip(gc).zip(cc) {
        for l in 0..LANES {
            let gcv = g[l] * c[l];
            acc[l] += gcv;
            t[l] = mult * gcv;
        }
    }
    let mut tail = 0.0;
    for ((t, &g), &c) in tr.iter_mut().zip(gr).zip(cr) {
        let gcv = g * c;
        tail += gcv;
        *t = mult * gcv;
    }
    acc.iter().sum::<f64>() + tail
}

/// For one input dimension and one column `j`: with `D_i = x_i - bj`,
/// returns `(sum_i t_i D_i, sum_i t_i D_i^2)` and, when `ga` is given, adds
/// `t_i D_i` to `ga_i`.
#[inline]
fn geometry(t: &[f64], x: &[f64], bj: f64, ga: Option<&mut [f64]>) -> (f64, f64) {
    let mut acc_w = [0.0; LANES];
    let mut acc_l = [0.0; LANES];
    let (tc, tr) = t.as_chunks::<LANES>();
    let (xc, xr) = x.as_chunks::<LANES>();
    let (mut sw, mut sl) = (0.0, 0.0);
    match ga {
        Some(ga) => {
            let (gc, gr) = ga.as_chunks_mut::<LANES>();
            for ((t, x), g) in tc.iter().zip(xc).zip(gc) {
                for l in 0..LANES {
                    let diff = x[l] - bj;
                    let w = t[l] * diff;
                    acc_w[l] += w;
                    acc_l[l] = madd(w, diff, acc_l[l]);
                    g[l] += w;
                }
            }
            for ((&t, &x), g) in tr.iter().zip(xr).zip(gr) {
                let diff = x - bj;
                let w = t * diff;
                sw += w;
                sl = madd(w, diff, sl);
                *g += w;
            }
        }
        None => {
            for (t, x) in tc.iter().zip(xc) {
                for l in 0..LANES {
                    let diff = x[l] - bj;
                    let w = t[l] * diff;
                    acc_w[l] += w;
                    acc_l[l] = madd(w, diff, acc_l[l]);
                }
            }
            for (&t, &x) in tr.iter().zip(xr) {
                let diff = x - bj;
                let w = t * diff;
                sw += w;
                sl = madd(w, diff, sl);
            }
        }
    }
    (acc_w.iter().sum::<f64>() + sw, acc_l.iter().sum::<f64>() + sl)
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, a: usize, b: usize, l: usize, sf2: usize, out: usize, g: &Mat<f64>) {
    if a == b {
        return vjp_gram(ctx, a, l, sf2, out, g);
    }
    let values = ctx.values;
    let (va, vb, vl, kmat) = (&values[a], &values[b], &values[l], &values[out]);
    let (n, m, d) = (va.nrows(), vb.nrows(), va.ncols());
    let (wants_a, wants_b, wants_l, wants_s) = (ctx.wants(a), ctx.wants(b), ctx.wants(l), ctx.wants(sf2));
    if !(wants_a || wants_b || wants_l || wants_s) || n == 0 || m == 0 {
        return;
    }
    let s = values[sf2][(0, 0)];
    let recompute = s.abs() < TINY_SF2;
    let geometry_wanted = wants_a || wants_b || wants_l;
    // t = T_:j; r = the recomputed correlations of column j (tiny sf2 only).
    let mut t = ctx.temp(n, 1);
    let mut r = recompute.then(|| ctx.temp(n, 1));
    // Sum_j T_ij D_ijk (n x d), sum_i T_ij D_ijk (m x d), sum_ij T_ij D_ijk^2 (1 x d).
    let mut ga_raw = wants_a.then(|| ctx.pool.take_zeroed(n, d));
    let mut gb_raw = wants_b.then(|| ctx.temp(m, d));
    let mut dl_raw = ctx.pool.take_zeroed(1, d);
    let mut gc_sum = 0.0;
    for j in 0..m {
        let gcol = g.col_as_slice(j);
        let tcol = t.col_as_slice_mut(0);
        gc_sum += match r.as_mut() {
            Some(r) => {
                let rcol = r.col_as_slice_mut(0);
                kernel_col(rcol, va, 0, vb, j, vl, 1.0);
                weights(tcol, gcol, rcol, s)
            }
            None => weights(tcol, gcol, kmat.col_as_slice(j), 1.0),
        };
        if !geometry_wanted {
            continue;
        }
        let tcol = t.col_as_slice(0);
        for k in 0..d {
            let ga = ga_raw.as_mut().map(|m| m.col_as_slice_mut(k));
            let (sw, sl) = geometry(tcol, va.col_as_slice(k), vb[(j, k)], ga);
            if let Some(gb) = gb_raw.as_mut() {
                gb[(j, k)] = sw;
            }
            dl_raw[(0, k)] += sl;
        }
    }
    if let Some(ga_raw) = ga_raw {
        let acc = ctx.acc(a);
        for k in 0..d {
            let sk = inv_sq(vl, k);
            for (o, &v) in acc.col_as_slice_mut(k).iter_mut().zip(ga_raw.col_as_slice(k)) {
                *o -= sk * v;
            }
        }
        ctx.give(ga_raw);
    }
    if let Some(gb_raw) = gb_raw {
        let acc = ctx.acc(b);
        for k in 0..d {
            let sk = inv_sq(vl, k);
            for (o, &v) in acc.col_as_slice_mut(k).iter_mut().zip(gb_raw.col_as_slice(k)) {
                *o += sk * v;
            }
        }
        ctx.give(gb_raw);
    }
    if wants_l {
        let acc = ctx.acc(l);
        for k in 0..d {
            let lk = vl[(0, k)];
            acc[(0, k)] += dl_raw[(0, k)] / (lk * lk * lk);
        }
    }
    if wants_s {
        ctx.acc(sf2)[(0, 0)] += if recompute { gc_sum } else { gc_sum / s };
    }
    for buf in [Some(t), r, Some(dl_raw)].into_iter().flatten() {
        ctx.give(buf);
    }
}

/// `panel[i, j - jb] = G_ij + G_ji` for `i > j` and `G_jj` for `i = j`, for
/// the columns `j` in `jb..je` (at most [`PANEL`]); rows above the diagonal
/// are left as they were. The upper part of `G` is read tile by tile: the
/// short contiguous segments `G_{jb..je, i}` of a tile of columns `i` go
/// into a stack buffer, which is then added to the panel by contiguous
/// column slices.
fn symmetrised_panel(panel: &mut Mat<f64>, g: &Mat<f64>, jb: usize, je: usize) {
    const TILE: usize = PANEL;
    let n = g.nrows();
    let w = je - jb;
    debug_assert!(w <= TILE);
    // The diagonal tile.
    for j in jb..je {
        let col = panel.col_as_slice_mut(j - jb);
        col[j..je].copy_from_slice(&g.col_as_slice(j)[j..je]);
        for i in (j + 1)..je {
            col[i] += g[(j, i)];
        }
    }
    let mut buf = [0.0f64; TILE * TILE];
    for ib in (je..n).step_by(TILE) {
        let ie = (ib + TILE).min(n);
        for (ii, i) in (ib..ie).enumerate() {
            buf[ii * TILE..ii * TILE + w].copy_from_slice(&g.col_as_slice(i)[jb..je]);
        }
        for jj in 0..w {
            let dst = &mut panel.col_as_slice_mut(jj)[ib..ie];
            let src = &g.col_as_slice(jb + jj)[ib..ie];
            for (ii, (d, &v)) in dst.iter_mut().zip(src).enumerate() {
                *d = v + buf[ii * TILE + jj];
            }
        }
    }
}

/// The backward pass of a Gram matrix `K = k(X, X)`, on its lower triangle.
///
/// `K` is symmetric and `D_jik = -D_ijk`, so every sum of the module docs
/// runs over the pairs `i > j` with the symmetrised cotangent
/// `S_ij = G_ij + G_ji` (the diagonal, where `D = 0`, only feeds `dsf2`).
/// A pair `i > j` with `w = S_ij K_ij D_ijk` adds `-s_k w` to `dX_ik` and
/// `+s_k w` to `dX_jk`. `S` is built one panel of [`PANEL`] columns at a
/// time (rows `jb..n`, [`symmetrised_panel`]), so `G` is read once and `K`
/// only on its lower triangle.
fn vjp_gram(ctx: &mut Ctx<'_>, x: usize, l: usize, sf2: usize, out: usize, g: &Mat<f64>) {
    let values = ctx.values;
    let (vx, vl, kmat) = (&values[x], &values[l], &values[out]);
    let (n, d) = (vx.nrows(), vx.ncols());
    let (wants_x, wants_l, wants_s) = (ctx.wants(x), ctx.wants(l), ctx.wants(sf2));
    if !(wants_x || wants_l || wants_s) || n == 0 {
        return;
    }
    let s = values[sf2][(0, 0)];
    let recompute = s.abs() < TINY_SF2;
    let geometry_wanted = wants_x || wants_l;
    let mut panel = ctx.temp(n, PANEL.min(n));
    let mut t = ctx.temp(n, 1);
    let mut r = recompute.then(|| ctx.temp(n, 1));
    // Sum over pairs of S_ij K_ij D_ijk, signed per row (n x d), and of
    // S_ij K_ij D_ijk^2 (1 x d).
    let mut gx_raw = wants_x.then(|| ctx.pool.take_zeroed(n, d));
    let mut dl_raw = ctx.pool.take_zeroed(1, d);
    let mut gc_sum = 0.0;
    for jb in (0..n).step_by(PANEL) {
        let je = (jb + PANEL).min(n);
        symmetrised_panel(&mut panel, g, jb, je);
        for j in jb..je {
            let pcol = &panel.col_as_slice(j - jb)[j..];
            let c = match r.as_mut() {
                Some(r) => {
                    let rcol = &mut r.col_as_slice_mut(0)[j..];
                    kernel_col(rcol, vx, j, vx, j, vl, 1.0);
                    &*rcol
                }
                None => &kmat.col_as_slice(j)[j..],
            };
            let mult = if recompute { s } else { 1.0 };
            let tcol = &mut t.col_as_slice_mut(0)[j..];
            gc_sum += weights(tcol, pcol, c, mult);
            if !geometry_wanted || j + 1 == n {
                continue;
            }
            let tail = &t.col_as_slice(0)[j + 1..];
            for k in 0..d {
                let xk = vx.col_as_slice(k);
                let gx = gx_raw.as_mut().map(|m| &mut m.col_as_slice_mut(k)[j + 1..]);
                let (sw, sl) = geometry(tail, &xk[j + 1..], xk[j], gx);
                if let Some(gx) = gx_raw.as_mut() {
                    gx[(j, k)] -= sw;
                }
                dl_raw[(0, k)] += sl;
            }
        }
    }
    if let Some(gx_raw) = gx_raw {
        let acc = ctx.acc(x);
        for k in 0..d {
            let sk = inv_sq(vl, k);
            for (o, &v) in acc.col_as_slice_mut(k).iter_mut().zip(gx_raw.col_as_slice(k)) {
                *o -= sk * v;
            }
        }
        ctx.give(gx_raw);
    }
    if wants_l {
        let acc = ctx.acc(l);
        for k in 0..d {
            let lk = vl[(0, k)];
            acc[(0, k)] += dl_raw[(0, k)] / (lk * lk * lk);
        }
    }
    if wants_s {
        ctx.acc(sf2)[(0, 0)] += if recompute { gc_sum } else { gc_sum / s };
    }
    for buf in [Some(panel), Some(t), r, Some(dl_raw)].into_iter().flatten() {
        ctx.give(buf);
    }
}

impl Tape {
    /// The squared-exponential ARD kernel matrix
    /// `K_ij = sf2 exp(-1/2 sum_k (a_ik - b_jk)^2 / l_k^2)` between the rows
    /// of `a` (`n x d`) and `b` (`m x d`), as one node (`n x m`).
    ///
    /// `lengthscales` is a `1 x d` row `l` (natural values, not inverse
    /// squares), `signal_variance` the `1 x 1` `sf2`. Pass the same variable
    /// as `a` and `b` for the Gram matrix `k(X, X)`: it is then computed on
    /// its lower triangle and mirrored, exactly symmetric. Gradients reach
    /// every argument that takes one (formulas in the module docs).
    ///
    /// Errors: [`AdError::ShapeMismatch`] when `a` and `b` have different
    /// numbers of columns, [`AdError::InvalidShape`] for a lengthscale row or
    /// signal variance of the wrong shape, [`AdError::NonFinite`] for a zero
    /// or non-finite lengthscale or a non-finite signal variance.
    ///
    /// ```
    /// use ad_core::Tape;
    /// let mut tape = Tape::new();
    /// let x = tape.constant(faer::mat![[0.0, 1.0], [0.5, -0.2], [1.3, 0.4]]);
    /// let l = tape.param(faer::mat![[0.7, 1.5]]);
    /// let sf2 = tape.param_scalar(2.0);
    /// let k = tape.se_ard_kernel(x, x, l, sf2)?;
    /// assert_eq!(tape.value(k)?[(1, 1)], 2.0);
    /// let s = tape.sum(k)?;
    /// tape.backward(s)?;
    /// assert!(tape.grad(l).is_some());
    /// # Ok::<(), ad_core::AdError>(())
    /// ```
    pub fn se_ard_kernel(&mut self, a: Var, b: Var, lengthscales: Var, signal_variance: Var) -> Result<Var> {
        const OP: &str = "se_ard_kernel";
        let (ia, ib, il, is) = (
            self.idx(a)?,
            self.idx(b)?,
            self.idx(lengthscales)?,
            self.idx(signal_variance)?,
        );
        let (sa, sb, sl, ss) = (
            self.shape_of(ia),
            self.shape_of(ib),
            self.shape_of(il),
            self.shape_of(is),
        );
        if sa.1 != sb.1 {
            return Err(AdError::ShapeMismatch {
                op: OP,
                left: sa,
                right: sb,
            });
        }
        let d = sa.1;
        if sl != (1, d) {
            return Err(AdError::InvalidShape {
                op: OP,
                shape: sl,
                expected: format!("a 1 x {d} row of lengthscales"),
            });
        }
        if ss != (1, 1) {
            return Err(AdError::InvalidShape {
                op: OP,
                shape: ss,
                expected: "a 1 x 1 signal variance".into(),
            });
        }
        if !(0..d).all(|k| inv_sq(&self.values[il], k).is_finite()) {
            return Err(AdError::NonFinite {
                op: OP,
                what: "1 / lengthscale^2 (a lengthscale is zero or not finite)",
            });
        }
        let sf2 = self.values[is][(0, 0)];
        if !sf2.is_finite() {
            return Err(AdError::NonFinite {
                op: OP,
                what: "the signal variance",
            });
        }
        let (n, m) = (sa.0, sb.0);
        let mut out = self.pool.take(n, m);
        {
            let (va, vb, vl) = (&self.values[ia], &self.values[ib], &self.values[il]);
            if ia == ib {
                // A panel of columns of the lower triangle, then its mirror
                // image while it is in cache.
                for jb in (0..n).step_by(PANEL) {
                    let je = (jb + PANEL).min(n);
                    for j in jb..je {
                        kernel_col(&mut out.col_as_slice_mut(j)[j..], va, j, vb, j, vl, sf2);
                    }
                    mirror_panel(&mut out, jb, je);
                }
            } else {
                for j in 0..m {
                    kernel_col(out.col_as_slice_mut(j), va, 0, vb, j, vl, sf2);
                }
            }
        }
        Ok(self.push(
            Op::SeArd {
                a: ia,
                b: ib,
                l: il,
                sf2: is,
            },
            out,
            &[ia, ib, il, is],
        ))
    }
}
