//! The fused covariance kernel of moment matching: one tape node per output
//! pair `(a, b)` that builds PILCO's `n x n` matrix `Q` block by block and
//! contracts it at once, so `Q` is never stored, and that does the pair's
//! `E x E` algebra inside, so a step adds one small node per pair.
//!
//! # What it computes
//!
//! Inputs: `A = A_a` (`n_a x E`, rows `a_i = Lambda_a^-1 nu_i`), `B = A_b`
//! (`n_b x E`, rows `b_j`), `k_a`, `k_b` (columns, `k_ai = -1/2
//! nu_i^T Lambda_a^-1 nu_i`), the input covariance `Sigma`, the rows
//! `1 / l_a^2`, `1 / l_b^2`, weights `beta_a`, `beta_b`, and the constant
//! `log sf2_a + log sf2_b`. With `P = Lambda_a^-1 + Lambda_b^-1`,
//! `R = I + Sigma P` and `M = R^-1 Sigma` (symmetric; computed through the
//! Cholesky factor of `I + P^1/2 Sigma P^1/2`, never inverting `Sigma`):
//!
//! ```text
//! l_ij = k_ai + k_bj + 1/2 (a_i + b_j)^T M (a_i + b_j)
//! s    = sum_ij beta_ai beta_bj exp(l_ij)
//! out  = sf2_a sf2_b |R|^-1/2 s = beta_a^T Q_ab beta_b                 (pair_sum)
//! ```
//!
//! For the diagonal pair (`a = b`, [`pair_sum_sym`]) the matrix is
//! symmetric; only its lower triangle is used (block-wise: the block of
//! columns `j0..j0 + 64` is computed for the rows `j0..n`, and the entries
//! of its leading square above the diagonal are masked to zero) and the
//! optional constant `K = Ky_a^-1` enters the weights:
//!
//! ```text
//! s = sum_{i >= j} c_ij (beta_i beta_j - K_ij) exp(l_ij),   c_ii = 1, c_ij = 2 (i > j)
//! ```
//!
//! which makes `out = beta^T Q beta - tr(Ky^-1 Q)` for symmetric `K` (the
//! variance term of maths.md 6).
//!
//! The exponent is evaluated as `u_i + v_j + (A M)_i . b_j` with
//! `u_i = k_ai + 1/2 a_i^T M a_i`, `v_j = k_bj + 1/2 b_j^T M b_j`, a block of
//! 64 columns of `Q` at a time (cache resident): for `E <= 8` the cross term
//! is `E` vectorised passes over each column, for larger `E` one dense
//! product per block, then the vectorised exponential of [`ad_core::vexp`]. The
//! general pair contracts each block with `beta_a` by a dense product; the
//! diagonal pair forms the weights `beta_i beta_j - K_ij` entry by entry (so
//! the two cancel before anything is summed) and adds the per-column sums
//! with a compensated (Neumaier) sum.
//!
//! # Gradient (derived here, checked against finite differences in the tests)
//!
//! With the cotangent `g` of `s` and `G_ij = g beta_ai beta_bj exp(l_ij)`,
//! `r = G 1`, `c = G^T 1`, `dl_ij / da_i = dl_ij / db_j = M (a_i + b_j)`,
//! `dl_ij / dM = 1/2 (a_i + b_j)(a_i + b_j)^T`:
//!
//! ```text
//! X = diag(r) A + G B,     Y = diag(c) B + G^T A
//! dA = X M,   dB = Y M,   dk_a = r,   dk_b = c,   dM = sym(1/2 (A^T X + B^T Y))
//! dbeta_a = g E beta_b,   dbeta_b = g E^T beta_a,   E_ij = exp(l_ij)
//! ```
//!
//! For the symmetric form `H_ij = g c_ij (beta_i beta_j - K_ij) E_ij`
//! (`i >= j`), `S = H + H^T`, `q = S 1`: `X = diag(q) A + S A`, `dA = X M`,
//! `dk = q`, `dM = 1/2 A^T X`, `dbeta = g (C + C^T) beta` with
//! `C_ij = c_ij E_ij` (lower). The node's output is `out = c s` with
//! `c = exp(log sf2_a + log sf2_b - 1/2 log|R|)`, so `s` gets the cotangent
//! `g_out c` and `log|R|` gets `-1/2 g_out out`; then, with `T = I - M P`
//! (`= R^-1`),
//!
//! ```text
//! dM = T dSigma T^T - M dP M,        d log|R| = tr(P R^-1 dSigma) + tr(M dP)
//! dSigma = T^T dM T + g_ld (P - P M P),      dP_k = -(M dM M)_kk + g_ld M_kk
//! ```
//!
//! and `dP` goes to both rows `1 / l^2` (twice to the one row of a
//! diagonal pair, whose `P = 2 Lambda^-1`). The node's output is a scalar,
//! so its whole gradient is `g_out` times the gradient for a unit cotangent.
//! When an input takes a gradient, the forward pass computes that unit
//! gradient from each block of `E` while the block is in cache (its block
//! products are dense products with `1 + E` columns) and keeps it in the
//! node (`O(n E)`: the `n x n` blocks are never stored); the backward pass
//! only scales it, so no exponential is computed twice. A node recorded
//! without any input that takes a gradient keeps nothing and would
//! recompute the gradient if asked.

use std::sync::Arc;

use ad_core::linalg::{JitterPolicy, Scratch as LinalgScratch, cholesky_into, cholesky_solve_in_place};
use ad_core::vexp::exp_with;
use ad_core::{CustomBackward, CustomOp, Mat, Tape, Var};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use crate::error::{MmError, Result};
use crate::simd::{Kernel, LANES, dispatch, dot, madd, reduce};

/// Columns of `Q` computed at a time: an `n x BLOCK` block of exponentials
/// (200 kB for `n = 400`) stays in the L2 cache while the dense products
/// contract it.
const BLOCK: usize = 64;

/// Reused `n x BLOCK` block buffers (one thread's, returned on drop), so a
/// rollout does not allocate and clear 200 kB per pair and step. Every
/// entry a kernel reads it has written first.
struct Scratch(Option<Mat<f64>>);

thread_local! {
    static BLOCKS: std::cell::RefCell<Vec<Mat<f64>>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Scratch {
    fn take(rows: usize) -> Self {
        let reused = BLOCKS.with(|b| {
            let mut b = b.borrow_mut();
            let k = b.iter().position(|m| m.nrows() == rows)?;
            Some(b.swap_remove(k))
        });
        Self(Some(reused.unwrap_or_else(|| Mat::zeros(rows, BLOCK))))
    }
}

impl std::ops::Deref for Scratch {
    type Target = Mat<f64>;

    fn deref(&self) -> &Mat<f64> {
        self.0.as_ref().expect("present until dropped")
    }
}

impl std::ops::DerefMut for Scratch {
    fn deref_mut(&mut self) -> &mut Mat<f64> {
        self.0.as_mut().expect("present until dropped")
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if let Some(m) = self.0.take() {
            BLOCKS.with(|b| {
                let mut b = b.borrow_mut();
                if b.len() < 8 {
                    b.push(m);
                }
            });
        }
    }
}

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
    /// `B` (`n_b x E`; `A` for the symmetric form).
    b: Mat<f64>,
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
                (b.to_owned(), quad_rows(b, &bm, k_b))
            }
            None => (a.to_owned(), u.clone()),
        };
        Self { ms, am, u, b, v }
    }

    /// `buf[i, c] = exp(l_{r0 + i, j0 + c})` for `i < n_a - r0`, `c < w`:
    /// `u_i + v_j + (A Ms)_i . b_j`, then the exponentials. For small `E` the
    /// cross term is `E` vectorised passes per column; for larger `E` one
    /// dense product per block.
    fn block(&self, r0: usize, j0: usize, w: usize, buf: &mut Mat<f64>) {
        let m = self.u.len() - r0;
        let e = self.am.ncols();
        if e <= SMALL_E {
            dispatch(FillColumns {
                prep: self,
                buf: &mut *buf,
                r0,
                j0,
                cols: w,
            });
        } else {
            for c in 0..w {
                let vj = self.v[j0 + c];
                for (x, &ui) in buf.col_as_slice_mut(c)[..m].iter_mut().zip(&self.u[r0..]) {
                    *x = ui + vj;
                }
            }
            matmul(
                buf.as_mut().submatrix_mut(0, 0, m, w),
                Accum::Add,
                self.am.as_ref().subrows(r0, m),
                self.b.as_ref().subrows(j0, w).transpose(),
                1.0,
                Par::Seq,
            );
            dispatch(ExpColumns { buf, rows: m, cols: w });
        }
    }
}

/// Input dimensions up to which [`Prep::block`] forms the cross term with
/// vectorised passes instead of a dense product.
const SMALL_E: usize = 8;

/// The small-`E` path of [`Prep::block`], exponentials included.
struct FillColumns<'a> {
    prep: &'a Prep,
    buf: &'a mut Mat<f64>,
    r0: usize,
    j0: usize,
    cols: usize,
}

impl Kernel for FillColumns<'_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(self) {
        let p = self.prep;
        let (m, e) = (p.u.len() - self.r0, p.am.ncols());
        for c in 0..self.cols {
            let j = self.j0 + c;
            let col = &mut self.buf.col_as_slice_mut(c)[..m];
            let vj = p.v[j];
            for (x, &ui) in col.iter_mut().zip(&p.u[self.r0..]) {
                *x = ui + vj;
            }
            for k in 0..e {
                let bjk = p.b[(j, k)];
                for (x, &a) in col.iter_mut().zip(&p.am.col_as_slice(k)[self.r0..]) {
                    *x = madd::<FMA>(a, bjk, *x);
                }
            }
            for x in col.iter_mut() {
                *x = exp_with::<FMA>(*x);
            }
        }
    }
}

/// The exponentials of the leading `rows x cols` block of `buf`, in place.
struct ExpColumns<'a> {
    buf: &'a mut Mat<f64>,
    rows: usize,
    cols: usize,
}

impl Kernel for ExpColumns<'_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(self) {
        for c in 0..self.cols {
            for x in self.buf.col_as_slice_mut(c)[..self.rows].iter_mut() {
                *x = exp_with::<FMA>(*x);
            }
        }
    }
}

/// For the symmetric form: zero the entries above the diagonal of the
/// block's leading `w x w` square (rows `i < c`) and halve its diagonal, so
/// that `2 sum` over the block is the sum with weights `c_ij`.
fn mask_lower(buf: &mut Mat<f64>, w: usize) {
    for c in 0..w {
        let col = buf.col_as_slice_mut(c);
        col[..c].fill(0.0);
        col[c] *= 0.5;
    }
}

fn col_vec(m: MatRef<'_, f64>) -> Vec<f64> {
    (0..m.nrows()).map(|i| m[(i, 0)]).collect()
}

/// `[1 | X]` (`n x (1 + E)`), or `[x | X]` with a first column `x`.
fn with_first(first: Option<&[f64]>, x: MatRef<'_, f64>) -> Mat<f64> {
    Mat::from_fn(x.nrows(), 1 + x.ncols(), |i, c| {
        if c == 0 {
            first.map_or(1.0, |f| f[i])
        } else {
            x[(i, c - 1)]
        }
    })
}

/// `dst (rows x cols) = alpha lhs^T rhs`-style product into a leading block.
fn gemm(dst: MatMut<'_, f64>, accum: Accum, lhs: MatRef<'_, f64>, rhs: MatRef<'_, f64>, alpha: f64) {
    matmul(dst, accum, lhs, rhs, alpha, Par::Seq);
}

/// `g <- diag(s) g + diag(w) X`, column by column.
fn rows_combine(g: &mut Mat<f64>, s: &[f64], w: &[f64], x: MatRef<'_, f64>) {
    for c in 0..x.ncols() {
        let gc = g.col_as_slice_mut(c);
        for i in 0..gc.len() {
            gc[i] = s[i] * gc[i] + w[i] * x[(i, c)];
        }
    }
}

// ----- the general pair ----------------------------------------------------------

/// Gradients of the general sum `s(A, B, k_a, k_b, Ms, beta_a, beta_b)` for
/// a unit cotangent; `dms` is symmetric.
struct GeneralGrads {
    da: Mat<f64>,
    db: Mat<f64>,
    dka: Vec<f64>,
    dkb: Vec<f64>,
    dms: Mat<f64>,
    dbeta_a: Vec<f64>,
    dbeta_b: Vec<f64>,
}

/// What the gradient of the general sum collects block by block, with `E`
/// the block of exponentials and `w_j = beta_bj` (unit cotangent):
/// `E^T [beta_a | diag(beta_a) A]` gives `dbeta_b = E^T beta_a` and
/// `G^T A = diag(w) E^T diag(beta_a) A`; `E [w | diag(w) B]` accumulates
/// `dbeta_a = E beta_b` and `P`, with `G B = diag(beta_a) P`.
struct GeneralAcc {
    rhs: Mat<f64>,
    tg: Mat<f64>,
    wm: Mat<f64>,
    acc: Mat<f64>,
    dbeta_b: Vec<f64>,
    gta: Mat<f64>,
}

impl GeneralAcc {
    fn new(a: MatRef<'_, f64>, nb: usize, beta_a: &[f64]) -> Self {
        let (na, e) = (a.nrows(), a.ncols());
        let ab = Mat::from_fn(na, e, |i, k| beta_a[i] * a[(i, k)]);
        Self {
            rhs: with_first(Some(beta_a), ab.as_ref()),
            tg: Mat::zeros(BLOCK, 1 + e),
            wm: Mat::zeros(BLOCK, 1 + e),
            acc: Mat::zeros(na, 1 + e),
            dbeta_b: vec![0.0; nb],
            gta: Mat::zeros(nb, e),
        }
    }

    /// Adds the block of columns `j0..j0 + w` (`blk`, `n_a x w`).
    fn add_block(&mut self, j0: usize, blk: MatRef<'_, f64>, b: MatRef<'_, f64>, beta_b: &[f64]) {
        let (w, e) = (blk.ncols(), b.ncols());
        gemm(
            self.tg.as_mut().subrows_mut(0, w),
            Accum::Replace,
            blk.transpose(),
            self.rhs.as_ref(),
            1.0,
        );
        for c in 0..w {
            let j = j0 + c;
            let wj = beta_b[j];
            self.dbeta_b[j] = self.tg[(c, 0)];
            self.wm[(c, 0)] = wj;
            for k in 0..e {
                self.gta[(j, k)] = wj * self.tg[(c, 1 + k)];
                self.wm[(c, 1 + k)] = wj * b[(j, k)];
            }
        }
        gemm(self.acc.as_mut(), Accum::Add, blk, self.wm.as_ref().subrows(0, w), 1.0);
    }

    fn finish(
        self,
        prep: &Prep,
        a: MatRef<'_, f64>,
        b: MatRef<'_, f64>,
        beta_a: &[f64],
        beta_b: &[f64],
    ) -> GeneralGrads {
        let (na, nb, e) = (a.nrows(), b.nrows(), a.ncols());
        let dbeta_a = col_vec(self.acc.as_ref().subcols(0, 1));
        let p = self.acc.as_ref().subcols(1, e).to_owned();
        // r = G 1 = beta_a * dbeta_a, c = G^T 1 = beta_b * dbeta_b.
        let r: Vec<f64> = (0..na).map(|i| beta_a[i] * dbeta_a[i]).collect();
        let c: Vec<f64> = (0..nb).map(|j| beta_b[j] * self.dbeta_b[j]).collect();
        // X = diag(r) A + G B = diag(r) A + diag(beta_a) P,  Y = diag(c) B + G^T A.
        let mut x = p;
        rows_combine(&mut x, beta_a, &r, a);
        let mut y = self.gta;
        rows_combine(&mut y, &vec![1.0; nb], &c, b);
        // dMs = 1/2 (A^T X + B^T Y), symmetrised.
        let mut dms = Mat::<f64>::zeros(e, e);
        gemm(dms.as_mut(), Accum::Replace, a.transpose(), x.as_ref(), 0.5);
        gemm(dms.as_mut(), Accum::Add, b.transpose(), y.as_ref(), 0.5);
        GeneralGrads {
            da: times(x.as_ref(), &prep.ms),
            db: times(y.as_ref(), &prep.ms),
            dka: r,
            dkb: c,
            dms: sym_part(dms.as_ref()),
            dbeta_a,
            dbeta_b: self.dbeta_b,
        }
    }
}

/// `s = sum_j beta_bj (E^T beta_a)_j`, block by block, and with `grad` its
/// gradient for a unit cotangent from the same blocks while they are in
/// cache (so the backward pass computes no exponentials).
fn general_pass(
    prep: &Prep,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    beta_a: MatRef<'_, f64>,
    beta_b: &[f64],
    grad: bool,
) -> (f64, Option<GeneralGrads>) {
    let (na, nb) = (prep.u.len(), prep.v.len());
    let beta_a_v = col_vec(beta_a);
    let mut acc = grad.then(|| GeneralAcc::new(a, nb, &beta_a_v));
    let mut buf = Scratch::take(na);
    let mut t = Mat::<f64>::zeros(BLOCK, 1);
    let mut s = 0.0;
    for j0 in (0..nb).step_by(BLOCK) {
        let w = BLOCK.min(nb - j0);
        prep.block(0, j0, w, &mut buf);
        let blk = buf.as_ref().submatrix(0, 0, na, w);
        gemm(
            t.as_mut().subrows_mut(0, w),
            Accum::Replace,
            blk.transpose(),
            beta_a,
            1.0,
        );
        for c in 0..w {
            s += beta_b[j0 + c] * t[(c, 0)];
        }
        if let Some(acc) = acc.as_mut() {
            acc.add_block(j0, blk, b, beta_b);
        }
    }
    (s, acc.map(|acc| acc.finish(prep, a, b, &beta_a_v, beta_b)))
}

fn check(tape: &Tape, v: Var, what: &'static str, shape: (usize, usize)) -> Result<()> {
    let got = tape.shape(v)?;
    if got != shape {
        return Err(MmError::shape(what, format!("{} x {}", shape.0, shape.1), got));
    }
    Ok(())
}

// ----- the symmetric (diagonal) pair ---------------------------------------------------

/// A compensated (Neumaier) running sum: the per-column terms of the
/// symmetric contraction cancel (`beta beta^T` against `Ky^-1`, both large
/// when `Ky` is ill-conditioned), so they are added without losing their
/// low-order bits.
#[derive(Default)]
struct Neumaier {
    sum: f64,
    comp: f64,
}

impl Neumaier {
    #[inline(always)]
    fn add(&mut self, x: f64) {
        let t = self.sum + x;
        if self.sum.abs() >= x.abs() {
            self.comp += (self.sum - t) + x;
        } else {
            self.comp += (x - t) + self.sum;
        }
        self.sum = t;
    }

    fn total(&self) -> f64 {
        self.sum + self.comp
    }
}

/// Adds `sum_i (beta_{r0+i} beta_{r0+c} - K_{r0+i, r0+c}) buf[i, c]` for each
/// column `c` of the leading `rows x cols` block, the weights formed entry
/// by entry (so `beta beta^T` and `K` cancel before the sum).
struct SymContract<'a> {
    buf: &'a Mat<f64>,
    beta: &'a [f64],
    k: Option<&'a Mat<f64>>,
    r0: usize,
    rows: usize,
    cols: usize,
    sum: &'a mut Neumaier,
}

impl Kernel for SymContract<'_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(self) {
        let rows = &self.beta[self.r0..self.r0 + self.rows];
        for c in 0..self.cols {
            let bj = self.beta[self.r0 + c];
            let e = &self.buf.col_as_slice(c)[..self.rows];
            let t = match self.k {
                Some(k) => {
                    let kc = &k.col_as_slice(self.r0 + c)[self.r0..self.r0 + self.rows];
                    let mut acc = [0.0f64; LANES];
                    let (ce, re) = e.as_chunks::<LANES>();
                    let (cb, rb) = rows.as_chunks::<LANES>();
                    let (ck, rk) = kc.as_chunks::<LANES>();
                    for ((x, b), kk) in ce.iter().zip(cb).zip(ck) {
                        for l in 0..LANES {
                            acc[l] = madd::<FMA>(madd::<FMA>(b[l], bj, -kk[l]), x[l], acc[l]);
                        }
                    }
                    let mut t = reduce(&acc);
                    for ((x, b), kk) in re.iter().zip(rb).zip(rk) {
                        t = madd::<FMA>(madd::<FMA>(*b, bj, -kk), *x, t);
                    }
                    t
                }
                None => bj * dot::<FMA>(e, rows),
            };
            self.sum.add(t);
        }
    }
}

/// `h[i, c] = 2 g (beta_{r0+i} beta_{r0+c} - K_{r0+i, r0+c}) buf[i, c]`.
struct SymCotangent<'a> {
    buf: &'a Mat<f64>,
    h: &'a mut Mat<f64>,
    beta: &'a [f64],
    k: Option<&'a Mat<f64>>,
    g: f64,
    r0: usize,
    rows: usize,
    cols: usize,
}

impl Kernel for SymCotangent<'_> {
    type Output = ();

    #[inline(always)]
    fn run<const FMA: bool>(self) {
        let rows = &self.beta[self.r0..self.r0 + self.rows];
        for c in 0..self.cols {
            let bj = self.beta[self.r0 + c];
            let e = &self.buf.col_as_slice(c)[..self.rows];
            let h = &mut self.h.col_as_slice_mut(c)[..self.rows];
            let g2 = 2.0 * self.g;
            match self.k {
                Some(k) => {
                    let kc = &k.col_as_slice(self.r0 + c)[self.r0..self.r0 + self.rows];
                    for i in 0..self.rows {
                        h[i] = g2 * madd::<FMA>(rows[i], bj, -kc[i]) * e[i];
                    }
                }
                None => {
                    for i in 0..self.rows {
                        h[i] = g2 * bj * rows[i] * e[i];
                    }
                }
            }
        }
    }
}

/// Gradients of the symmetric sum `s(A, k, Ms, beta)` for a unit cotangent.
struct SymGrads {
    da: Mat<f64>,
    dk: Vec<f64>,
    dms: Mat<f64>,
    dbeta: Vec<f64>,
}

/// What the gradient of the symmetric sum collects block by block, with the
/// masked exponentials `E'` (`2 E' = C`) and `H = 2 (beta beta^T - K) o E'`
/// (unit cotangent): `H [1 | A_blk]` and `H^T [1 | A_rows]` give
/// `q = (H + H^T) 1` and `S A = (H + H^T) A`; `E' beta_blk` and
/// `E'^T beta_rows` give `dbeta = (C + C^T) beta`.
struct SymAcc {
    beta_v: Vec<f64>,
    one_a: Mat<f64>,
    h: Scratch,
    t: Mat<f64>,
    tb: Mat<f64>,
    /// Columns: `[q | S A]` (`n x (1 + E)`).
    acc: Mat<f64>,
    dbeta: Mat<f64>,
}

impl SymAcc {
    fn new(a: MatRef<'_, f64>, beta: MatRef<'_, f64>) -> Self {
        let (n, e) = (a.nrows(), a.ncols());
        Self {
            beta_v: col_vec(beta),
            one_a: with_first(None, a),
            h: Scratch::take(n),
            t: Mat::zeros(BLOCK, 1 + e),
            tb: Mat::zeros(BLOCK, 1),
            acc: Mat::zeros(n, 1 + e),
            dbeta: Mat::zeros(n, 1),
        }
    }

    /// Adds the masked block of columns `j0..j0 + w`, rows `j0..n` (`buf`).
    fn add_block(&mut self, j0: usize, w: usize, buf: &Mat<f64>, beta: MatRef<'_, f64>, kinv: Option<&Mat<f64>>) {
        let (n, e) = (self.acc.nrows(), self.acc.ncols() - 1);
        let rows = n - j0;
        dispatch(SymCotangent {
            buf,
            h: &mut self.h,
            beta: &self.beta_v,
            k: kinv,
            g: 1.0,
            r0: j0,
            rows,
            cols: w,
        });
        let hb = self.h.as_ref().submatrix(0, 0, rows, w);
        let eb = buf.as_ref().submatrix(0, 0, rows, w);
        // Rows r0..: H [1 | A_blk];  columns of the block: H^T [1 | A_rows].
        gemm(
            self.acc.as_mut().subrows_mut(j0, rows),
            Accum::Add,
            hb,
            self.one_a.as_ref().subrows(j0, w),
            1.0,
        );
        gemm(
            self.t.as_mut().subrows_mut(0, w),
            Accum::Replace,
            hb.transpose(),
            self.one_a.as_ref().subrows(j0, rows),
            1.0,
        );
        for c in 0..w {
            for q in 0..=e {
                self.acc[(j0 + c, q)] += self.t[(c, q)];
            }
        }
        // dbeta_i += 2 (E' beta_blk)_i,  dbeta_j += 2 (E'^T beta_rows)_j.
        gemm(
            self.dbeta.as_mut().subrows_mut(j0, rows),
            Accum::Add,
            eb,
            beta.subrows(j0, w),
            2.0,
        );
        gemm(
            self.tb.as_mut().subrows_mut(0, w),
            Accum::Replace,
            eb.transpose(),
            beta.subrows(j0, rows),
            2.0,
        );
        for c in 0..w {
            self.dbeta[(j0 + c, 0)] += self.tb[(c, 0)];
        }
    }

    fn finish(self, prep: &Prep, a: MatRef<'_, f64>) -> SymGrads {
        let (n, e) = (a.nrows(), a.ncols());
        let q = col_vec(self.acc.as_ref().subcols(0, 1));
        let mut x = self.acc.as_ref().subcols(1, e).to_owned();
        rows_combine(&mut x, &vec![1.0; n], &q, a);
        let mut dms = Mat::<f64>::zeros(e, e);
        gemm(dms.as_mut(), Accum::Replace, a.transpose(), x.as_ref(), 0.5);
        SymGrads {
            da: times(x.as_ref(), &prep.ms),
            dk: q,
            dms: sym_part(dms.as_ref()),
            dbeta: col_vec(self.dbeta.as_ref()),
        }
    }
}

/// `s = 2 sum over the masked blocks of (beta_i beta_j - K_ij) E_ij`, and
/// with `grad` its gradient for a unit cotangent from the same blocks.
fn sym_pass(
    prep: &Prep,
    a: MatRef<'_, f64>,
    beta: MatRef<'_, f64>,
    k: Option<&Mat<f64>>,
    grad: bool,
) -> (f64, Option<SymGrads>) {
    let n = prep.u.len();
    let beta_v = col_vec(beta);
    let mut acc = grad.then(|| SymAcc::new(a, beta));
    let mut buf = Scratch::take(n);
    let mut s = Neumaier::default();
    for j0 in (0..n).step_by(BLOCK) {
        let (w, m) = (BLOCK.min(n - j0), n - j0);
        prep.block(j0, j0, w, &mut buf);
        mask_lower(&mut buf, w);
        dispatch(SymContract {
            buf: &buf,
            beta: &beta_v,
            k,
            r0: j0,
            rows: m,
            cols: w,
            sum: &mut s,
        });
        if let Some(acc) = acc.as_mut() {
            acc.add_block(j0, w, &buf, beta, k);
        }
    }
    (2.0 * s.total(), acc.map(|acc| acc.finish(prep, a)))
}

// ----- the pair's E x E geometry and the two tape nodes ------------------------------

/// The `E x E` part of a pair (module docs): `P = Lambda_a^-1 + Lambda_b^-1`
/// (its diagonal), `M = R^-1 Sigma` with `R = I + Sigma P`, and
/// `log |R| = log |I + P^1/2 Sigma P^1/2|`, computed through the Cholesky
/// factor of `R' = I + P^1/2 Sigma P^1/2` (eigenvalues `>= 1` for a PSD
/// `Sigma`) without inverting `Sigma`.
struct Geometry {
    p: Vec<f64>,
    m: Mat<f64>,
    logdet: f64,
}

impl Geometry {
    fn new(cov: MatRef<'_, f64>, il2_a: MatRef<'_, f64>, il2_b: MatRef<'_, f64>) -> ad_core::Result<Self> {
        let e = cov.nrows();
        let p: Vec<f64> = (0..e).map(|k| il2_a[(0, k)] + il2_b[(0, k)]).collect();
        let sp: Vec<f64> = p.iter().map(|x| x.sqrt()).collect();
        let a_s = Mat::from_fn(e, e, |i, j| sp[i] * cov[(i, j)] * sp[j]);
        let r = Mat::from_fn(e, e, |i, j| a_s[(i, j)] + if i == j { 1.0 } else { 0.0 });
        let mut l = Mat::zeros(e, e);
        cholesky_into(
            &mut l,
            r.as_ref(),
            &JitterPolicy::default(),
            &mut LinalgScratch::default(),
            Par::Seq,
            "mm pair: I + P^1/2 Sigma P^1/2",
        )?;
        let logdet = 2.0 * (0..e).map(|i| l[(i, i)].ln()).sum::<f64>();
        let mut n = a_s;
        cholesky_solve_in_place(l.as_ref(), n.as_mut(), Par::Seq);
        let m = Mat::from_fn(e, e, |i, j| 0.5 * (n[(i, j)] + n[(j, i)]) / (sp[i] * sp[j]));
        Ok(Self { p, m, logdet })
    }

    /// The node's output `c s` and `c = exp(log_sf2 - 1/2 log|R|)`.
    fn output(&self, log_sf2: f64, s: f64) -> (f64, f64) {
        let c = (log_sf2 - 0.5 * self.logdet).exp();
        (c * s, c)
    }

    /// [`Self::chain`] for a unit cotangent of the output `out = c s`: the
    /// sum's cotangent is `c`, `log|R|`'s is `-1/2 out` (module docs).
    fn unit_chain(&self, dms: &Mat<f64>, c: f64, out: f64) -> (Mat<f64>, Vec<f64>) {
        self.chain(&scaled(dms, c), -0.5 * out)
    }

    /// The gradients with respect to `Sigma` and to the diagonal of `P` from
    /// a symmetric `dM` and the cotangent `g_ld` of `log |R|`. With
    /// `T = I - M P` (`R^-1 = I - M P`):
    /// `dM = T dSigma T^T - M dP M` and `d log|R| = tr(P R^-1 dSigma) + tr(M dP)`,
    /// so `dSigma = T^T dM T + g_ld (P - P M P)` and
    /// `dP_k = -(M dM M)_kk + g_ld M_kk`.
    fn chain(&self, dm: &Mat<f64>, g_ld: f64) -> (Mat<f64>, Vec<f64>) {
        let (e, p, m) = (self.m.nrows(), &self.p, &self.m);
        let t = Mat::from_fn(e, e, |i, j| if i == j { 1.0 } else { 0.0 } - m[(i, j)] * p[j]);
        let mut tdm = Mat::zeros(e, e);
        gemm(tdm.as_mut(), Accum::Replace, t.as_ref().transpose(), dm.as_ref(), 1.0);
        let mut dcov = Mat::zeros(e, e);
        gemm(dcov.as_mut(), Accum::Replace, tdm.as_ref(), t.as_ref(), 1.0);
        for j in 0..e {
            for i in 0..e {
                let pmp = p[i] * m[(i, j)] * p[j];
                dcov[(i, j)] += g_ld * (if i == j { p[i] } else { 0.0 } - pmp);
            }
        }
        let mut mdm = Mat::zeros(e, e);
        gemm(mdm.as_mut(), Accum::Replace, m.as_ref(), dm.as_ref(), 1.0);
        let dp = (0..e)
            .map(|k| {
                let mdmm: f64 = (0..e).map(|j| mdm[(k, j)] * m[(j, k)]).sum();
                -mdmm + g_ld * m[(k, k)]
            })
            .collect();
        (sym_part(dcov.as_ref()), dp)
    }
}

/// Adds `scale * part` to every gradient slot that is asked for.
fn add_scaled(ctx: &mut CustomBackward<'_>, parts: &[Mat<f64>], scale: f64) {
    for (k, part) in parts.iter().enumerate() {
        if let Some(mut x) = ctx.grad(k) {
            for j in 0..part.ncols() {
                for i in 0..part.nrows() {
                    x[(i, j)] += scale * part[(i, j)];
                }
            }
        }
    }
}

fn column(x: &[f64], scale: f64) -> Mat<f64> {
    Mat::from_fn(x.len(), 1, |i, _| scale * x[i])
}

fn row(x: &[f64], scale: f64) -> Mat<f64> {
    Mat::from_fn(1, x.len(), |_, k| scale * x[k])
}

fn scaled(x: &Mat<f64>, scale: f64) -> Mat<f64> {
    Mat::from_fn(x.nrows(), x.ncols(), |i, j| scale * x[(i, j)])
}

/// The output `c s` of the general pair and, with `grad`, its gradient with
/// respect to each of the nine inputs for a unit cotangent.
fn general_node(
    inputs: &[MatRef<'_, f64>; 9],
    log_sf2: f64,
    grad: bool,
) -> ad_core::Result<(f64, Option<Vec<Mat<f64>>>)> {
    let [a, b, k_a, k_b, cov, il2_a, il2_b, beta_a, beta_b] = *inputs;
    let geo = Geometry::new(cov, il2_a, il2_b)?;
    let prep = Prep::new(a, k_a, Some((b, k_b)), geo.m.as_ref());
    let (s, inner) = general_pass(&prep, a, b, beta_a, &col_vec(beta_b), grad);
    let (out, c) = geo.output(log_sf2, s);
    let parts = inner.map(|g| {
        let (dcov, dp) = geo.unit_chain(&g.dms, c, out);
        vec![
            scaled(&g.da, c),
            scaled(&g.db, c),
            column(&g.dka, c),
            column(&g.dkb, c),
            dcov,
            row(&dp, 1.0),
            row(&dp, 1.0),
            column(&g.dbeta_a, c),
            column(&g.dbeta_b, c),
        ]
    });
    Ok((out, parts))
}

/// The same for the diagonal pair's five inputs.
fn sym_node(
    inputs: &[MatRef<'_, f64>; 5],
    log_sf2: f64,
    ky_inv: Option<&Mat<f64>>,
    grad: bool,
) -> ad_core::Result<(f64, Option<Vec<Mat<f64>>>)> {
    let [a, k, cov, il2, beta] = *inputs;
    let geo = Geometry::new(cov, il2, il2)?;
    let prep = Prep::new(a, k, None, geo.m.as_ref());
    let (s, inner) = sym_pass(&prep, a, beta, ky_inv, grad);
    let (out, c) = geo.output(log_sf2, s);
    let parts = inner.map(|g| {
        let (dcov, dp) = geo.unit_chain(&g.dms, c, out);
        vec![
            scaled(&g.da, c),
            column(&g.dk, c),
            dcov,
            // P = 2 / l^2.
            row(&dp, 2.0),
            column(&g.dbeta, c),
        ]
    });
    Ok((out, parts))
}

/// A pair node's backward half. The output (`S_ab` before centring,
/// `c_ab s` with `c_ab = exp(log sf2_a + log sf2_b - 1/2 log |R|)`) is a
/// scalar, so its gradient for a unit cotangent, computed in the forward
/// pass from the blocks of exponentials while they are in cache (one matrix
/// per input, `O(n E)`, saved on the node), is all the backward pass needs:
/// it scales it. Nothing is saved when no input took a gradient at
/// recording, and then the tape asks for none. `SYM` tells the diagonal
/// pair (`mm_pair_sym`) from the general one (`mm_pair`) in messages.
struct PairOp<const SYM: bool>;

impl<const SYM: bool> CustomOp for PairOp<SYM> {
    fn name(&self) -> &'static str {
        if SYM { "mm_pair_sym" } else { "mm_pair" }
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let s = ctx.grad_output()[(0, 0)];
        add_scaled(ctx, saved, s);
        Ok(())
    }
}

/// Records a pair node of value `out` with the unit gradients `unit`.
fn record<const SYM: bool>(tape: &mut Tape, vars: &[Var], out: f64, unit: Option<Vec<Mat<f64>>>) -> Result<Var> {
    tape.custom(PairOp::<SYM>, vars.iter().copied(), |f| {
        for m in unit.into_iter().flatten() {
            f.save(m);
        }
        let mut v = f.take(1, 1);
        v[(0, 0)] = out;
        Ok(v)
    })
}

/// `S_ab` before centring for an output pair `a != b` as one node (module
/// docs): `beta_a^T Q_ab beta_b = exp(log_sf2 - 1/2 log|R|) sum_ij beta_ai
/// beta_bj exp(l_ij)`, with
/// `a`, `b` (`n_a x E`, `n_b x E`, rows `Lambda^-1 nu`), `k_a`, `k_b`, `beta_a`,
/// `beta_b` columns, `cov` the input covariance `Sigma`, `il2_a`, `il2_b`
/// the `1 x E` rows `1 / l^2`, and `log_sf2 = log sf2_a + log sf2_b`.
pub(crate) fn pair_sum(
    tape: &mut Tape,
    a: Var,
    b: Var,
    k_a: Var,
    k_b: Var,
    cov: Var,
    il2_a: Var,
    il2_b: Var,
    beta_a: Var,
    beta_b: Var,
    log_sf2: f64,
) -> Result<Var> {
    let (na, e) = tape.shape(a)?;
    let nb = tape.shape(b)?.0;
    check(tape, b, "pair kernel: second scaled input", (nb, e))?;
    check(tape, k_a, "pair kernel: first log-kernel column", (na, 1))?;
    check(tape, k_b, "pair kernel: second log-kernel column", (nb, 1))?;
    check(tape, cov, "pair kernel: input covariance", (e, e))?;
    check(tape, il2_a, "pair kernel: first inverse squared lengthscales", (1, e))?;
    check(tape, il2_b, "pair kernel: second inverse squared lengthscales", (1, e))?;
    check(tape, beta_a, "pair kernel: first weights", (na, 1))?;
    check(tape, beta_b, "pair kernel: second weights", (nb, 1))?;
    let vars = [a, b, k_a, k_b, cov, il2_a, il2_b, beta_a, beta_b];
    let grad = wants_gradient(tape, &vars)?;
    let (out, unit) = {
        let mut vals = Vec::with_capacity(9);
        for v in vars {
            vals.push(tape.value(v)?);
        }
        let vals: [MatRef<'_, f64>; 9] = vals.try_into().expect("nine values");
        general_node(&vals, log_sf2, grad)?
    };
    record::<false>(tape, &vars, out, unit)
}

/// Whether any of `vars` takes a gradient.
fn wants_gradient(tape: &Tape, vars: &[Var]) -> Result<bool> {
    for &v in vars {
        if tape.requires_grad(v)? {
            return Ok(true);
        }
    }
    Ok(false)
}

/// The diagonal pair `a = b` as one node (the symmetric sum of the module
/// docs, `P = 2 Lambda_a^-1`): `a` (`n x E`), `k`, `beta` (`n x 1`),
/// `cov` (`E x E`), `il2` (`1 x E`), `log_sf2 = 2 log sf2_a`, and `ky_inv` (if
/// any) a symmetric `n x n` constant whose entries are subtracted from the
/// weights (the variance term).
pub(crate) fn pair_sum_sym(
    tape: &mut Tape,
    a: Var,
    k: Var,
    cov: Var,
    il2: Var,
    beta: Var,
    log_sf2: f64,
    ky_inv: Option<Arc<Mat<f64>>>,
) -> Result<Var> {
    let (n, e) = tape.shape(a)?;
    check(tape, k, "pair kernel: log-kernel column", (n, 1))?;
    check(tape, cov, "pair kernel: input covariance", (e, e))?;
    check(tape, il2, "pair kernel: inverse squared lengthscales", (1, e))?;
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
    let vars = [a, k, cov, il2, beta];
    let grad = wants_gradient(tape, &vars)?;
    let (out, unit) = {
        let vals = [
            tape.value(a)?,
            tape.value(k)?,
            tape.value(cov)?,
            tape.value(il2)?,
            tape.value(beta)?,
        ];
        sym_node(&vals, log_sf2, ky_inv.as_deref(), grad)?
    };
    record::<true>(tape, &vars, out, unit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ad_core::testing::{CheckOptions, check_vjp};

    fn mat(rows: usize, cols: usize, seed: u64, scale: f64) -> Mat<f64> {
        let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        Mat::from_fn(rows, cols, |_, _| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            scale * (2.0 * ((s >> 11) as f64 / (1u64 << 53) as f64) - 1.0)
        })
    }

    /// A covariance `B B^T / e + 0.05 I` and positive rows `1 / l^2` in [0.2, 1].
    fn geometry_inputs(e: usize, seed: u64) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
        let b = mat(e, e, seed, 1.0);
        let cov = Mat::from_fn(e, e, |i, j| {
            (0..e).map(|k| b[(i, k)] * b[(j, k)]).sum::<f64>() / e as f64 + if i == j { 0.05 } else { 0.0 }
        });
        let la = mat(1, e, seed + 1, 0.4);
        let lb = mat(1, e, seed + 2, 0.4);
        let pos = |m: Mat<f64>| Mat::from_fn(1, e, |_, k| 0.6 + m[(0, k)]);
        (cov, pos(la), pos(lb))
    }

    /// The direct formula: `M = (I + Sigma P)^-1 Sigma` by a general solve,
    /// `c = exp(log_sf2) / sqrt(det(I + Sigma P))`, and the double sum.
    #[allow(clippy::too_many_arguments)]
    fn naive(
        a: &Mat<f64>,
        b: &Mat<f64>,
        ka: &Mat<f64>,
        kb: &Mat<f64>,
        cov: &Mat<f64>,
        la: &Mat<f64>,
        lb: &Mat<f64>,
        wa: &Mat<f64>,
        wb: &Mat<f64>,
        kinv: Option<&Mat<f64>>,
        log_sf2: f64,
    ) -> f64 {
        let e = cov.nrows();
        let r = Mat::from_fn(
            e,
            e,
            |i, j| if i == j { 1.0 } else { 0.0 } + cov[(i, j)] * (la[(0, j)] + lb[(0, j)]),
        );
        let lu = r.partial_piv_lu();
        let m = faer::linalg::solvers::Solve::solve(&lu, cov.as_ref());
        let det = r.determinant();
        let mut s = 0.0;
        for i in 0..a.nrows() {
            for j in 0..b.nrows() {
                let z: Vec<f64> = (0..e).map(|c| a[(i, c)] + b[(j, c)]).collect();
                let mut quad = 0.0;
                for p in 0..e {
                    for q in 0..e {
                        quad += z[p] * m[(p, q)] * z[q];
                    }
                }
                let w = wa[(i, 0)] * wb[(j, 0)] - kinv.map_or(0.0, |k| k[(i, j)]);
                s += w * (ka[(i, 0)] + kb[(j, 0)] + 0.5 * quad).exp();
            }
        }
        log_sf2.exp() / det.sqrt() * s
    }

    #[test]
    fn forward_matches_the_direct_sum() {
        // Small, larger than a block of columns (several blocks, a short last
        // one), and an input dimension on the dense-product path.
        for (na, nb, e) in [(7, 5, 3), (150, 133, 2), (70, 90, 11)] {
            let (a, b) = (mat(na, e, 1, 1.0), mat(nb, e, 2, 1.0));
            let (ka, kb) = (mat(na, 1, 3, 1.0), mat(nb, 1, 4, 1.0));
            let (cov, la, lb) = geometry_inputs(e, 5);
            let (wa, wb) = (mat(na, 1, 6, 1.0), mat(nb, 1, 7, 1.0));
            let mut tape = Tape::new();
            let v: Vec<Var> = [&a, &b, &ka, &kb, &cov, &la, &lb, &wa, &wb]
                .iter()
                .map(|x| tape.constant((*x).clone()))
                .collect();
            let s = pair_sum(&mut tape, v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], -0.3).unwrap();
            let want = naive(&a, &b, &ka, &kb, &cov, &la, &lb, &wa, &wb, None, -0.3);
            let got = tape.scalar_value(s).unwrap();
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");

            let kin = {
                let r = mat(na, na, 8, 1.0 / na as f64);
                Mat::from_fn(na, na, |i, j| r[(i, j)] + r[(j, i)])
            };
            let s = pair_sum_sym(
                &mut tape,
                v[0],
                v[2],
                v[4],
                v[5],
                v[7],
                0.2,
                Some(Arc::new(kin.clone())),
            )
            .unwrap();
            let want = naive(&a, &a, &ka, &ka, &cov, &la, &la, &wa, &wa, Some(&kin), 0.2);
            let got = tape.scalar_value(s).unwrap();
            assert!((got - want).abs() <= 1e-12 * want.abs().max(1.0), "{got} vs {want}");
        }
    }

    fn ad<T>(r: Result<T>) -> ad_core::Result<T> {
        r.map_err(|e| match e {
            MmError::Ad(a) => a,
            other => panic!("unexpected error {other}"),
        })
    }

    fn sym(t: &mut Tape, c: Var) -> ad_core::Result<Var> {
        let ct = t.transpose(c)?;
        let s = t.add(c, ct)?;
        t.scale(s, 0.5)
    }

    fn general_inputs(na: usize, nb: usize, e: usize, seed: u64) -> Vec<Mat<f64>> {
        let (cov, la, lb) = geometry_inputs(e, seed + 4);
        vec![
            mat(na, e, seed, 0.8),
            mat(nb, e, seed + 1, 0.8),
            mat(na, 1, seed + 2, 1.0),
            mat(nb, 1, seed + 3, 1.0),
            cov,
            la,
            lb,
            mat(na, 1, seed + 5, 1.0),
            mat(nb, 1, seed + 6, 1.0),
        ]
    }

    #[test]
    fn general_pair_gradient_matches_finite_differences() {
        for (seed, (na, nb, e)) in [
            (10, (6, 4, 3)),
            (20, (9, 9, 2)),
            (30, (5, 7, 1)),
            (40, (13, 3, 5)),
            (45, (70, 150, 2)),
            (47, (20, 30, 10)),
        ] {
            let x = general_inputs(na, nb, e, seed);
            for s in 0..3 {
                let r = check_vjp(
                    |t, v| {
                        let cov = sym(t, v[4])?;
                        ad(pair_sum(t, v[0], v[1], v[2], v[3], cov, v[5], v[6], v[7], v[8], 0.4))
                    },
                    &x,
                    CheckOptions {
                        seed: s,
                        ..CheckOptions::default()
                    },
                )
                .unwrap();
                assert!(r.rel_error < 1e-7, "seed {seed}/{s}: {r:?}");
            }
        }
    }

    #[test]
    fn general_pair_accumulates_variables_used_twice_and_equals_the_symmetric_form() {
        // A_a = A_b, k_a = k_b, the rows 1 / l^2 and beta_a = beta_b as the same variables.
        let x = general_inputs(6, 6, 3, 50);
        let pick = [x[0].clone(), x[2].clone(), x[4].clone(), x[5].clone(), x[7].clone()];
        let r = check_vjp(
            |t, v| {
                let cov = sym(t, v[2])?;
                ad(pair_sum(t, v[0], v[0], v[1], v[1], cov, v[3], v[3], v[4], v[4], 0.1))
            },
            &pick,
            CheckOptions::default(),
        )
        .unwrap();
        assert!(r.rel_error < 1e-7, "{r:?}");
        let mut tape = Tape::new();
        let v: Vec<Var> = pick.iter().map(|m| tape.constant(m.clone())).collect();
        let g = pair_sum(&mut tape, v[0], v[0], v[1], v[1], v[2], v[3], v[3], v[4], v[4], 0.1).unwrap();
        let s = pair_sum_sym(&mut tape, v[0], v[1], v[2], v[3], v[4], 0.1, None).unwrap();
        let (g, s) = (tape.scalar_value(g).unwrap(), tape.scalar_value(s).unwrap());
        assert!((g - s).abs() <= 1e-13 * g.abs().max(1.0), "{g} vs {s}");
    }

    #[test]
    fn symmetric_pair_gradient_matches_finite_differences() {
        for (seed, (n, e)) in [
            (60, (7, 3)),
            (70, (12, 2)),
            (80, (5, 1)),
            (90, (9, 4)),
            (95, (140, 3)),
            (97, (30, 9)),
        ] {
            let x = general_inputs(n, n, e, seed);
            let pick = vec![x[0].clone(), x[2].clone(), x[4].clone(), x[5].clone(), x[7].clone()];
            let kinv = {
                let r = mat(n, n, seed + 9, 0.3);
                Arc::new(Mat::from_fn(n, n, |i, j| r[(i, j)] + r[(j, i)]))
            };
            for kinv in [None, Some(kinv)] {
                for s in 0..3 {
                    let r = check_vjp(
                        |t, v| {
                            let cov = sym(t, v[2])?;
                            ad(pair_sum_sym(t, v[0], v[1], cov, v[3], v[4], -0.2, kinv.clone()))
                        },
                        &pick,
                        CheckOptions {
                            seed: s,
                            ..CheckOptions::default()
                        },
                    )
                    .unwrap();
                    assert!(r.rel_error < 1e-7, "seed {seed}/{s}: {r:?}");
                }
            }
        }
    }

    #[test]
    fn symmetric_pair_accumulates_a_variable_used_twice() {
        // The weights are also the log-kernel column.
        let x = general_inputs(6, 6, 2, 100);
        let pick = [x[0].clone(), x[4].clone(), x[5].clone(), x[7].clone()];
        let r = check_vjp(
            |t, v| {
                let cov = sym(t, v[1])?;
                ad(pair_sum_sym(t, v[0], v[3], cov, v[2], v[3], 0.0, None))
            },
            &pick,
            CheckOptions::default(),
        )
        .unwrap();
        assert!(r.rel_error < 1e-7, "{r:?}");
    }
}
