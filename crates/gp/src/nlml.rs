//! The GP negative log marginal likelihood as one fused node of the tape.
//!
//! For inputs `X` (`n x d`), targets `y` (`n x 1`) and hyperparameters
//! `(l, sf2, sn2)`:
//!
//! `nlml = 1/2 y^T Ky^-1 y + 1/2 log|Ky| + n/2 log(2 pi)`,
//! `Ky = K + sn2 I`, `K_ij = sf2 r(t_ij)`
//!
//! computed through `Ky = L L^T` (jitter ladder of the tape's
//! [`JitterPolicy`](ad_core::JitterPolicy), maths.md section 2) with
//! `alpha = Ky^-1 y`.
//!
//! # Gradient
//!
//! With cotangent `g` and `G = g/2 (W - alpha alpha^T)`, `W = Ky^-1`:
//!
//! - `dsn2 = tr G`, `dsf2 = sum_ij G_ij r(t_ij)`, `dy = g alpha`;
//! - with `T_ij = G_ij sf2 r'(t_ij)`: `dl_k = -2 / l_k^3 sum_ij T_ij (x_ik - x_jk)^2`
//!   and `dx_ik = 4 / l_k^2 sum_j T_ij (x_ik - x_jk)`.
//!
//! `W` is formed from the factor (`L^-1`, then `L^-T L^-1`, lower triangles
//! only): the gradient is a full trace against every `dK/dtheta`, so the
//! inverse itself is the quantity wanted. Everything else runs over the
//! lower triangle once, without building any other `n x n` matrix.
//!
//! # Cost and memory
//!
//! One Cholesky (`n^3/3` flops) forward, one triangular inverse and one
//! triangular product (`2 n^3/3`) backward, plus `O(n^2 d)` for the kernel.
//! [`MarginalLikelihood::with_two_threads`] splits the backward's inverse
//! over two threads of the rayon pool from `n = 512` (two independent halves
//! of equal work, see `inverse.rs`); off by default.
//! The node saves two `n x n` matrices on the tape (`K`, and the factor
//! that its first backward pass turns into `W` in place) and takes a third
//! as a temporary (the rebuild buffer of the jitter ladder forward, `L^-1`
//! backward), all from the tape's pool: an optimiser that clears and reuses
//! one tape allocates nothing after its first pass (no page faults at large
//! `n`; `tests/allocations/` counts).

use ad_core::linalg::cholesky_solve_in_place;
use ad_core::{AdError, CustomBackward, CustomForward, CustomOp, Tape, Var};
use faer::{Mat, MatRef, Par};

use crate::chol::cholesky_lower_in_place;
use crate::error::{GpError, Result};
use crate::kernel::dense::{apply_profile, inverse_squares_into, row_into, scaled_sqdist_col};
use crate::kernel::op::read_kernel_vars;
use crate::kernel::{Kernel, KernelVars, with_profile};
use crate::util::col;

/// The hyperparameters of one GP as nodes of a tape (natural, positive
/// values; see [`crate::transform`] for how an optimiser reaches them).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GpVars {
    /// ARD lengthscales `l`, `1 x d`.
    pub lengthscales: Var,
    /// Signal variance `sf2`, `1 x 1`.
    pub signal_variance: Var,
    /// Noise variance `sn2`, `1 x 1`.
    pub noise_variance: Var,
}

impl GpVars {
    /// The kernel part.
    pub fn kernel(&self) -> KernelVars {
        KernelVars {
            lengthscales: self.lengthscales,
            signal_variance: self.signal_variance,
        }
    }
}

/// A reusable fused negative-log-marginal-likelihood operation.
///
/// Each call of [`neg_log_marginal_likelihood`](Self::neg_log_marginal_likelihood)
/// records one node whose buffers are saved on the tape (module docs): the
/// value is only configuration, and one value may record any number of
/// nodes on one tape.
///
/// ```
/// use ad_core::Tape;
/// use gp::{GpVars, KernelKind, MarginalLikelihood};
///
/// let mut tape = Tape::new();
/// let x = tape.constant(faer::mat![[0.0], [0.4], [1.1]]);
/// let y = tape.constant(faer::mat![[0.2], [0.5], [-0.1]]);
/// let vars = GpVars {
///     lengthscales: tape.param(faer::mat![[0.7]]),
///     signal_variance: tape.param_scalar(1.0),
///     noise_variance: tape.param_scalar(0.01),
/// };
/// let mll = MarginalLikelihood::new();
/// let nlml = mll.neg_log_marginal_likelihood(&mut tape, &KernelKind::SquaredExponential, x, y, &vars)?;
/// tape.backward(nlml)?;
/// assert!(tape.grad(vars.noise_variance).is_some());
/// # Ok::<(), gp::GpError>(())
/// ```
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MarginalLikelihood {
    two_threads: bool,
}

impl MarginalLikelihood {
    /// The default configuration (one thread in the backward pass).
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the backward pass may split `W = Ky^-1` over two threads of
    /// the rayon pool (from `n = 512`, when the pool has two threads or
    /// more). Default: no — the models train their outputs in parallel
    /// already, and on the shared 2-core machine of the benchmarks the split
    /// was not faster (`docs/performance.md`); it is for one large GP on an
    /// otherwise idle machine. The result is the same either way up to
    /// rounding.
    pub fn with_two_threads(mut self, allow: bool) -> Self {
        self.two_threads = allow;
        self
    }

    /// Records `-log p(y | X, l, sf2, sn2)` (`1 x 1`, including the
    /// `n/2 log(2 pi)` constant) as one node. `x` is `n x d`, `y` is
    /// `n x 1`; gradients flow to every argument that is a parameter or
    /// depends on one (so a network in front of `x` is trained through it).
    pub fn neg_log_marginal_likelihood<K: Kernel>(
        &self,
        tape: &mut Tape,
        kernel: &K,
        x: Var,
        y: Var,
        hypers: &GpVars,
    ) -> Result<Var> {
        let (n, d) = tape.shape(x)?;
        if n == 0 {
            return Err(GpError::NoData {
                what: "training inputs",
            });
        }
        let sy = tape.shape(y)?;
        if sy != (n, 1) {
            return Err(GpError::DimensionMismatch {
                what: "rows of the targets (an n x 1 column)",
                expected: n,
                got: if sy.1 == 1 { sy.0 } else { sy.0 * sy.1 },
            });
        }
        let sf2 = read_kernel_vars(tape, d, hypers.kernel())?;
        let sn2 = read_noise(tape, hypers.noise_variance)?;
        if !(sf2 > 0.0) {
            return Err(GpError::InvalidHyperparameter {
                name: "signal_variance".into(),
                value: sf2,
                reason: "must be positive in the marginal likelihood".into(),
            });
        }
        let inputs = [x, y, hypers.lengthscales, hypers.signal_variance, hypers.noise_variance];
        let two_threads = self.two_threads;
        with_profile!(*kernel, |k| tape.custom(FusedNlml { kernel: k.clone() }, inputs, |f| {
            forward(f, k, sf2, sn2, two_threads)
        }))
    }
}

/// [`MarginalLikelihood::neg_log_marginal_likelihood`] with the default
/// configuration.
pub fn neg_log_marginal_likelihood<K: Kernel>(
    tape: &mut Tape,
    kernel: &K,
    x: Var,
    y: Var,
    hypers: &GpVars,
) -> Result<Var> {
    MarginalLikelihood::new().neg_log_marginal_likelihood(tape, kernel, x, y, hypers)
}

fn read_noise(tape: &Tape, v: Var) -> Result<f64> {
    let s = tape.value(v)?;
    if s.nrows() != 1 || s.ncols() != 1 {
        return Err(GpError::DimensionMismatch {
            what: "entries of the noise variance (1 x 1)",
            expected: 1,
            got: s.nrows() * s.ncols(),
        });
    }
    let sn2 = s[(0, 0)];
    if !(sn2 >= 0.0 && sn2.is_finite()) {
        return Err(GpError::InvalidHyperparameter {
            name: "noise_variance".into(),
            value: sn2,
            reason: "must be non-negative and finite".into(),
        });
    }
    Ok(sn2)
}

/// Indices of the node's saved matrices: `K` (lower triangle).
const K: usize = 0;
/// The factor `L`, replaced by `W = Ky^-1` (lower triangles) in the first
/// backward pass.
const FACTOR: usize = 1;
/// `alpha = Ky^-1 y`, `n x 1`.
const ALPHA: usize = 2;
/// `1 / l_k^2`, `d x 1`.
const INV: usize = 3;
/// `[inverted, two_threads]`: whether `FACTOR` holds `W` already, and
/// whether the inversion may use two threads.
const STATE: usize = 4;

/// Fills `K` and `Ky` (lower triangles), factorises, solves for `alpha`,
/// saves them (indices above) and returns the `1 x 1` value.
fn forward<K: Kernel>(
    f: &mut CustomForward<'_>,
    kernel: &K,
    sf2: f64,
    sn2: f64,
    two_threads: bool,
) -> Result<Mat<f64>> {
    let (x, y, l) = (f.input(0), f.input(1), f.input(2));
    crate::util::check_finite("training inputs", x)?;
    crate::util::check_finite("training targets", y)?;
    let (n, d) = (x.nrows(), x.ncols());
    let mut inv = f.take(d, 1);
    inverse_squares_into(inv.col_as_slice_mut(0), l);
    let mut kmat = f.take(n, n);
    let mut factor = f.take(n, n);
    let mut xj = f.take(d, 1);
    fill_gram(
        kernel,
        &mut kmat,
        &mut factor,
        x,
        inv.col_as_slice(0),
        sf2,
        sn2,
        xj.col_as_slice_mut(0),
    );
    f.give(xj);
    // Rung 0 in place; the ladder rebuilds `Ky` from `K` into `spare`.
    let mut spare = f.take(n, n);
    let rebuild = |dst: &mut Mat<f64>| {
        for j in 0..n {
            let src = &kmat.col_as_slice(j)[j..];
            let out = &mut dst.col_as_slice_mut(j)[j..];
            out.copy_from_slice(src);
            out[0] += sn2;
        }
    };
    let policy = f.jitter_policy();
    let factored = cholesky_lower_in_place(
        &mut factor,
        &mut spare,
        rebuild,
        policy,
        f.scratch(),
        "gp marginal likelihood",
    );
    f.give(spare);
    factored?;
    let mut alpha = f.take(n, 1);
    alpha.copy_from(y);
    cholesky_solve_in_place(factor.as_ref(), alpha.as_mut(), Par::Seq);
    let mut quad = 0.0;
    let mut logdet = 0.0;
    for i in 0..n {
        quad += y[(i, 0)] * alpha[(i, 0)];
        logdet += factor[(i, i)].ln();
    }
    let value = 0.5 * quad + logdet + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    f.save(kmat);
    f.save(factor);
    f.save(alpha);
    f.save(inv);
    f.save_scalars(&[0.0, if two_threads { 1.0 } else { 0.0 }]);
    let mut out = f.take(1, 1);
    out[(0, 0)] = value;
    Ok(out)
}

/// `K` and `Ky = K + sn2 I`, lower triangles, one kernel evaluation per pair;
/// `xj` (`d` entries) is workspace.
fn fill_gram<K: Kernel>(
    kernel: &K,
    k: &mut Mat<f64>,
    ky: &mut Mat<f64>,
    x: MatRef<'_, f64>,
    inv: &[f64],
    sf2: f64,
    sn2: f64,
    xj: &mut [f64],
) {
    let n = x.nrows();
    let diag = sf2 * kernel.correlation(0.0);
    for j in 0..n {
        row_into(xj, x, j);
        let kj = &mut k.col_as_slice_mut(j)[j..];
        scaled_sqdist_col(kj, x, j, xj, inv);
        apply_profile(kernel, kj, sf2);
        kj[0] = diag;
        let fj = &mut ky.col_as_slice_mut(j)[j..];
        fj.copy_from_slice(kj);
        fj[0] += sn2;
    }
}

/// Replaces the factor `L` by the lower triangle of `W = L^-T L^-1`, with
/// `z` (`n x n`) for `L^-1` (split over two threads from `n = 512` when
/// allowed).
fn invert(factor: &mut Mat<f64>, z: &mut Mat<f64>, allow_two: bool) {
    let n = factor.nrows();
    let two = allow_two && crate::inverse::use_two_threads(n);
    crate::inverse::invert_lower(z.as_mut(), factor.as_ref(), two);
    crate::inverse::lauum_lower(factor.as_mut(), z.as_ref(), two);
}

/// The backward half of the fused node (a zero-sized op for the built-in
/// kernels: everything it needs is saved on the node).
struct FusedNlml<K> {
    kernel: K,
}

/// Gradients of the contraction, in natural units (the lengthscales' in the
/// workspace: `sum_ij T_ij (x_ik - x_jk)^2` per input dimension).
struct Contraction {
    d_sf2: f64,
    d_sn2: f64,
}

const LANES: usize = 8;

/// One pass over the lower triangle of `W` and `K`: every gradient but the
/// one of `y`. `gx` (`n x d`), when given, receives the input gradient;
/// `work` (`2 n + 3 d` entries) is workspace.
#[allow(clippy::too_many_arguments)]
fn contract<K: Kernel>(
    kernel: &K,
    w: &Mat<f64>,
    kmat: &Mat<f64>,
    alpha: &[f64],
    x: MatRef<'_, f64>,
    inv: &[f64],
    sf2: f64,
    s: f64,
    mut gx: Option<&mut Mat<f64>>,
    work: &mut [f64],
) -> Contraction {
    let n = x.nrows();
    let d = x.ncols();
    let (t, work) = work.split_at_mut(n);
    let (tw, work) = work.split_at_mut(n);
    let (xj, work) = work.split_at_mut(d);
    let (gxj, work) = work.split_at_mut(d);
    let d_inv_raw = &mut work[..d];
    d_inv_raw.fill(0.0);
    let mut d_sf2_k = 0.0; // sum of c_ij K_ij, divided by sf2 at the end
    let mut d_sn2 = 0.0;
    let inv_sf2 = 1.0 / sf2;
    for j in 0..n {
        let aj = alpha[j];
        let wcol = w.col_as_slice(j);
        let kcol = kmat.col_as_slice(j);
        // Diagonal: G_jj = s/2 (W_jj - alpha_j^2); r(0) = 1, no distance terms.
        let gjj = 0.5 * s * (wcol[j] - aj * aj);
        d_sn2 += gjj;
        d_sf2_k += gjj * kcol[j];
        let start = j + 1;
        if start == n {
            continue;
        }
        let len = n - start;
        row_into(xj, x, j);
        let tj = &mut t[..len];
        scaled_sqdist_col(tj, x, start, xj, inv);
        // Off-diagonal pairs (i > j) count twice: c_ij = s (W_ij - alpha_i alpha_j).
        let (wt, kt, at) = (&wcol[start..], &kcol[start..], &alpha[start..]);
        let twj = &mut tw[..len];
        let mut acc = [0.0; LANES];
        let chunks = len / LANES * LANES;
        for c0 in (0..chunks).step_by(LANES) {
            for l in 0..LANES {
                let i = c0 + l;
                let c = s * (wt[i] - at[i] * aj);
                acc[l] += c * kt[i];
                twj[i] = c * sf2 * kernel.correlation_slope(tj[i], kt[i] * inv_sf2);
            }
        }
        let mut tail_acc = 0.0;
        for i in chunks..len {
            let c = s * (wt[i] - at[i] * aj);
            tail_acc += c * kt[i];
            twj[i] = c * sf2 * kernel.correlation_slope(tj[i], kt[i] * inv_sf2);
        }
        d_sf2_k += acc.iter().sum::<f64>() + tail_acc;
        for k in 0..d {
            let (xk, xjk) = (&col(x, k)[start..], xj[k]);
            let mut acc_l = [0.0; LANES];
            let mut acc_w = [0.0; LANES];
            for c0 in (0..chunks).step_by(LANES) {
                for l in 0..LANES {
                    let i = c0 + l;
                    let diff = xk[i] - xjk;
                    let wv = twj[i] * diff;
                    acc_w[l] += wv;
                    acc_l[l] += wv * diff;
                }
            }
            let (mut sl, mut sw) = (0.0, 0.0);
            for i in chunks..len {
                let diff = xk[i] - xjk;
                let wv = twj[i] * diff;
                sw += wv;
                sl += wv * diff;
            }
            d_inv_raw[k] += acc_l.iter().sum::<f64>() + sl;
            gxj[k] = acc_w.iter().sum::<f64>() + sw;
            if let Some(g) = gx.as_deref_mut() {
                let two_s = 2.0 * inv[k];
                let gcol = &mut g.col_as_slice_mut(k)[start..];
                for i in 0..len {
                    gcol[i] += two_s * twj[i] * (xk[i] - xjk);
                }
            }
        }
        if let Some(g) = gx.as_deref_mut() {
            for k in 0..d {
                g[(j, k)] -= 2.0 * inv[k] * gxj[k];
            }
        }
    }
    Contraction {
        d_sf2: d_sf2_k * inv_sf2,
        d_sn2,
    }
}

impl<K: Kernel> CustomOp for FusedNlml<K> {
    fn name(&self) -> &'static str {
        "gp marginal likelihood"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        if ctx.inputs().len() != 5 || saved.len() != 5 {
            return Err(AdError::LengthMismatch {
                what: "gp marginal likelihood inputs and saved matrices",
                expected: 10,
                got: ctx.inputs().len() + saved.len(),
            });
        }
        let s = ctx.grad_output()[(0, 0)];
        let (x, l) = (ctx.input(0), ctx.input(2));
        let (sf2, n, d) = (ctx.input(3)[(0, 0)], x.nrows(), x.ncols());
        if saved[STATE][(0, 0)] == 0.0 {
            let two_threads = saved[STATE][(0, 1)] != 0.0;
            let mut z = ctx.take(n, n);
            invert(&mut saved[FACTOR], &mut z, two_threads);
            ctx.give(z);
            saved[STATE][(0, 0)] = 1.0;
        }
        let (kmat, w) = (&saved[K], &saved[FACTOR]);
        let (alpha, inv) = (saved[ALPHA].col_as_slice(0), saved[INV].col_as_slice(0));
        let mut gx = ctx.inputs().requires_grad(0).then(|| ctx.take_zeroed(n, d));
        let mut work = ctx.take(2 * n + 3 * d, 1);
        let c = contract(
            &self.kernel,
            w,
            kmat,
            alpha,
            x,
            inv,
            sf2,
            s,
            gx.as_mut(),
            work.col_as_slice_mut(0),
        );
        if let (Some(mut dst), Some(src)) = (ctx.grad(0), gx.as_ref()) {
            for k in 0..d {
                for i in 0..n {
                    dst[(i, k)] += src[(i, k)];
                }
            }
        }
        if let Some(gx) = gx {
            ctx.give(gx);
        }
        if let Some(mut gy) = ctx.grad(1) {
            for i in 0..n {
                gy[(i, 0)] += s * alpha[i];
            }
        }
        if let Some(mut gl) = ctx.grad(2) {
            let d_inv_raw = &work.col_as_slice(0)[2 * n + 2 * d..];
            for k in 0..d {
                let lk = l[(0, k)];
                gl[(0, k)] += -2.0 * d_inv_raw[k] / (lk * lk * lk);
            }
        }
        ctx.give(work);
        if let Some(mut gs) = ctx.grad(3) {
            gs[(0, 0)] += c.d_sf2;
        }
        if let Some(mut gn) = ctx.grad(4) {
            gn[(0, 0)] += c.d_sn2;
        }
        Ok(())
    }
}
