//! Fused tape operations of the unscented transform, each one node recorded
//! through [`ad_core::CustomOp`] (zero-sized ops; weights and coefficients
//! are saved on the node, temporaries come from the tape's pool): the sigma points themselves, the weighted
//! mean, the weighted covariance (exactly symmetric), the weighted
//! cross-covariance and a symmetrised weighted sum.
//!
//! Notation: `Y` is `n x M` with one transformed sigma point a row, `w` the
//! `n` weights, `c_i = y_i - m` the centred rows. Gradients (cotangent `G`
//! of the output):
//!
//! - sigma points `X = 1 mu + s [0; L^T; -L^T]`: `d mu = sum_rows G`,
//!   `dL_ji = s (G_{1+i, j} - G_{1+N+i, j})`;
//! - mean `m = w^T Y`: `dY_i = w_i G`;
//! - covariance `S = sum_i w_i c_i^T c_i`: `dY = diag(w) C (G + G^T)`,
//!   `dm = -sum_rows dY`;
//! - cross-covariance `C = sum_i w_i a_i^T b_i` with `a_i = x_i - mu`,
//!   `b_i = y_i - m`: `dA = diag(w) B G^T`, `dB = diag(w) A G`, and the
//!   centres get minus the row sums;
//! - symmetrised sum `sym(sum_k c_k A_k)`: `dA_k = c_k (G + G^T) / 2`.

use ad_core::{CustomBackward, CustomForward, CustomOp, Mat, Tape, Var};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use crate::error::{Result, UtError};

fn shape_err(what: &'static str, expected: String, got: (usize, usize)) -> UtError {
    UtError::Shape { what, expected, got }
}

fn add_into(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>, c: f64) {
    for j in 0..dst.ncols() {
        for i in 0..dst.nrows() {
            dst[(i, j)] += c * src[(i, j)];
        }
    }
}

/// Subtracts `(sum_rows d) h` from `dst` (`1 x k`), for `d` (`n x l`) and
/// `h` (`l x k`): the row sums of `d h` without forming it (`sums` holds
/// `l` entries of workspace).
fn sub_row_sums_times(mut dst: MatMut<'_, f64>, d: MatRef<'_, f64>, h: MatRef<'_, f64>, sums: &mut [f64]) {
    for (l, sl) in sums.iter_mut().enumerate() {
        *sl = (0..d.nrows()).map(|i| d[(i, l)]).sum();
    }
    for j in 0..h.ncols() {
        let mut s = 0.0;
        for (l, &sl) in sums.iter().enumerate() {
            s += sl * h[(l, j)];
        }
        dst[(0, j)] -= s;
    }
}

/// `out = diag(w) (Y - 1 m)`, the weighted centred rows (`w = None`: plain).
fn centred_into(out: &mut Mat<f64>, y: MatRef<'_, f64>, m: MatRef<'_, f64>, w: Option<&[f64]>) {
    for j in 0..y.ncols() {
        for i in 0..y.nrows() {
            let c = y[(i, j)] - m[(0, j)];
            out[(i, j)] = w.map_or(c, |w| w[i] * c);
        }
    }
}

/// The weights saved on a node, as a slice.
fn weights(saved: &[Mat<f64>]) -> ad_core::Result<&[f64]> {
    saved
        .first()
        .map(|w| w.col_as_slice(0))
        .ok_or(ad_core::AdError::LengthMismatch {
            what: "saved weights of a UT node",
            expected: 1,
            got: 0,
        })
}

/// Saves the weights `w` on the node being recorded (an `n x 1` column).
fn save_weights(f: &mut CustomForward<'_>, w: &[f64]) {
    let mut m = f.take(w.len(), 1);
    m.col_as_slice_mut(0).copy_from_slice(w);
    f.save(m);
}

// ----- sigma points ----------------------------------------------------------

/// Saves `[s]`, the spread `sqrt(N + lambda)`.
struct SigmaPointsOp;

impl CustomOp for SigmaPointsOp {
    fn name(&self) -> &'static str {
        "ut_sigma_points"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let g = ctx.grad_output();
        let n = g.ncols();
        let s = weights(saved)?[0];
        if let Some(mut gm) = ctx.grad(0) {
            for j in 0..n {
                let mut acc = 0.0;
                for i in 0..g.nrows() {
                    acc += g[(i, j)];
                }
                gm[(0, j)] += acc;
            }
        }
        if let Some(mut gl) = ctx.grad(1) {
            // Every entry: the factor may be a turned square root `L R`,
            // not triangular (the Cholesky backward reads its triangle).
            for i in 0..n {
                for j in 0..n {
                    gl[(j, i)] += s * (g[(1 + i, j)] - g[(1 + n + i, j)]);
                }
            }
        }
        Ok(())
    }
}

/// The `(2N + 1) x N` sigma-point matrix with rows `mu`, `mu + s L[:, i]^T`,
/// `mu - s L[:, i]^T` (`s = sqrt(N + lambda)`, `L` any square root of the
/// covariance: its Cholesky factor, or that turned).
pub(crate) fn sigma_points(tape: &mut Tape, mu: Var, chol: Var, spread_sqrt: f64) -> Result<Var> {
    let (ms, ls) = (tape.shape(mu)?, tape.shape(chol)?);
    let n = ms.1;
    if ms.0 != 1 || ls != (n, n) {
        return Err(shape_err(
            "sigma points",
            format!("a 1 x N mean and N x N factor, N = {n}"),
            ls,
        ));
    }
    tape.custom(SigmaPointsOp, [mu, chol], |f| {
        let (m, l) = (f.input(0), f.input(1));
        let mut out = f.take(2 * n + 1, n);
        for j in 0..n {
            out[(0, j)] = m[(0, j)];
            for r in 0..n {
                out[(1 + r, j)] = m[(0, j)] + spread_sqrt * l[(j, r)];
                out[(1 + n + r, j)] = m[(0, j)] - spread_sqrt * l[(j, r)];
            }
        }
        f.save_scalars(&[spread_sqrt]);
        Ok(out)
    })
}

// ----- weighted mean -----------------------------------------------------------

/// Saves the weights `w` (`n x 1`).
struct WeightedMeanOp;

impl CustomOp for WeightedMeanOp {
    fn name(&self) -> &'static str {
        "ut_weighted_mean"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (w, g) = (weights(saved)?, ctx.grad_output());
        if let Some(mut gy) = ctx.grad(0) {
            for j in 0..gy.ncols() {
                for i in 0..gy.nrows() {
                    gy[(i, j)] += w[i] * g[(0, j)];
                }
            }
        }
        Ok(())
    }
}

/// `sum_i w_i y_i`, a `1 x M` row.
pub(crate) fn weighted_mean(tape: &mut Tape, y: Var, w: &[f64]) -> Result<Var> {
    let (rows, cols) = tape.shape(y)?;
    check_rows((rows, cols), w.len(), "weighted mean")?;
    tape.custom(WeightedMeanOp, [y], |f| {
        let yv = f.input(0);
        let mut out = f.take(1, cols);
        for j in 0..cols {
            out[(0, j)] = (0..rows).map(|i| w[i] * yv[(i, j)]).sum();
        }
        save_weights(f, w);
        Ok(out)
    })
}

fn check_rows(shape: (usize, usize), n: usize, what: &'static str) -> Result<()> {
    if shape.0 != n {
        return Err(shape_err(what, format!("{n} rows (one per sigma point)"), shape));
    }
    Ok(())
}

fn check_row(shape: (usize, usize), cols: usize, what: &'static str) -> Result<()> {
    if shape != (1, cols) {
        return Err(shape_err(what, format!("a 1 x {cols} row"), shape));
    }
    Ok(())
}

// ----- weighted covariance ----------------------------------------------------

/// Saves the weights `w` (`n x 1`).
struct WeightedCovOp;

impl CustomOp for WeightedCovOp {
    fn name(&self) -> &'static str {
        "ut_weighted_covariance"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (y, m, g) = (ctx.input(0), ctx.input(1), ctx.grad_output());
        let w = weights(saved)?;
        let k = y.ncols();
        let mut c = ctx.take(y.nrows(), k);
        centred_into(&mut c, y, m, Some(w));
        let mut gs = ctx.take(k, k);
        for j in 0..k {
            for i in 0..k {
                gs[(i, j)] = g[(i, j)] + g[(j, i)];
            }
        }
        // dY = diag(w) C (G + G^T) accumulated in place; dm = -sum_rows dY
        // = -(sum_rows diag(w) C) (G + G^T).
        if let Some(gy) = ctx.grad(0) {
            matmul(gy, Accum::Add, c.as_ref(), gs.as_ref(), 1.0, Par::Seq);
        }
        let mut sums = ctx.take(k, 1);
        if let Some(gm) = ctx.grad(1) {
            sub_row_sums_times(gm, c.as_ref(), gs.as_ref(), sums.col_as_slice_mut(0));
        }
        for t in [c, gs, sums] {
            ctx.give(t);
        }
        Ok(())
    }
}

/// `sum_i w_i (y_i - m)^T (y_i - m)`, `M x M` and exactly symmetric.
pub(crate) fn weighted_cov(tape: &mut Tape, y: Var, m: Var, w: &[f64]) -> Result<Var> {
    let (ys, ms) = (tape.shape(y)?, tape.shape(m)?);
    check_rows(ys, w.len(), "weighted covariance")?;
    check_row(ms, ys.1, "weighted covariance centre")?;
    tape.custom(WeightedCovOp, [y, m], |f| {
        let k = ys.1;
        let (mut c, mut cw) = (f.take(ys.0, k), f.take(ys.0, k));
        centred_into(&mut c, f.input(0), f.input(1), None);
        centred_into(&mut cw, f.input(0), f.input(1), Some(w));
        let mut s = f.take(k, k);
        matmul(s.as_mut(), Accum::Replace, cw.transpose(), c.as_ref(), 1.0, Par::Seq);
        ad_core::linalg::symmetrize_in_place(s.as_mut());
        f.give(c);
        f.give(cw);
        save_weights(f, w);
        Ok(s)
    })
}

// ----- weighted cross-covariance -----------------------------------------------

/// Saves the weights `w` (`n x 1`).
struct CrossCovOp;

impl CustomOp for CrossCovOp {
    fn name(&self) -> &'static str {
        "ut_cross_covariance"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        // A and B centred, with the weights folded into their rows: dX =
        // diag(w) B G^T and dY = diag(w) A G accumulate in place, and the
        // centres get minus their row sums, (sum_rows diag(w) B) G^T and
        // (sum_rows diag(w) A) G.
        let w = weights(saved)?;
        let (x, mu, y, m, g) = (
            ctx.input(0),
            ctx.input(1),
            ctx.input(2),
            ctx.input(3),
            ctx.grad_output(),
        );
        let mut aw = ctx.take(x.nrows(), x.ncols());
        let mut bw = ctx.take(y.nrows(), y.ncols());
        centred_into(&mut aw, x, mu, Some(w));
        centred_into(&mut bw, y, m, Some(w));
        let mut sums = ctx.take(x.ncols().max(y.ncols()), 1);
        if let Some(gx) = ctx.grad(0) {
            matmul(gx, Accum::Add, bw.as_ref(), g.transpose(), 1.0, Par::Seq);
        }
        if let Some(gmu) = ctx.grad(1) {
            sub_row_sums_times(
                gmu,
                bw.as_ref(),
                g.transpose(),
                &mut sums.col_as_slice_mut(0)[..y.ncols()],
            );
        }
        if let Some(gy) = ctx.grad(2) {
            matmul(gy, Accum::Add, aw.as_ref(), g, 1.0, Par::Seq);
        }
        if let Some(gm) = ctx.grad(3) {
            sub_row_sums_times(gm, aw.as_ref(), g, &mut sums.col_as_slice_mut(0)[..x.ncols()]);
        }
        for t in [aw, bw, sums] {
            ctx.give(t);
        }
        Ok(())
    }
}

/// `sum_i w_i (x_i - mu)^T (y_i - m)`, `N x M`: the cross-covariance
/// `cov(z, y)` of the input and output.
pub(crate) fn weighted_cross_cov(tape: &mut Tape, x: Var, mu: Var, y: Var, m: Var, w: &[f64]) -> Result<Var> {
    let (xs, mus, ys, ms) = (tape.shape(x)?, tape.shape(mu)?, tape.shape(y)?, tape.shape(m)?);
    check_rows(xs, w.len(), "cross-covariance inputs")?;
    check_rows(ys, w.len(), "cross-covariance outputs")?;
    check_row(mus, xs.1, "cross-covariance input centre")?;
    check_row(ms, ys.1, "cross-covariance output centre")?;
    tape.custom(CrossCovOp, [x, mu, y, m], |f| {
        let (mut aw, mut b) = (f.take(xs.0, xs.1), f.take(ys.0, ys.1));
        centred_into(&mut aw, f.input(0), f.input(1), Some(w));
        centred_into(&mut b, f.input(2), f.input(3), None);
        let mut c = f.take(xs.1, ys.1);
        matmul(c.as_mut(), Accum::Replace, aw.transpose(), b.as_ref(), 1.0, Par::Seq);
        f.give(aw);
        f.give(b);
        save_weights(f, w);
        Ok(c)
    })
}

// ----- symmetrised weighted sum ----------------------------------------------

/// Saves the coefficients `c_k` (`K x 1`).
struct SymSumOp;

impl CustomOp for SymSumOp {
    fn name(&self) -> &'static str {
        "ut_symmetrised_sum"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (coeffs, g) = (weights(saved)?, ctx.grad_output());
        let n = g.nrows();
        for (k, &ck) in coeffs.iter().enumerate() {
            if let Some(mut ga) = ctx.grad(k) {
                let c = 0.5 * ck;
                for j in 0..n {
                    for i in 0..n {
                        ga[(i, j)] += c * (g[(i, j)] + g[(j, i)]);
                    }
                }
            }
        }
        Ok(())
    }
}

/// `sym(sum_k c_k A_k)` with `sym(A) = (A + A^T) / 2`, for square matrices of
/// one size: one node, exactly symmetric.
pub fn sym_sum(tape: &mut Tape, terms: &[(Var, f64)]) -> Result<Var> {
    let Some(&(first, _)) = terms.first() else {
        return Err(shape_err("symmetrised sum", "at least one term".into(), (0, 0)));
    };
    let (n, c) = tape.shape(first)?;
    if n != c {
        return Err(shape_err("symmetrised sum", "square matrices".into(), (n, c)));
    }
    for &(v, _) in terms {
        let s = tape.shape(v)?;
        if s != (n, n) {
            return Err(shape_err("symmetrised sum", format!("{n} x {n} terms"), s));
        }
    }
    tape.custom(SymSumOp, terms.iter().map(|t| t.0), |f| {
        let mut out = f.take_zeroed(n, n);
        for (k, &(_, coeff)) in terms.iter().enumerate() {
            add_into(out.as_mut(), f.input(k), coeff);
        }
        ad_core::linalg::symmetrize_in_place(out.as_mut());
        let mut coeffs = f.take(terms.len(), 1);
        for (c, t) in coeffs.col_as_slice_mut(0).iter_mut().zip(terms) {
            *c = t.1;
        }
        f.save(coeffs);
        Ok(out)
    })
}

/// `(A + A^T) / 2` as one node.
pub fn symmetrize(tape: &mut Tape, a: Var) -> Result<Var> {
    sym_sum(tape, &[(a, 1.0)])
}
