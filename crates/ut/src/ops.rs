//! Fused tape operations of the unscented transform, each one node recorded
//! through [`ad_core::CustomOp`]: the sigma points themselves, the weighted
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

use std::sync::Arc;

use ad_core::{CustomOp, Mat, Tape, Var};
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
/// `h` (`l x k`): the row sums of `d h` without forming it.
fn sub_row_sums_times(mut dst: MatMut<'_, f64>, d: MatRef<'_, f64>, h: MatRef<'_, f64>) {
    let sums: Vec<f64> = (0..d.ncols())
        .map(|l| (0..d.nrows()).map(|i| d[(i, l)]).sum())
        .collect();
    for j in 0..h.ncols() {
        let mut s = 0.0;
        for (l, &sl) in sums.iter().enumerate() {
            s += sl * h[(l, j)];
        }
        dst[(0, j)] -= s;
    }
}

/// Multiplies row `i` of `m` by `w[i]`.
fn scale_rows(m: &mut Mat<f64>, w: &[f64]) {
    for j in 0..m.ncols() {
        for (x, &wi) in m.col_as_slice_mut(j).iter_mut().zip(w) {
            *x *= wi;
        }
    }
}

/// `Y - 1 m`, the centred rows.
fn centred(y: MatRef<'_, f64>, m: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(y.nrows(), y.ncols(), |i, j| y[(i, j)] - m[(0, j)])
}

// ----- sigma points ----------------------------------------------------------

struct SigmaPointsOp {
    spread_sqrt: f64,
}

impl CustomOp for SigmaPointsOp {
    fn name(&self) -> &'static str {
        "ut_sigma_points"
    }

    fn backward(
        &self,
        _inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let n = g.ncols();
        let s = self.spread_sqrt;
        if let Some(gm) = grads[0].as_mut() {
            for j in 0..n {
                let mut acc = 0.0;
                for i in 0..g.nrows() {
                    acc += g[(i, j)];
                }
                gm[(0, j)] += acc;
            }
        }
        if let Some(gl) = grads[1].as_mut() {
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
    let (m, l) = (tape.value(mu)?, tape.value(chol)?);
    let n = m.ncols();
    if m.nrows() != 1 || l.nrows() != n || l.ncols() != n {
        return Err(shape_err(
            "sigma points",
            format!("a 1 x N mean and N x N factor, N = {n}"),
            (l.nrows(), l.ncols()),
        ));
    }
    let out = Mat::from_fn(2 * n + 1, n, |r, j| {
        if r == 0 {
            m[(0, j)]
        } else if r <= n {
            m[(0, j)] + spread_sqrt * l[(j, r - 1)]
        } else {
            m[(0, j)] - spread_sqrt * l[(j, r - 1 - n)]
        }
    });
    Ok(tape.custom(&[mu, chol], out, Box::new(SigmaPointsOp { spread_sqrt }))?)
}

// ----- weighted mean -----------------------------------------------------------

struct WeightedMeanOp {
    w: Arc<[f64]>,
}

impl CustomOp for WeightedMeanOp {
    fn name(&self) -> &'static str {
        "ut_weighted_mean"
    }

    fn backward(
        &self,
        _inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        if let Some(gy) = grads[0].as_mut() {
            for j in 0..gy.ncols() {
                for i in 0..gy.nrows() {
                    gy[(i, j)] += self.w[i] * g[(0, j)];
                }
            }
        }
        Ok(())
    }
}

/// `sum_i w_i y_i`, a `1 x M` row.
pub(crate) fn weighted_mean(tape: &mut Tape, y: Var, w: &Arc<[f64]>) -> Result<Var> {
    let yv = tape.value(y)?;
    check_rows(yv, w.len(), "weighted mean")?;
    let out = Mat::from_fn(1, yv.ncols(), |_, j| (0..yv.nrows()).map(|i| w[i] * yv[(i, j)]).sum());
    Ok(tape.custom(&[y], out, Box::new(WeightedMeanOp { w: w.clone() }))?)
}

fn check_rows(y: MatRef<'_, f64>, n: usize, what: &'static str) -> Result<()> {
    if y.nrows() != n {
        return Err(shape_err(
            what,
            format!("{n} rows (one per sigma point)"),
            (y.nrows(), y.ncols()),
        ));
    }
    Ok(())
}

fn check_row(m: MatRef<'_, f64>, cols: usize, what: &'static str) -> Result<()> {
    if m.nrows() != 1 || m.ncols() != cols {
        return Err(shape_err(what, format!("a 1 x {cols} row"), (m.nrows(), m.ncols())));
    }
    Ok(())
}

// ----- weighted covariance ----------------------------------------------------

struct WeightedCovOp {
    w: Arc<[f64]>,
}

impl CustomOp for WeightedCovOp {
    fn name(&self) -> &'static str {
        "ut_weighted_covariance"
    }

    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let (y, m) = (inputs[0], inputs[1]);
        let k = y.ncols();
        let mut c = centred(y, m);
        for i in 0..c.nrows() {
            for j in 0..k {
                c[(i, j)] *= self.w[i];
            }
        }
        let gs = Mat::from_fn(k, k, |i, j| g[(i, j)] + g[(j, i)]);
        // dY = diag(w) C (G + G^T) accumulated in place; dm = -sum_rows dY
        // = -(sum_rows diag(w) C) (G + G^T).
        if let Some(gy) = grads[0].as_mut() {
            matmul(gy.as_mut(), Accum::Add, c.as_ref(), gs.as_ref(), 1.0, Par::Seq);
        }
        if let Some(gm) = grads[1].as_mut() {
            sub_row_sums_times(gm.as_mut(), c.as_ref(), gs.as_ref());
        }
        Ok(())
    }
}

/// `sum_i w_i (y_i - m)^T (y_i - m)`, `M x M` and exactly symmetric.
pub(crate) fn weighted_cov(tape: &mut Tape, y: Var, m: Var, w: &Arc<[f64]>) -> Result<Var> {
    let (yv, mv) = (tape.value(y)?, tape.value(m)?);
    check_rows(yv, w.len(), "weighted covariance")?;
    check_row(mv, yv.ncols(), "weighted covariance centre")?;
    let k = yv.ncols();
    let c = centred(yv, mv);
    let cw = Mat::from_fn(c.nrows(), k, |i, j| w[i] * c[(i, j)]);
    let mut s = Mat::<f64>::zeros(k, k);
    matmul(s.as_mut(), Accum::Replace, cw.transpose(), c.as_ref(), 1.0, Par::Seq);
    ad_core::linalg::symmetrize_in_place(s.as_mut());
    Ok(tape.custom(&[y, m], s, Box::new(WeightedCovOp { w: w.clone() }))?)
}

// ----- weighted cross-covariance -----------------------------------------------

struct CrossCovOp {
    w: Arc<[f64]>,
}

impl CustomOp for CrossCovOp {
    fn name(&self) -> &'static str {
        "ut_cross_covariance"
    }

    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        // A and B centred, with the weights folded into their rows: dX =
        // diag(w) B G^T and dY = diag(w) A G accumulate in place, and the
        // centres get minus their row sums, (sum_rows diag(w) B) G^T and
        // (sum_rows diag(w) A) G.
        let mut aw = centred(inputs[0], inputs[1]);
        let mut bw = centred(inputs[2], inputs[3]);
        scale_rows(&mut aw, &self.w);
        scale_rows(&mut bw, &self.w);
        if let Some(gx) = grads[0].as_mut() {
            matmul(gx.as_mut(), Accum::Add, bw.as_ref(), g.transpose(), 1.0, Par::Seq);
        }
        if let Some(gmu) = grads[1].as_mut() {
            sub_row_sums_times(gmu.as_mut(), bw.as_ref(), g.transpose());
        }
        if let Some(gy) = grads[2].as_mut() {
            matmul(gy.as_mut(), Accum::Add, aw.as_ref(), g, 1.0, Par::Seq);
        }
        if let Some(gm) = grads[3].as_mut() {
            sub_row_sums_times(gm.as_mut(), aw.as_ref(), g);
        }
        Ok(())
    }
}

/// `sum_i w_i (x_i - mu)^T (y_i - m)`, `N x M`: the cross-covariance
/// `cov(z, y)` of the input and output.
pub(crate) fn weighted_cross_cov(tape: &mut Tape, x: Var, mu: Var, y: Var, m: Var, w: &Arc<[f64]>) -> Result<Var> {
    let (xv, muv, yv, mv) = (tape.value(x)?, tape.value(mu)?, tape.value(y)?, tape.value(m)?);
    check_rows(xv, w.len(), "cross-covariance inputs")?;
    check_rows(yv, w.len(), "cross-covariance outputs")?;
    check_row(muv, xv.ncols(), "cross-covariance input centre")?;
    check_row(mv, yv.ncols(), "cross-covariance output centre")?;
    let a = centred(xv, muv);
    let b = centred(yv, mv);
    let aw = Mat::from_fn(a.nrows(), a.ncols(), |i, j| w[i] * a[(i, j)]);
    let mut c = Mat::<f64>::zeros(a.ncols(), b.ncols());
    matmul(c.as_mut(), Accum::Replace, aw.transpose(), b.as_ref(), 1.0, Par::Seq);
    Ok(tape.custom(&[x, mu, y, m], c, Box::new(CrossCovOp { w: w.clone() }))?)
}

// ----- symmetrised weighted sum ----------------------------------------------

struct SymSumOp {
    coeffs: Vec<f64>,
}

impl CustomOp for SymSumOp {
    fn name(&self) -> &'static str {
        "ut_symmetrised_sum"
    }

    fn backward(
        &self,
        _inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let n = g.nrows();
        for (k, slot) in grads.iter_mut().enumerate() {
            if let Some(ga) = slot.as_mut() {
                let c = 0.5 * self.coeffs[k];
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
    let mut out = Mat::<f64>::zeros(n, n);
    for &(v, coeff) in terms {
        let a = tape.value(v)?;
        if a.nrows() != n || a.ncols() != n {
            return Err(shape_err(
                "symmetrised sum",
                format!("{n} x {n} terms"),
                (a.nrows(), a.ncols()),
            ));
        }
        add_into(out.as_mut(), a, coeff);
    }
    ad_core::linalg::symmetrize_in_place(out.as_mut());
    let vars: Vec<Var> = terms.iter().map(|t| t.0).collect();
    let coeffs = terms.iter().map(|t| t.1).collect();
    Ok(tape.custom(&vars, out, Box::new(SymSumOp { coeffs }))?)
}

/// `(A + A^T) / 2` as one node.
pub fn symmetrize(tape: &mut Tape, a: Var) -> Result<Var> {
    sym_sum(tape, &[(a, 1.0)])
}
