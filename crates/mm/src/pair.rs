//! The fused covariance kernel of moment matching: one tape node per output
//! pair `(a, b)` that builds PILCO's `n x n` matrix `Q` block by block and
//! contracts it at once, so `Q` is never stored.
//!
//! # What it computes
//!
//! With `A = A_a` (`n_a x E`, rows `a_i = Lambda_a^-1 nu_i`), `B = A_b`
//! (`n_b x E`, rows `b_j`), `k_a`, `k_b` (columns, `k_ai = -1/2
//! nu_i^T Lambda_a^-1 nu_i`), `M` (`E x E`, its symmetric part
//! `Ms = (M + M^T) / 2` is used) and weights `beta_a`, `beta_b`:
//!
//! ```text
//! l_ij = k_ai + k_bj + 1/2 (a_i + b_j)^T Ms (a_i + b_j)
//! s    = sum_ij beta_ai beta_bj exp(l_ij)                      (pair_sum)
//! ```
//!
//! With `M = R_ab^-1 Sigma` this is `beta_a^T Q beta_b` of SPEC 6 up to the
//! constant factor `sf2_a sf2_b |R_ab|^-1/2`, which the caller applies. For
//! the diagonal pair (`a = b`, `B = A`, [`pair_sum_sym`]) the matrix is
//! symmetric; only its lower triangle is computed and the optional
//! constant `K = Ky_a^-1` enters the weights:
//!
//! ```text
//! s = sum_{i >= j} c_ij (beta_i beta_j - K_ij) exp(l_ij),   c_ii = 1, c_ij = 2 (i > j)
//! ```
//!
//! which is `beta^T Q beta - tr(Ky^-1 Q)` for symmetric `K` (the variance
//! term of SPEC 6).
//!
//! The exponent is evaluated as `u_i + v_j + (A Ms)_i . b_j` with
//! `u_i = k_ai + 1/2 a_i^T Ms a_i`, `v_j = k_bj + 1/2 b_j^T Ms b_j`, one
//! column of `Q` at a time in a buffer of `n` values (cache resident), and
//! exponentiated by the vectorised [`crate::exp`] kernel.
//!
//! # Gradient (derived here, checked against finite differences in the tests)
//!
//! With the cotangent `g` of `s` and `G_ij = g beta_ai beta_bj exp(l_ij)`,
//! `r = G 1`, `c = G^T 1`, `dl_ij / da_i = Ms (a_i + b_j)`,
//! `dl_ij / db_j = Ms (a_i + b_j)`, `dl_ij / dMs = 1/2 (a_i + b_j)(a_i + b_j)^T`:
//!
//! ```text
//! X = diag(r) A + G B,     Y = diag(c) B + G^T A
//! dA = X Ms,   dB = Y Ms,   dk_a = r,   dk_b = c
//! dMs = 1/2 (A^T X + B^T Y),   dM = (dMs + dMs^T) / 2
//! dbeta_a = g E beta_b,   dbeta_b = g E^T beta_a,   E_ij = exp(l_ij)
//! ```
//!
//! For the symmetric form `H_ij = g c_ij (beta_i beta_j - K_ij) E_ij`
//! (`i >= j`), `S = H + H^T`, `q = S 1`: `X = diag(q) A + S A`, `dA = X Ms`,
//! `dk = q`, `dMs = 1/2 A^T X`, `dbeta = g (C + C^T) beta` with
//! `C_ij = c_ij E_ij` (lower). Nothing is stored between the passes: the
//! backward pass recomputes each column of `E` (memory stays `O(n E)` per
//! node however long the horizon), which costs one more forward pass.

use std::sync::Arc;

use ad_core::{CustomOp, Mat, Tape, Var};
use faer::linalg::matmul::matmul;
use faer::traits::pulp;
use faer::{Accum, MatMut, MatRef, Par};

use crate::error::{MmError, Result};
use crate::exp::exp;

/// `Ms = (M + M^T) / 2`.
fn sym_part(m: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| 0.5 * (m[(i, j)] + m[(j, i)]))
}

/// Quantities shared by the forward and the backward pass.
struct Prep {
    ms: Mat<f64>,
    /// `A Ms`, `n_a x E`.
    am: Mat<f64>,
    /// `u_i = k_ai + 1/2 a_i^T Ms a_i`.
    u: Vec<f64>,
    /// `B` row-major (`n_b x E`), so row `j` is a slice.
    b_rows: Vec<f64>,
    /// `v_j = k_bj + 1/2 b_j^T Ms b_j` (the same as `u` for the symmetric form).
    v: Vec<f64>,
}

fn quad_rows(x: MatRef<'_, f64>, xm: &Mat<f64>, k: MatRef<'_, f64>) -> Vec<f64> {
    (0..x.nrows())
        .map(|i| {
            let mut s = 0.0;
            for c in 0..x.ncols() {
                s += x[(i, c)] * xm[(i, c)];
            }
            k[(i, 0)] + 0.5 * s
        })
        .collect()
}

fn times(x: MatRef<'_, f64>, m: &Mat<f64>) -> Mat<f64> {
    let mut out = Mat::zeros(x.nrows(), m.ncols());
    matmul(out.as_mut(), Accum::Replace, x, m.as_ref(), 1.0, Par::Seq);
    out
}

impl Prep {
    fn new(
        a: MatRef<'_, f64>,
        k_a: MatRef<'_, f64>,
        b: Option<(MatRef<'_, f64>, MatRef<'_, f64>)>,
        m: MatRef<'_, f64>,
    ) -> Self {
        let ms = sym_part(m);
        let am = times(a, &ms);
        let u = quad_rows(a, &am, k_a);
        let (b, v) = match b {
            Some((b, k_b)) => {
                let bm = times(b, &ms);
                (b, quad_rows(b, &bm, k_b))
            }
            None => (a, u.clone()),
        };
        let e = b.ncols();
        let mut b_rows = vec![0.0; b.nrows() * e];
        for j in 0..b.nrows() {
            for c in 0..e {
                b_rows[j * e + c] = b[(j, c)];
            }
        }
        Self { ms, am, u, b_rows, v }
    }

    fn dim(&self) -> usize {
        self.ms.nrows()
    }

    /// Fills `col[i - i0] = exp(l_ij)` for `i = i0..n_a`.
    #[inline(always)]
    fn column(&self, j: usize, i0: usize, col: &mut [f64]) {
        let e = self.dim();
        let vj = self.v[j];
        let bj = &self.b_rows[j * e..(j + 1) * e];
        for (c, &ui) in col.iter_mut().zip(&self.u[i0..]) {
            *c = ui + vj;
        }
        for (k, &bjk) in bj.iter().enumerate() {
            let amk = &self.am.col_as_slice(k)[i0..];
            for (c, &x) in col.iter_mut().zip(amk) {
                *c += x * bjk;
            }
        }
        for c in col.iter_mut() {
            *c = exp(*c);
        }
    }
}

#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    // Four partial sums: vectorises and shortens the dependency chain.
    let mut acc = [0.0f64; 4];
    let (ca, ra) = a.as_chunks::<4>();
    let (cb, rb) = b.as_chunks::<4>();
    for (x, y) in ca.iter().zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline(always)]
fn axpy(y: &mut [f64], alpha: f64, x: &[f64]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

fn col_vec(m: MatRef<'_, f64>) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, 0)]).collect()
}

fn owned(m: MatRef<'_, f64>) -> Mat<f64> {
    m.to_owned()
}

/// Adds `X Ms` to `dst`.
fn add_times(dst: &mut MatMut<'_, f64>, x: &Mat<f64>, ms: &Mat<f64>) {
    matmul(dst.as_mut(), Accum::Add, x.as_ref(), ms.as_ref(), 1.0, Par::Seq);
}

/// Adds `(Y + Y^T) / 2` to `dst`.
fn add_sym(dst: &mut MatMut<'_, f64>, y: &Mat<f64>) {
    for j in 0..y.ncols() {
        for i in 0..y.nrows() {
            dst[(i, j)] += 0.5 * (y[(i, j)] + y[(j, i)]);
        }
    }
}

/// `diag(w) X + G`, in place of `g`.
fn scale_rows_add(g: &mut Mat<f64>, w: &[f64], x: &Mat<f64>) {
    for c in 0..x.ncols() {
        let gc = g.col_as_slice_mut(c);
        let xc = x.col_as_slice(c);
        for i in 0..xc.len() {
            gc[i] += w[i] * xc[i];
        }
    }
}

// ----- the general pair ----------------------------------------------------------

struct PairOp;

fn forward_pair(prep: &Prep, beta_a: &[f64], beta_b: &[f64]) -> f64 {
    let (na, nb) = (prep.u.len(), prep.v.len());
    pulp::Arch::new().dispatch(
        #[inline(always)]
        || {
            let mut col = vec![0.0; na];
            let mut s = 0.0;
            for j in 0..nb {
                prep.column(j, 0, &mut col);
                s += beta_b[j] * dot(&col, beta_a);
            }
            s
        },
    )
}

impl CustomOp for PairOp {
    fn name(&self) -> &'static str {
        "mm_pair_sum"
    }

    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        grad_output: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let [a, b, k_a, k_b, m, beta_a, beta_b] = inputs else {
            unreachable!("mm_pair_sum has seven inputs")
        };
        let g = grad_output[(0, 0)];
        let prep = Prep::new(*a, *k_a, Some((*b, *k_b)), *m);
        let (na, nb, e) = (a.nrows(), b.nrows(), a.ncols());
        let (beta_a, beta_b) = (col_vec(*beta_a), col_vec(*beta_b));
        let (a, b) = (owned(*a), owned(*b));
        let mut r = vec![0.0; na];
        let mut c = vec![0.0; nb];
        let mut gb = Mat::<f64>::zeros(na, e);
        let mut gta = Mat::<f64>::zeros(nb, e);
        let mut dbeta_a = vec![0.0; na];
        let mut dbeta_b = vec![0.0; nb];
        pulp::Arch::new().dispatch(
            #[inline(always)]
            || {
                let mut col = vec![0.0; na];
                let mut h = vec![0.0; na];
                for j in 0..nb {
                    prep.column(j, 0, &mut col);
                    let gbj = g * beta_b[j];
                    for i in 0..na {
                        h[i] = gbj * beta_a[i] * col[i];
                    }
                    axpy(&mut r, 1.0, &h);
                    c[j] = h.iter().sum();
                    for k in 0..e {
                        axpy(gb.col_as_slice_mut(k), b[(j, k)], &h);
                        gta[(j, k)] = dot(&h, a.col_as_slice(k));
                    }
                    axpy(&mut dbeta_a, gbj, &col);
                    dbeta_b[j] = g * dot(&col, &beta_a);
                }
            },
        );
        // X = diag(r) A + G B, Y = diag(c) B + G^T A.
        let mut x = gb;
        scale_rows_add(&mut x, &r, &a);
        let mut y = gta;
        scale_rows_add(&mut y, &c, &b);
        if let Some(ga) = grads[0].as_mut() {
            add_times(ga, &x, &prep.ms);
        }
        if let Some(gbv) = grads[1].as_mut() {
            add_times(gbv, &y, &prep.ms);
        }
        if let Some(gk) = grads[2].as_mut() {
            for i in 0..na {
                gk[(i, 0)] += r[i];
            }
        }
        if let Some(gk) = grads[3].as_mut() {
            for j in 0..nb {
                gk[(j, 0)] += c[j];
            }
        }
        if let Some(gm) = grads[4].as_mut() {
            // dMs = 1/2 (A^T X + B^T Y); symmetrised for Ms = sym(M).
            let mut dms = Mat::<f64>::zeros(e, e);
            matmul(
                dms.as_mut(),
                Accum::Replace,
                a.as_ref().transpose(),
                x.as_ref(),
                0.5,
                Par::Seq,
            );
            matmul(
                dms.as_mut(),
                Accum::Add,
                b.as_ref().transpose(),
                y.as_ref(),
                0.5,
                Par::Seq,
            );
            add_sym(gm, &dms);
        }
        if let Some(gba) = grads[5].as_mut() {
            for i in 0..na {
                gba[(i, 0)] += dbeta_a[i];
            }
        }
        if let Some(gbb) = grads[6].as_mut() {
            for j in 0..nb {
                gbb[(j, 0)] += dbeta_b[j];
            }
        }
        Ok(())
    }
}

fn check(tape: &Tape, v: Var, what: &'static str, shape: (usize, usize)) -> Result<()> {
    let got = tape.shape(v)?;
    if got != shape {
        return Err(MmError::shape(what, format!("{} x {}", shape.0, shape.1), got));
    }
    Ok(())
}

/// `s = sum_ij beta_ai beta_bj exp(k_ai + k_bj + 1/2 (a_i + b_j)^T Ms (a_i + b_j))`
/// as one node (module docs): `a` is `n_a x E`, `b` is `n_b x E`, `k_a`,
/// `beta_a` are `n_a x 1`, `k_b`, `beta_b` are `n_b x 1`, `m` is `E x E`.
pub(crate) fn pair_sum(
    tape: &mut Tape,
    a: Var,
    b: Var,
    k_a: Var,
    k_b: Var,
    m: Var,
    beta_a: Var,
    beta_b: Var,
) -> Result<Var> {
    let (na, e) = tape.shape(a)?;
    let nb = tape.shape(b)?.0;
    check(tape, b, "pair kernel: second scaled input", (nb, e))?;
    check(tape, k_a, "pair kernel: first log-kernel column", (na, 1))?;
    check(tape, k_b, "pair kernel: second log-kernel column", (nb, 1))?;
    check(tape, m, "pair kernel: R^-1 Sigma", (e, e))?;
    check(tape, beta_a, "pair kernel: first weights", (na, 1))?;
    check(tape, beta_b, "pair kernel: second weights", (nb, 1))?;
    let prep = Prep::new(
        tape.value(a)?,
        tape.value(k_a)?,
        Some((tape.value(b)?, tape.value(k_b)?)),
        tape.value(m)?,
    );
    let s = forward_pair(&prep, &col_vec(tape.value(beta_a)?), &col_vec(tape.value(beta_b)?));
    let out = Mat::from_fn(1, 1, |_, _| s);
    Ok(tape.custom(&[a, b, k_a, k_b, m, beta_a, beta_b], out, Box::new(PairOp))?)
}

// ----- the symmetric (diagonal) pair ---------------------------------------------------

struct PairSymOp {
    ky_inv: Option<Arc<Mat<f64>>>,
}

/// `w_i = beta_i beta_j - K_ij` for `i = j..n` into `w`.
#[inline(always)]
fn sym_weights(w: &mut [f64], beta: &[f64], j: usize, k: Option<&Mat<f64>>) {
    let bj = beta[j];
    for (wi, &bi) in w.iter_mut().zip(&beta[j..]) {
        *wi = bi * bj;
    }
    if let Some(k) = k {
        for (wi, &kij) in w.iter_mut().zip(&k.col_as_slice(j)[j..]) {
            *wi -= kij;
        }
    }
}

fn forward_sym(prep: &Prep, beta: &[f64], k: Option<&Mat<f64>>) -> f64 {
    let n = prep.u.len();
    pulp::Arch::new().dispatch(
        #[inline(always)]
        || {
            let mut col = vec![0.0; n];
            let mut w = vec![0.0; n];
            let mut s = 0.0;
            for j in 0..n {
                let len = n - j;
                prep.column(j, j, &mut col[..len]);
                sym_weights(&mut w[..len], beta, j, k);
                let diag = w[0] * col[0];
                let off = dot(&col[1..len], &w[1..len]);
                s += diag + 2.0 * off;
            }
            s
        },
    )
}

impl CustomOp for PairSymOp {
    fn name(&self) -> &'static str {
        "mm_pair_sum_sym"
    }

    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        grad_output: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let [a, k, m, beta] = inputs else {
            unreachable!("mm_pair_sum_sym has four inputs")
        };
        let g = grad_output[(0, 0)];
        let prep = Prep::new(*a, *k, None, *m);
        let (n, e) = (a.nrows(), a.ncols());
        let beta = col_vec(*beta);
        let a = owned(*a);
        let kinv = self.ky_inv.as_deref();
        let mut q = vec![0.0; n];
        let mut sa = Mat::<f64>::zeros(n, e);
        let mut dbeta = vec![0.0; n];
        pulp::Arch::new().dispatch(
            #[inline(always)]
            || {
                let mut col = vec![0.0; n];
                let mut w = vec![0.0; n];
                let mut h = vec![0.0; n];
                for j in 0..n {
                    let len = n - j;
                    let (col, w, h) = (&mut col[..len], &mut w[..len], &mut h[..len]);
                    prep.column(j, j, col);
                    sym_weights(w, &beta, j, kinv);
                    // c_ij = 2 below the diagonal, 1 on it.
                    for i in 0..len {
                        h[i] = 2.0 * g * w[i] * col[i];
                        col[i] *= 2.0;
                    }
                    h[0] *= 0.5;
                    col[0] *= 0.5;
                    axpy(&mut q[j..], 1.0, h);
                    q[j] += h.iter().sum::<f64>();
                    for c in 0..e {
                        let ac = a.col_as_slice(c);
                        let s = dot(h, &ac[j..]);
                        axpy(&mut sa.col_as_slice_mut(c)[j..], ac[j], h);
                        sa[(j, c)] += s;
                    }
                    let bj = beta[j];
                    axpy(&mut dbeta[j..], g * bj, col);
                    dbeta[j] += g * dot(col, &beta[j..]);
                }
            },
        );
        let mut x = sa;
        scale_rows_add(&mut x, &q, &a);
        if let Some(ga) = grads[0].as_mut() {
            add_times(ga, &x, &prep.ms);
        }
        if let Some(gk) = grads[1].as_mut() {
            for i in 0..n {
                gk[(i, 0)] += q[i];
            }
        }
        if let Some(gm) = grads[2].as_mut() {
            let mut dms = Mat::<f64>::zeros(e, e);
            matmul(
                dms.as_mut(),
                Accum::Replace,
                a.as_ref().transpose(),
                x.as_ref(),
                0.5,
                Par::Seq,
            );
            add_sym(gm, &dms);
        }
        if let Some(gb) = grads[3].as_mut() {
            for i in 0..n {
                gb[(i, 0)] += dbeta[i];
            }
        }
        Ok(())
    }
}

/// The symmetric form (module docs) as one node: `a` is `n x E`, `k` and
/// `beta` are `n x 1`, `m` is `E x E`, and `ky_inv` (if any) a symmetric
/// `n x n` constant whose entries are subtracted from the weights.
pub(crate) fn pair_sum_sym(
    tape: &mut Tape,
    a: Var,
    k: Var,
    m: Var,
    beta: Var,
    ky_inv: Option<Arc<Mat<f64>>>,
) -> Result<Var> {
    let (n, e) = tape.shape(a)?;
    check(tape, k, "pair kernel: log-kernel column", (n, 1))?;
    check(tape, m, "pair kernel: R^-1 Sigma", (e, e))?;
    check(tape, beta, "pair kernel: weights", (n, 1))?;
    if let Some(kinv) = &ky_inv
        && (kinv.nrows(), kinv.ncols()) != (n, n)
    {
        return Err(MmError::shape(
            "pair kernel: Ky^-1",
            format!("{n} x {n}"),
            (kinv.nrows(), kinv.ncols()),
        ));
    }
    let prep = Prep::new(tape.value(a)?, tape.value(k)?, None, tape.value(m)?);
    let s = forward_sym(&prep, &col_vec(tape.value(beta)?), ky_inv.as_deref());
    let out = Mat::from_fn(1, 1, |_, _| s);
    Ok(tape.custom(&[a, k, m, beta], out, Box::new(PairSymOp { ky_inv }))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The direct O(n^2 E) formula.
    fn naive(
        a: &Mat<f64>,
        b: &Mat<f64>,
        ka: &Mat<f64>,
        kb: &Mat<f64>,
        m: &Mat<f64>,
        wa: &Mat<f64>,
        wb: &Mat<f64>,
        kinv: Option<&Mat<f64>>,
    ) -> f64 {
        let ms = sym_part(m.as_ref());
        let mut s = 0.0;
        for i in 0..a.nrows() {
            for j in 0..b.nrows() {
                let z: Vec<f64> = (0..a.ncols()).map(|c| a[(i, c)] + b[(j, c)]).collect();
                let mut quad = 0.0;
                for p in 0..z.len() {
                    for q in 0..z.len() {
                        quad += z[p] * ms[(p, q)] * z[q];
                    }
                }
                let w = wa[(i, 0)] * wb[(j, 0)] - kinv.map_or(0.0, |k| k[(i, j)]);
                s += w * (ka[(i, 0)] + kb[(j, 0)] + 0.5 * quad).exp();
            }
        }
        s
    }

    fn mat(rows: usize, cols: usize, seed: u64, scale: f64) -> Mat<f64> {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        Mat::from_fn(rows, cols, |_, _| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            scale * (2.0 * ((s >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
        })
    }

    #[test]
    fn forward_matches_the_direct_sum() {
        let (na, nb, e) = (7, 5, 3);
        let (a, b) = (mat(na, e, 1, 1.0), mat(nb, e, 2, 1.0));
        let (ka, kb) = (mat(na, 1, 3, 1.0), mat(nb, 1, 4, 1.0));
        let m = mat(e, e, 5, 0.5);
        let (wa, wb) = (mat(na, 1, 6, 1.0), mat(nb, 1, 7, 1.0));
        let mut tape = Tape::new();
        let vars: Vec<Var> = [&a, &b, &ka, &kb, &m, &wa, &wb]
            .iter()
            .map(|x| tape.constant((*x).clone()))
            .collect();
        let s = pair_sum(&mut tape, vars[0], vars[1], vars[2], vars[3], vars[4], vars[5], vars[6]).unwrap();
        let want = naive(&a, &b, &ka, &kb, &m, &wa, &wb, None);
        assert!((tape.scalar_value(s).unwrap() - want).abs() <= 1e-13 * want.abs().max(1.0));

        let kin = {
            let r = mat(na, na, 8, 1.0);
            Mat::from_fn(na, na, |i, j| r[(i, j)] + r[(j, i)])
        };
        let ms = sym_part(m.as_ref());
        let av = tape.constant(a.clone());
        let kav = tape.constant(ka.clone());
        let mv = tape.constant(ms.clone());
        let wav = tape.constant(wa.clone());
        let s = pair_sum_sym(&mut tape, av, kav, mv, wav, Some(Arc::new(kin.clone()))).unwrap();
        let want = naive(&a, &a, &ka, &ka, &ms, &wa, &wa, Some(&kin));
        assert!((tape.scalar_value(s).unwrap() - want).abs() <= 1e-13 * want.abs().max(1.0));
    }

    use ad_core::testing::{CheckOptions, check_vjp};

    fn ad<T>(r: Result<T>) -> ad_core::Result<T> {
        r.map_err(|e| match e {
            MmError::Ad(a) => a,
            other => panic!("unexpected error {other}"),
        })
    }

    fn inputs(na: usize, nb: usize, e: usize, seed: u64) -> Vec<Mat<f64>> {
        vec![
            mat(na, e, seed, 0.8),
            mat(nb, e, seed + 1, 0.8),
            mat(na, 1, seed + 2, 1.0),
            mat(nb, 1, seed + 3, 1.0),
            mat(e, e, seed + 4, 0.4),
            mat(na, 1, seed + 5, 1.0),
            mat(nb, 1, seed + 6, 1.0),
        ]
    }

    #[test]
    fn general_pair_gradient_matches_finite_differences() {
        for (seed, (na, nb, e)) in [(10, (6, 4, 3)), (20, (9, 9, 2)), (30, (5, 7, 1)), (40, (13, 3, 5))] {
            let x = inputs(na, nb, e, seed);
            for s in 0..3 {
                let r = check_vjp(
                    |t, v| ad(pair_sum(t, v[0], v[1], v[2], v[3], v[4], v[5], v[6])),
                    &x,
                    CheckOptions {
                        seed: s,
                        ..CheckOptions::default()
                    },
                )
                .unwrap();
                assert!(r.rel_error < 1e-8, "seed {seed}/{s}: {r:?}");
            }
        }
    }

    #[test]
    fn general_pair_accumulates_a_variable_used_twice() {
        // A_a = A_b, k_a = k_b, beta_a = beta_b as the same variables.
        let x = inputs(6, 6, 3, 50);
        let pick = [x[0].clone(), x[2].clone(), x[4].clone(), x[5].clone()];
        let r = check_vjp(
            |t, v| ad(pair_sum(t, v[0], v[0], v[1], v[1], v[2], v[3], v[3])),
            &pick,
            CheckOptions::default(),
        )
        .unwrap();
        assert!(r.rel_error < 1e-8, "{r:?}");
        // And it equals the symmetric form on the same inputs.
        let mut tape = Tape::new();
        let v: Vec<Var> = pick.iter().map(|m| tape.constant(m.clone())).collect();
        let g = pair_sum(&mut tape, v[0], v[0], v[1], v[1], v[2], v[3], v[3]).unwrap();
        let s = pair_sum_sym(&mut tape, v[0], v[1], v[2], v[3], None).unwrap();
        let (g, s) = (tape.scalar_value(g).unwrap(), tape.scalar_value(s).unwrap());
        assert!((g - s).abs() <= 1e-13 * g.abs().max(1.0), "{g} vs {s}");
    }

    #[test]
    fn symmetric_pair_gradient_matches_finite_differences() {
        for (seed, (n, e)) in [(60, (7, 3)), (70, (12, 2)), (80, (5, 1)), (90, (9, 4))] {
            let x = inputs(n, n, e, seed);
            let pick = vec![x[0].clone(), x[2].clone(), x[4].clone(), x[5].clone()];
            let kinv = {
                let r = mat(n, n, seed + 9, 0.3);
                Arc::new(Mat::from_fn(n, n, |i, j| r[(i, j)] + r[(j, i)]))
            };
            for kinv in [None, Some(kinv)] {
                for s in 0..3 {
                    let r = check_vjp(
                        |t, v| ad(pair_sum_sym(t, v[0], v[1], v[2], v[3], kinv.clone())),
                        &pick,
                        CheckOptions {
                            seed: s,
                            ..CheckOptions::default()
                        },
                    )
                    .unwrap();
                    assert!(r.rel_error < 1e-8, "seed {seed}/{s}: {r:?}");
                }
            }
        }
    }

    #[test]
    fn symmetric_pair_accumulates_a_variable_used_twice() {
        // The weights are also the log-kernel column.
        let x = inputs(6, 6, 2, 100);
        let pick = [x[0].clone(), x[4].clone(), x[5].clone()];
        let r = check_vjp(
            |t, v| ad(pair_sum_sym(t, v[0], v[2], v[1], v[2], None)),
            &pick,
            CheckOptions::default(),
        )
        .unwrap();
        assert!(r.rel_error < 1e-8, "{r:?}");
    }
}
