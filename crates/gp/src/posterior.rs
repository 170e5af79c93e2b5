//! The posterior of an exact GP: the Cholesky factor `L` of
//! `Ky = K + sn2 I` and `beta = Ky^-1 y` (maths.md section 2), with predictions
//! on and off the tape.
//!
//! For test inputs `X*` (`m x d`), `k* = k(X, X*)` (`n x m`) and
//! `V = L^-1 k*`:
//!
//! - mean `m(x*_j) = k*_j^T beta`;
//! - latent variance `v(x*_j) = sf2 - |V_j|^2` (clamped at 0 against
//!   rounding; add `sn2` for a noisy observation);
//! - latent covariance `k(X*, X*) - V^T V`.
//!
//! On the tape, one node per call holds `X`, `L` and `beta` by reference
//! (they are constants for propagation, maths.md section 3); only the test
//! inputs carry gradient. With `Q = L^-T V = Ky^-1 k*` and output
//! cotangents `gm`, `gv`, the cotangent of `k*^T` is
//! `G_ji = gm_j beta_i - 2 gv_j Q_ij`, then the kernel backward of
//! [`crate::kernel`] maps it to the test inputs.

use std::sync::Arc;

use ad_core::linalg::{Scratch, cholesky_solve_in_place};
use ad_core::{CustomBackward, CustomOp, JitterPolicy, Tape, Var};
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::{Accum, Mat, MatRef, Par};

use crate::chol::cholesky_lower_in_place;
use crate::data::{Standardization, validate_test};
use crate::error::{GpError, Result};
use crate::hyper::Hyperparameters;
use crate::kernel::dense::{cross_into, gram_lower_into, inverse_squares, row_into, scaled_sqdist_col};
use crate::kernel::{Kernel, KernelKind};
use crate::util::col;

/// The cached posterior of one GP output, in model units.
#[derive(Debug, Clone)]
pub struct Posterior<K: Kernel = KernelKind> {
    kernel: K,
    inputs: Mat<f64>,
    targets: Mat<f64>,
    hypers: Hyperparameters,
    inv_l2: Vec<f64>,
    factor: Mat<f64>,
    beta: Mat<f64>,
    jitter: f64,
    output: usize,
}

impl<K: Kernel> Posterior<K> {
    /// Factorises `Ky` for `inputs` (`n x d`), `targets` (`n x 1`) and
    /// `hypers` with the jitter ladder of `policy`.
    pub fn new(
        kernel: K,
        inputs: Mat<f64>,
        targets: Mat<f64>,
        hypers: Hyperparameters,
        policy: &JitterPolicy,
    ) -> Result<Self> {
        Self::for_output(kernel, inputs, targets, hypers, policy, 0)
    }

    /// As [`new`](Self::new), naming output dimension `output` in errors.
    pub(crate) fn for_output(
        kernel: K,
        inputs: Mat<f64>,
        targets: Mat<f64>,
        hypers: Hyperparameters,
        policy: &JitterPolicy,
        output: usize,
    ) -> Result<Self> {
        crate::data::validate_training(inputs.as_ref(), targets.as_ref(), 1)?;
        hypers.validate(inputs.ncols())?;
        let inv_l2 = inverse_squares(&hypers.lengthscales);
        let n = inputs.nrows();
        let mut factor = Mat::zeros(n, n);
        let (sf2, sn2) = (hypers.signal_variance, hypers.noise_variance);
        gram_lower_into(&kernel, &mut factor, inputs.as_ref(), &inv_l2, sf2, sn2);
        let mut spare = Mat::zeros(0, 0);
        let rebuild = |m: &mut Mat<f64>| gram_lower_into(&kernel, m, inputs.as_ref(), &inv_l2, sf2, sn2);
        let jitter = cholesky_lower_in_place(
            &mut factor,
            &mut spare,
            rebuild,
            policy,
            &mut Scratch::default(),
            "gp posterior",
        )
        .map_err(|e| GpError::from_ad(e, output))?;
        let mut beta = targets.clone();
        cholesky_solve_in_place(factor.as_ref(), beta.as_mut(), Par::Seq);
        Ok(Self {
            kernel,
            inputs,
            targets,
            hypers,
            inv_l2,
            factor,
            beta,
            jitter,
            output,
        })
    }

    /// The kernel.
    pub fn kernel(&self) -> &K {
        &self.kernel
    }

    /// Training inputs `X` (`n x d`, model units).
    pub fn inputs(&self) -> MatRef<'_, f64> {
        self.inputs.as_ref()
    }

    /// Training targets `y` (`n x 1`, model units).
    pub fn targets(&self) -> MatRef<'_, f64> {
        self.targets.as_ref()
    }

    /// The hyperparameters (model units).
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hypers
    }

    /// The lower Cholesky factor `L` of `Ky = K + (sn2 + jitter) I` (its
    /// strict upper triangle is zero).
    pub fn factor(&self) -> MatRef<'_, f64> {
        self.factor.as_ref()
    }

    /// `beta = Ky^-1 y` (`n x 1`).
    pub fn beta(&self) -> MatRef<'_, f64> {
        self.beta.as_ref()
    }

    /// The absolute jitter the factorisation needed (0 usually).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.inputs.nrows()
    }

    /// Whether there are no training points (never true for a built posterior).
    pub fn is_empty(&self) -> bool {
        self.inputs.nrows() == 0
    }

    /// Input dimension `d`.
    pub fn input_dim(&self) -> usize {
        self.inputs.ncols()
    }

    /// `k(X, X*)` (`n x m`) for test inputs in model units.
    fn cross(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let mut kst = Mat::zeros(self.len(), x.nrows());
        cross_into(
            &self.kernel,
            kst.as_mut(),
            self.inputs.as_ref(),
            x,
            &self.inv_l2,
            self.hypers.signal_variance,
        );
        kst
    }

    /// Mean and latent variance from `k* = k(X, X*)` (`n x m`). Returns
    /// `(mean, variance, V)` with `V = L^-1 k*` (computed in place of `kst`).
    fn moments(&self, kst: Mat<f64>) -> (Vec<f64>, Vec<f64>, Mat<f64>) {
        let m = kst.ncols();
        let mut v = kst;
        let mut mean = vec![0.0; m];
        let beta = self.beta.col_as_slice(0);
        for (j, mj) in mean.iter_mut().enumerate() {
            *mj = dot(v.col_as_slice(j), beta);
        }
        solve_lower_triangular_in_place(self.factor.as_ref(), v.as_mut(), Par::Seq);
        let sf2 = self.hypers.signal_variance;
        let var = (0..m)
            .map(|j| {
                let c = v.col_as_slice(j);
                (sf2 - dot(c, c)).max(0.0)
            })
            .collect();
        (mean, var, v)
    }

    /// Predictive mean and latent variance (model units) at the rows of `x`
    /// (`m x d`). Add [`Hyperparameters::noise_variance`] for a noisy
    /// observation.
    pub fn mean_and_variance(&self, x: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        validate_test(x, self.input_dim())?;
        let (mean, var, _) = self.moments(self.cross(x));
        Ok((mean, var))
    }

    /// The latent predictive covariance (`m x m`, model units) of the rows
    /// of `x`.
    pub fn covariance(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        validate_test(x, self.input_dim())?;
        let m = x.nrows();
        let mut v = self.cross(x);
        solve_lower_triangular_in_place(self.factor.as_ref(), v.as_mut(), Par::Seq);
        let mut c = Mat::zeros(m, m);
        cross_into(
            &self.kernel,
            c.as_mut(),
            x,
            x,
            &self.inv_l2,
            self.hypers.signal_variance,
        );
        faer::linalg::matmul::matmul(
            c.as_mut(),
            Accum::Add,
            v.as_ref().transpose(),
            v.as_ref(),
            -1.0,
            Par::Seq,
        );
        ad_core::linalg::symmetrize_in_place(c.as_mut());
        Ok(c)
    }

    /// The posterior with rows `x_new` (`k x d`) and targets `y_new`
    /// (`k x 1`, model units) appended, updating the factor by blocks in
    /// `O(n^2 k)` instead of refactorising. Falls back to a full
    /// factorisation when either factor needed jitter (so that the jitter
    /// stays uniform on the diagonal).
    pub fn extended(&self, x_new: MatRef<'_, f64>, y_new: MatRef<'_, f64>, policy: &JitterPolicy) -> Result<Self> {
        crate::data::validate_training(x_new, y_new, 1)?;
        if x_new.ncols() != self.input_dim() {
            return Err(GpError::DimensionMismatch {
                what: "columns of the appended inputs (the input dimension)",
                expected: self.input_dim(),
                got: x_new.ncols(),
            });
        }
        let (n0, k) = (self.len(), x_new.nrows());
        let n = n0 + k;
        let inputs = Mat::from_fn(n, self.input_dim(), |i, c| {
            if i < n0 {
                self.inputs[(i, c)]
            } else {
                x_new[(i - n0, c)]
            }
        });
        let targets = Mat::from_fn(n, 1, |i, _| {
            if i < n0 {
                self.targets[(i, 0)]
            } else {
                y_new[(i - n0, 0)]
            }
        });
        let full = || {
            Self::for_output(
                self.kernel.clone(),
                inputs.clone(),
                targets.clone(),
                self.hypers.clone(),
                policy,
                self.output,
            )
        };
        if self.jitter != 0.0 {
            return full();
        }
        let (sf2, sn2) = (self.hypers.signal_variance, self.hypers.noise_variance);
        // B = L^-1 K12 (n0 x k); S = K22 + sn2 I - B^T B.
        let mut b = self.cross(x_new);
        solve_lower_triangular_in_place(self.factor.as_ref(), b.as_mut(), Par::Seq);
        let mut s = Mat::zeros(k, k);
        gram_lower_into(&self.kernel, &mut s, x_new, &self.inv_l2, sf2, sn2);
        for j in 0..k {
            for i in j..k {
                s[(i, j)] -= dot(b.col_as_slice(i), b.col_as_slice(j));
            }
        }
        let mut spare = Mat::zeros(0, 0);
        let s_copy = s.clone();
        let factored = cholesky_lower_in_place(
            &mut s,
            &mut spare,
            |m| m.copy_from(&s_copy),
            &JitterPolicy::strict(),
            &mut Scratch::default(),
            "gp posterior update",
        );
        if factored.is_err() {
            return full();
        }
        let mut factor = Mat::zeros(n, n);
        factor
            .as_mut()
            .submatrix_mut(0, 0, n0, n0)
            .copy_from(self.factor.as_ref());
        factor
            .as_mut()
            .submatrix_mut(n0, 0, k, n0)
            .copy_from(b.as_ref().transpose());
        for j in 0..k {
            for i in j..k {
                factor[(n0 + i, n0 + j)] = s[(i, j)];
            }
        }
        let mut beta = targets.clone();
        cholesky_solve_in_place(factor.as_ref(), beta.as_mut(), Par::Seq);
        Ok(Self {
            kernel: self.kernel.clone(),
            inputs,
            targets,
            hypers: self.hypers.clone(),
            inv_l2: self.inv_l2.clone(),
            factor,
            beta,
            jitter: 0.0,
            output: self.output,
        })
    }

    /// Mean and variance at the test rows `x` (`m x d` node, model units) as
    /// nodes of `tape`, each `m x 1`; `noisy` adds the noise variance. Only
    /// `x` carries gradient.
    pub fn predict_on_tape(
        self: &Arc<Self>,
        tape: &mut Tape,
        x: Var,
        noisy: bool,
    ) -> Result<crate::predict::TapePrediction> {
        let part = TapePart {
            posterior: Arc::clone(self),
            standardization: None,
            noisy,
        };
        predict_parts_on_tape(tape, x, vec![part])
    }

    /// The mean alone at the test rows `x` (`m x d` node, model units), an
    /// `m x 1` node of `tape`: one cross-kernel and a dot product per row,
    /// none of the variance's `O(n^2)` triangular solves. Only `x` carries
    /// gradient.
    pub fn predict_mean_on_tape(self: &Arc<Self>, tape: &mut Tape, x: Var) -> Result<Var> {
        let part = TapePart {
            posterior: Arc::clone(self),
            standardization: None,
            noisy: false,
        };
        predict_part_means_on_tape(tape, x, vec![part])
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let chunks = a.len() / 4 * 4;
    for c0 in (0..chunks).step_by(4) {
        for l in 0..4 {
            acc[l] += a[c0 + l] * b[c0 + l];
        }
    }
    let mut s = acc[0] + acc[1] + acc[2] + acc[3];
    for i in chunks..a.len() {
        s += a[i] * b[i];
    }
    s
}

/// One output of a tape prediction: a posterior, the affine maps of its
/// model, and whether the noise is added.
pub(crate) struct TapePart<K: Kernel> {
    pub(crate) posterior: Arc<Posterior<K>>,
    pub(crate) standardization: Option<Standardization>,
    pub(crate) noisy: bool,
}

impl<K: Kernel> TapePart<K> {
    fn input_affine(&self, k: usize) -> (f64, f64) {
        self.standardization
            .as_ref()
            .map_or((0.0, 1.0), |s| (s.input_mean[k], s.input_scale[k]))
    }

    fn target_affine(&self) -> (f64, f64) {
        self.standardization
            .as_ref()
            .map_or((0.0, 1.0), |s| (s.target_mean, s.target_scale))
    }
}

/// The backward half of the prediction node: output `m x 2P` holding the
/// means of the `P` parts, then their variances (data units), or `m x P`
/// of means alone. The node saves, per part, the test inputs in model units
/// (`m x d`) and `k(X, X*)` (`n x m`), and with the variances
/// `Q = Ky^-1 k(X, X*)` (`n x m`) and a `1 x m` row of 0/1 flags telling
/// which variances were clamped at 0 (`SAVED_PER_PART` matrices, or 2).
struct PredictOp<K: Kernel> {
    parts: Vec<TapePart<K>>,
}

/// Saved matrices per part with the variances.
const SAVED_PER_PART: usize = 4;

impl<K: Kernel> CustomOp for PredictOp<K> {
    fn name(&self) -> &'static str {
        "gp prediction"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (m, g) = (ctx.input(0).nrows(), ctx.grad_output());
        let p = self.parts.len();
        let per = saved.len() / p.max(1);
        let Some(mut gx) = ctx.grad(0) else {
            return Ok(());
        };
        for (a, part) in self.parts.iter().enumerate() {
            let post = &part.posterior;
            let (xs, kst) = (&saved[a * per], &saved[a * per + 1]);
            let with_q = per == SAVED_PER_PART;
            let (n, d) = (post.len(), post.input_dim());
            let sf2 = post.hypers.signal_variance;
            let (_, ys) = part.target_affine();
            let beta = post.beta.col_as_slice(0);
            let x_in = post.inputs.as_ref();
            let mut xj = vec![0.0; d];
            let mut t = vec![0.0; n];
            let mut tt = vec![0.0; n];
            for j in 0..m {
                // Cotangents of the model-unit mean and latent variance.
                let gm = g[(j, a)] * ys;
                let q = (with_q && saved[a * per + 3][(0, j)] == 0.0).then(|| &saved[a * per + 2]);
                let gv = q.map_or(0.0, |_| g[(j, p + a)] * ys * ys);
                if gm == 0.0 && gv == 0.0 {
                    continue;
                }
                row_into(&mut xj, xs.as_ref(), j);
                scaled_sqdist_col(&mut t, x_in, 0, &xj, &post.inv_l2);
                let kc = kst.col_as_slice(j);
                let qc = q.map(|q| q.col_as_slice(j));
                for i in 0..n {
                    let gk = match qc {
                        Some(qc) => gm * beta[i] - 2.0 * gv * qc[i],
                        None => gm * beta[i],
                    };
                    tt[i] = gk * sf2 * post.kernel.correlation_slope(t[i], kc[i] / sf2);
                }
                for k in 0..d {
                    let (xk, xjk) = (col(x_in, k), xj[k]);
                    let mut acc = 0.0;
                    for i in 0..n {
                        acc += tt[i] * (xjk - xk[i]);
                    }
                    let (_, xsc) = part.input_affine(k);
                    gx[(j, k)] += 2.0 * post.inv_l2[k] * acc / xsc;
                }
            }
        }
        Ok(())
    }
}

/// Records the prediction of several parts at the rows of `x` (`m x d`,
/// data units): returns `(mean, variance)`, each `m x P`.
pub(crate) fn predict_parts_on_tape<K: Kernel>(
    tape: &mut Tape,
    x: Var,
    parts: Vec<TapePart<K>>,
) -> Result<crate::predict::TapePrediction> {
    let p = parts.len();
    let node = record_prediction(tape, x, parts, true)?;
    let mean = tape.cols(node, 0, p)?;
    let variance = tape.cols(node, p, p)?;
    Ok(crate::predict::TapePrediction { mean, variance })
}

/// The means alone of several parts at the rows of `x` (`m x P`): no
/// triangular solve.
pub(crate) fn predict_part_means_on_tape<K: Kernel>(tape: &mut Tape, x: Var, parts: Vec<TapePart<K>>) -> Result<Var> {
    record_prediction(tape, x, parts, false)
}

/// The prediction node of several parts: `m x 2P` (means, then variances)
/// with `with_variance`, else `m x P` means.
fn record_prediction<K: Kernel>(tape: &mut Tape, x: Var, parts: Vec<TapePart<K>>, with_variance: bool) -> Result<Var> {
    let Some(first) = parts.first() else {
        return Err(GpError::InvalidConfig {
            field: "outputs",
            reason: "a prediction needs at least one output".into(),
        });
    };
    let d = first.posterior.input_dim();
    let xv = tape.value(x)?;
    validate_test(xv, d)?;
    let m = xv.nrows();
    let p = parts.len();
    let mut out = Mat::zeros(m, if with_variance { 2 * p } else { p });
    let mut caches = Vec::with_capacity(p * if with_variance { SAVED_PER_PART } else { 2 });
    for (a, part) in parts.iter().enumerate() {
        let post = &part.posterior;
        let xs = Mat::from_fn(m, d, |j, k| {
            let (mu, sc) = part.input_affine(k);
            (xv[(j, k)] - mu) / sc
        });
        let kst = post.cross(xs.as_ref());
        let (ym, ys) = part.target_affine();
        if !with_variance {
            let beta = post.beta.col_as_slice(0);
            for j in 0..m {
                out[(j, a)] = ym + ys * dot(kst.col_as_slice(j), beta);
            }
            caches.extend([xs, kst]);
            continue;
        }
        let (mean, var, v) = post.moments(kst.clone());
        let mut q = v;
        solve_upper_triangular_in_place(post.factor.as_ref().transpose(), q.as_mut(), Par::Seq);
        let noise = if part.noisy { post.hypers.noise_variance } else { 0.0 };
        let mut clamped = Mat::zeros(1, m);
        for j in 0..m {
            out[(j, a)] = ym + ys * mean[j];
            clamped[(0, j)] = if var[j] <= 0.0 { 1.0 } else { 0.0 };
            out[(j, p + a)] = ys * ys * (var[j] + noise);
        }
        caches.extend([xs, kst, q, clamped]);
    }
    tape.custom(PredictOp { parts }, [x], |f| {
        for c in caches {
            f.save(c);
        }
        Ok(out)
    })
}
