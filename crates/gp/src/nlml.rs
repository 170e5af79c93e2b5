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
//! The node keeps three `n x n` buffers (`K`, the factor that becomes `W`,
//! and `L^-1`) in a workspace owned by the [`MarginalLikelihood`] value:
//! reusing that value across the iterations of an optimiser keeps the
//! buffers (no allocation, no page faults at large `n`).

use std::sync::{Arc, Mutex, MutexGuard};

use ad_core::linalg::{Scratch, cholesky_solve_in_place};
use ad_core::{AdError, CustomOp, JitterPolicy, Tape, Var};
use faer::{Mat, MatMut, MatRef, Par};

use crate::chol::cholesky_lower_in_place;
use crate::error::{GpError, Result};
use crate::kernel::dense::{apply_profile, columns, inverse_squares, row_into, scaled_sqdist_col};
use crate::kernel::op::read_kernel_vars;
use crate::kernel::{Kernel, KernelVars, with_profile};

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

struct Workspace {
    /// Which forward pass filled the buffers.
    generation: u64,
    /// Lower triangle of `K` (without noise).
    k: Mat<f64>,
    /// Lower triangle of `L`, replaced by that of `W = Ky^-1` in the backward.
    factor: Mat<f64>,
    /// `L^-1` during the backward; a rebuild buffer when jitter is needed.
    z: Mat<f64>,
    /// `Ky^-1 y`.
    alpha: Mat<f64>,
    /// Whether `factor` holds `W` already.
    inverted: bool,
    jitter: f64,
    scratch: Scratch,
}

impl Default for Workspace {
    fn default() -> Self {
        Self {
            generation: 0,
            k: Mat::zeros(0, 0),
            factor: Mat::zeros(0, 0),
            z: Mat::zeros(0, 0),
            alpha: Mat::zeros(0, 0),
            inverted: false,
            jitter: 0.0,
            scratch: Scratch::default(),
        }
    }
}

/// A reusable fused negative-log-marginal-likelihood operation.
///
/// Each call of [`neg_log_marginal_likelihood`](Self::neg_log_marginal_likelihood)
/// records one node; the value keeps the `n x n` buffers between calls.
/// Use one value per likelihood that is alive on a tape at the same time
/// (e.g. one per output dimension): a node whose buffers were taken over by
/// a later call recomputes its factorisation in the backward pass, which is
/// correct but slower.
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
#[derive(Clone, Default)]
pub struct MarginalLikelihood {
    workspace: Arc<Mutex<Workspace>>,
    two_threads: bool,
}

impl std::fmt::Debug for MarginalLikelihood {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ws = lock(&self.workspace);
        f.debug_struct("MarginalLikelihood")
            .field("n", &ws.k.nrows())
            .field("generation", &ws.generation)
            .finish()
    }
}

fn lock(ws: &Mutex<Workspace>) -> MutexGuard<'_, Workspace> {
    // A panic while holding the lock leaves buffers that are rebuilt anyway.
    ws.lock().unwrap_or_else(|e| e.into_inner())
}

/// Everything the forward pass reads, in plain values.
struct Inputs<'a> {
    x: MatRef<'a, f64>,
    y: MatRef<'a, f64>,
    ls: Vec<f64>,
    sf2: f64,
    sn2: f64,
}

impl MarginalLikelihood {
    /// A fresh operation with empty buffers.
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

    /// The absolute jitter added to the diagonal by the last forward pass
    /// (0 when the plain factorisation succeeded).
    pub fn last_jitter(&self) -> f64 {
        lock(&self.workspace).jitter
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
        let (ls, sf2) = read_kernel_vars(tape, d, hypers.kernel())?;
        let sn2 = read_noise(tape, hypers.noise_variance)?;
        if !(sf2 > 0.0) {
            return Err(GpError::InvalidHyperparameter {
                name: "signal_variance".into(),
                value: sf2,
                reason: "must be positive in the marginal likelihood".into(),
            });
        }
        let policy = tape.jitter_policy().clone();
        let (value, generation) = {
            let inputs = Inputs {
                x: tape.value(x)?,
                y: tape.value(y)?,
                ls,
                sf2,
                sn2,
            };
            crate::util::check_finite("training inputs", inputs.x)?;
            crate::util::check_finite("training targets", inputs.y)?;
            let mut ws = lock(&self.workspace);
            let generation = ws.generation.wrapping_add(1);
            let value = forward(&mut ws, kernel, &inputs, &policy)?;
            ws.generation = generation;
            (value, generation)
        };
        let op = FusedNlml {
            kernel: kernel.clone(),
            workspace: Arc::clone(&self.workspace),
            generation,
            policy,
            two_threads: self.two_threads,
        };
        let out = Mat::from_fn(1, 1, |_, _| value);
        Ok(tape.custom(
            &[x, y, hypers.lengthscales, hypers.signal_variance, hypers.noise_variance],
            out,
            Box::new(op),
        )?)
    }
}

/// [`MarginalLikelihood::neg_log_marginal_likelihood`] with fresh buffers:
/// convenient for one-off evaluations and small `n`.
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

fn resize(m: &mut Mat<f64>, r: usize, c: usize) {
    if m.nrows() != r || m.ncols() != c {
        *m = Mat::zeros(r, c);
    }
}

/// Fills `K` and `Ky` (lower triangles), factorises, solves for `alpha`,
/// returns the value.
fn forward<K: Kernel>(
    ws: &mut Workspace,
    kernel: &K,
    inp: &Inputs<'_>,
    policy: &JitterPolicy,
) -> std::result::Result<f64, AdError> {
    let n = inp.x.nrows();
    resize(&mut ws.k, n, n);
    resize(&mut ws.factor, n, n);
    resize(&mut ws.alpha, n, 1);
    let inv = inverse_squares(&inp.ls);
    with_profile!(*kernel, |k| fill_gram(
        k,
        &mut ws.k,
        &mut ws.factor,
        inp.x,
        &inv,
        inp.sf2,
        inp.sn2
    ));
    ws.jitter = factorize(ws, inp.sn2, policy)?;
    ws.inverted = false;
    ws.alpha.copy_from(inp.y);
    cholesky_solve_in_place(ws.factor.as_ref(), ws.alpha.as_mut(), Par::Seq);
    let mut quad = 0.0;
    let mut logdet = 0.0;
    for i in 0..n {
        quad += inp.y[(i, 0)] * ws.alpha[(i, 0)];
        logdet += ws.factor[(i, i)].ln();
    }
    Ok(0.5 * quad + logdet + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln())
}

/// `K` and `Ky = K + sn2 I`, lower triangles, one kernel evaluation per pair.
fn fill_gram<K: Kernel>(
    kernel: &K,
    k: &mut Mat<f64>,
    ky: &mut Mat<f64>,
    x: MatRef<'_, f64>,
    inv: &[f64],
    sf2: f64,
    sn2: f64,
) {
    let n = x.nrows();
    let x_cols = columns(x);
    let mut xj = vec![0.0; x.ncols()];
    let mut tails: Vec<&[f64]> = Vec::with_capacity(x_cols.len());
    let diag = sf2 * kernel.correlation(0.0);
    for j in 0..n {
        row_into(&mut xj, x, j);
        tails.clear();
        tails.extend(x_cols.iter().map(|c| &c[j..]));
        let kj = &mut k.col_as_slice_mut(j)[j..];
        scaled_sqdist_col(kj, &tails, &xj, inv);
        apply_profile(kernel, kj, sf2);
        kj[0] = diag;
        let fj = &mut ky.col_as_slice_mut(j)[j..];
        fj.copy_from_slice(kj);
        fj[0] += sn2;
    }
}

/// Factorises `ws.factor` (holding `Ky`) in place; on failure the jitter
/// ladder runs on `Ky` rebuilt from `K`.
fn factorize(ws: &mut Workspace, sn2: f64, policy: &JitterPolicy) -> std::result::Result<f64, AdError> {
    let Workspace {
        k, factor, z, scratch, ..
    } = ws;
    let rebuild = |dst: &mut Mat<f64>| {
        for j in 0..k.nrows() {
            let src = &k.col_as_slice(j)[j..];
            let out = &mut dst.col_as_slice_mut(j)[j..];
            out.copy_from_slice(src);
            out[0] += sn2;
        }
    };
    cholesky_lower_in_place(factor, z, rebuild, policy, scratch, "gp marginal likelihood")
}

/// Replaces the factor `L` by the lower triangle of `W = L^-T L^-1`
/// (split over two threads from `n = 512` when allowed).
fn invert(ws: &mut Workspace, allow_two: bool) {
    let n = ws.factor.nrows();
    resize(&mut ws.z, n, n);
    let two = allow_two && crate::inverse::use_two_threads(n);
    crate::inverse::invert_lower(ws.z.as_mut(), ws.factor.as_ref(), two);
    crate::inverse::lauum_lower(ws.factor.as_mut(), ws.z.as_ref(), two);
    ws.inverted = true;
}

/// The backward half of the fused node.
struct FusedNlml<K> {
    kernel: K,
    workspace: Arc<Mutex<Workspace>>,
    generation: u64,
    policy: JitterPolicy,
    two_threads: bool,
}

/// Gradients of the contraction, in natural units.
struct Contraction {
    d_sf2: f64,
    d_sn2: f64,
    /// `sum_ij T_ij (x_ik - x_jk)^2` per input dimension.
    d_inv_raw: Vec<f64>,
}

const LANES: usize = 8;

/// One pass over the lower triangle of `W` and `K`: every gradient but the
/// one of `y`. `gx` (`n x d`), when given, receives the input gradient.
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
) -> Contraction {
    let n = x.nrows();
    let d = x.ncols();
    let x_cols = columns(x);
    let mut xj = vec![0.0; d];
    let mut t = vec![0.0; n];
    let mut tw = vec![0.0; n];
    let mut tails: Vec<&[f64]> = Vec::with_capacity(d);
    let mut d_sf2_k = 0.0; // sum of c_ij K_ij, divided by sf2 at the end
    let mut d_sn2 = 0.0;
    let mut d_inv_raw = vec![0.0; d];
    let mut gxj = vec![0.0; d];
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
        row_into(&mut xj, x, j);
        tails.clear();
        tails.extend(x_cols.iter().map(|c| &c[start..]));
        let tj = &mut t[..len];
        scaled_sqdist_col(tj, &tails, &xj, inv);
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
            let (xk, xjk) = (tails[k], xj[k]);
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
        d_inv_raw,
    }
}

impl<K: Kernel> CustomOp for FusedNlml<K> {
    fn name(&self) -> &'static str {
        "gp marginal likelihood"
    }

    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let [x, y, l, sf2, sn2] = inputs else {
            return Err(AdError::LengthMismatch {
                what: "gp marginal likelihood inputs",
                expected: 5,
                got: inputs.len(),
            });
        };
        let s = g[(0, 0)];
        let d = x.ncols();
        let ls: Vec<f64> = (0..d).map(|k| l[(0, k)]).collect();
        let (sf2, sn2) = (sf2[(0, 0)], sn2[(0, 0)]);
        let mut ws = lock(&self.workspace);
        if ws.generation != self.generation {
            // A later forward pass took the buffers over: redo ours.
            let inp = Inputs {
                x: *x,
                y: *y,
                ls: ls.clone(),
                sf2,
                sn2,
            };
            forward(&mut ws, &self.kernel, &inp, &self.policy)?;
            ws.generation = self.generation;
        }
        if !ws.inverted {
            invert(&mut ws, self.two_threads);
        }
        let inv = inverse_squares(&ls);
        let mut gx = grads[0].is_some().then(|| Mat::<f64>::zeros(x.nrows(), d));
        let ws = &*ws;
        let alpha = ws.alpha.col_as_slice(0);
        let c = with_profile!(self.kernel, |k| contract(
            k,
            &ws.factor,
            &ws.k,
            alpha,
            *x,
            &inv,
            sf2,
            s,
            gx.as_mut()
        ));
        if let (Some(dst), Some(src)) = (grads[0].as_mut(), gx.as_ref()) {
            for k in 0..d {
                for i in 0..x.nrows() {
                    dst[(i, k)] += src[(i, k)];
                }
            }
        }
        if let Some(gy) = grads[1].as_mut() {
            for i in 0..alpha.len() {
                gy[(i, 0)] += s * alpha[i];
            }
        }
        if let Some(gl) = grads[2].as_mut() {
            for k in 0..d {
                gl[(0, k)] += -2.0 * c.d_inv_raw[k] / (ls[k] * ls[k] * ls[k]);
            }
        }
        if let Some(gs) = grads[3].as_mut() {
            gs[(0, 0)] += c.d_sf2;
        }
        if let Some(gn) = grads[4].as_mut() {
            gn[(0, 0)] += c.d_sn2;
        }
        Ok(())
    }
}
