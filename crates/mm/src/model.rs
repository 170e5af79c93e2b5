//! [`SeGpModel`]: the trained dynamics model as moment matching needs it,
//! independent of how it was trained, and its constants on a tape
//! ([`SeGpTape`]).
//!
//! One SE-ARD GP per output `a = 1..D` on shared training inputs `X`
//! (`n x E`), maths.md section 2:
//!
//! ```text
//! k_a(p, q) = sf2_a exp(-1/2 sum_d (p_d - q_d)^2 / l_{a,d}^2)
//! Ky_a      = K_a + sn2_a I = L_a L_a^T
//! beta_a    = Ky_a^-1 (y_a - m0_a)           (m0_a: constant prior mean, 0 in PILCO)
//! ```
//!
//! The factorisation follows the project's jitter policy
//! ([`ad_core::linalg::cholesky_into`]).
//!
//! # Why `Ky^-1` is stored
//!
//! The variance term of moment matching, `tr(Ky_a^-1 Q_aa)` (maths.md 6), pairs
//! `Ky^-1` entry by entry with a new `n x n` matrix `Q_aa` at every step.
//! Through the factor it would cost two triangular solves with `n`
//! right-hand sides per step (`O(n^3)`), against `O(n^2)` for the entrywise
//! product with the inverse formed once per model (`O(n^3)`, once). So
//! [`SeGpModel::new`] forms `Ky_a^-1 = L_a^-T L_a^-1` once from the factor
//! and keeps it, shared (`Arc`) by every tape the model is put on.

use std::sync::Arc;

use ad_core::linalg::{JitterPolicy, Scratch, cholesky_into, cholesky_inverse_into};
use ad_core::{Mat, Tape, Var};
use faer::{MatRef, Par};

use crate::error::{MmError, Result};

/// A multi-output SE-ARD GP with its factorisation (module docs).
#[derive(Debug, Clone)]
pub struct SeGpModel {
    inputs: Mat<f64>,
    targets: Mat<f64>,
    lengthscales: Mat<f64>,
    signal_variance: Vec<f64>,
    noise_variance: Vec<f64>,
    prior_mean: Vec<f64>,
    factors: Vec<Mat<f64>>,
    jitter: Vec<f64>,
    beta: Mat<f64>,
    ky_inv: Vec<Arc<Mat<f64>>>,
}

fn check_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            if !m[(i, j)].is_finite() {
                return Err(MmError::invalid(what, format!("entry ({i}, {j}) is {}", m[(i, j)])));
            }
        }
    }
    Ok(())
}

fn check_positive(what: &'static str, values: &[f64]) -> Result<()> {
    if let Some((k, v)) = values.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v > 0.0)) {
        return Err(MmError::invalid(
            what,
            format!("entry {k} is {v}; it must be finite and positive"),
        ));
    }
    Ok(())
}

impl SeGpModel {
    /// A zero-mean model from training inputs `x` (`n x E`), targets `y`
    /// (`n x D`), lengthscales (`D x E`, row `a` for output `a`), signal
    /// variances `sf2` and noise variances `sn2` (`D` each). Factorises
    /// every `Ky_a` and forms `beta` and `Ky^-1`.
    pub fn new(
        x: MatRef<'_, f64>,
        y: MatRef<'_, f64>,
        lengthscales: MatRef<'_, f64>,
        signal_variance: &[f64],
        noise_variance: &[f64],
    ) -> Result<Self> {
        Self::with_prior_mean(
            x,
            y,
            lengthscales,
            signal_variance,
            noise_variance,
            &vec![0.0; y.ncols()],
        )
    }

    /// As [`new`](Self::new) with a constant prior mean `m0_a` per output
    /// (what a GP trained on standardised targets is in data units).
    pub fn with_prior_mean(
        x: MatRef<'_, f64>,
        y: MatRef<'_, f64>,
        lengthscales: MatRef<'_, f64>,
        signal_variance: &[f64],
        noise_variance: &[f64],
        prior_mean: &[f64],
    ) -> Result<Self> {
        let (n, e) = (x.nrows(), x.ncols());
        let d = y.ncols();
        if n == 0 || e == 0 || d == 0 {
            return Err(MmError::shape(
                "training data",
                "at least one point, input and output",
                (n, e),
            ));
        }
        if y.nrows() != n {
            return Err(MmError::shape(
                "training targets",
                format!("{n} rows (one per input)"),
                (y.nrows(), d),
            ));
        }
        if (lengthscales.nrows(), lengthscales.ncols()) != (d, e) {
            return Err(MmError::shape(
                "lengthscales",
                format!("{d} x {e} (outputs x inputs)"),
                (lengthscales.nrows(), lengthscales.ncols()),
            ));
        }
        for (what, v) in [
            ("signal variances", signal_variance),
            ("noise variances", noise_variance),
            ("prior means", prior_mean),
        ] {
            if v.len() != d {
                return Err(MmError::shape(
                    what,
                    format!("{d} values (one per output)"),
                    (1, v.len()),
                ));
            }
        }
        check_finite("training inputs", x)?;
        check_finite("training targets", y)?;
        check_finite("lengthscales", lengthscales)?;
        for a in 0..d {
            for k in 0..e {
                if !(lengthscales[(a, k)] > 0.0) {
                    return Err(MmError::invalid(
                        "lengthscales",
                        format!("entry ({a}, {k}) is {}; it must be positive", lengthscales[(a, k)]),
                    ));
                }
            }
        }
        check_positive("signal variances", signal_variance)?;
        check_positive("noise variances", noise_variance)?;
        if let Some(m) = prior_mean.iter().find(|m| !m.is_finite()) {
            return Err(MmError::invalid("prior means", format!("{m} is not finite")));
        }
        let policy = JitterPolicy::default();
        let mut scratch = Scratch::default();
        let mut factors = Vec::with_capacity(d);
        let mut jitter = Vec::with_capacity(d);
        let mut ky_inv = Vec::with_capacity(d);
        let mut beta = Mat::zeros(n, d);
        for a in 0..d {
            let inv_l2: Vec<f64> = (0..e)
                .map(|k| 1.0 / (lengthscales[(a, k)] * lengthscales[(a, k)]))
                .collect();
            let (sf2, sn2) = (signal_variance[a], noise_variance[a]);
            let ky = Mat::from_fn(n, n, |i, j| {
                let mut d2 = 0.0;
                for k in 0..e {
                    let diff = x[(i, k)] - x[(j, k)];
                    d2 += diff * diff * inv_l2[k];
                }
                sf2 * (-0.5 * d2).exp() + if i == j { sn2 } else { 0.0 }
            });
            let mut l = Mat::zeros(n, n);
            let j = cholesky_into(&mut l, ky.as_ref(), &policy, &mut scratch, Par::Seq, "mm: Ky")
                .map_err(|source| MmError::Factorisation { output: a, source })?;
            let mut rhs = Mat::from_fn(n, 1, |i, _| y[(i, a)] - prior_mean[a]);
            ad_core::linalg::cholesky_solve_in_place(l.as_ref(), rhs.as_mut(), Par::Seq);
            for i in 0..n {
                beta[(i, a)] = rhs[(i, 0)];
            }
            let mut inv = Mat::zeros(n, n);
            cholesky_inverse_into(&mut inv, l.as_ref(), &mut scratch, Par::Seq);
            factors.push(l);
            jitter.push(j);
            ky_inv.push(Arc::new(inv));
        }
        Ok(Self {
            inputs: x.to_owned(),
            targets: y.to_owned(),
            lengthscales: lengthscales.to_owned(),
            signal_variance: signal_variance.to_vec(),
            noise_variance: noise_variance.to_vec(),
            prior_mean: prior_mean.to_vec(),
            factors,
            jitter,
            beta,
            ky_inv,
        })
    }

    /// Number of outputs `D`.
    pub fn num_outputs(&self) -> usize {
        self.targets.ncols()
    }

    /// Input dimension `E`.
    pub fn input_dim(&self) -> usize {
        self.inputs.ncols()
    }

    /// Number of training points `n`.
    pub fn len(&self) -> usize {
        self.inputs.nrows()
    }

    /// Whether there are no training points (never true for a built model).
    pub fn is_empty(&self) -> bool {
        self.inputs.nrows() == 0
    }

    /// Training inputs `X` (`n x E`).
    pub fn inputs(&self) -> MatRef<'_, f64> {
        self.inputs.as_ref()
    }

    /// Training targets `Y` (`n x D`).
    pub fn targets(&self) -> MatRef<'_, f64> {
        self.targets.as_ref()
    }

    /// Lengthscales `l` (`D x E`).
    pub fn lengthscales(&self) -> MatRef<'_, f64> {
        self.lengthscales.as_ref()
    }

    /// Signal variances `sf2_a`.
    pub fn signal_variance(&self) -> &[f64] {
        &self.signal_variance
    }

    /// Noise variances `sn2_a` (not added to predicted covariances: moment
    /// matching predicts the latent function, maths.md 6).
    pub fn noise_variance(&self) -> &[f64] {
        &self.noise_variance
    }

    /// Constant prior means `m0_a`.
    pub fn prior_mean(&self) -> &[f64] {
        &self.prior_mean
    }

    /// `beta = Ky^-1 (Y - m0)` (`n x D`, column `a` for output `a`).
    pub fn beta(&self) -> MatRef<'_, f64> {
        self.beta.as_ref()
    }

    /// The lower Cholesky factor `L_a` of `Ky_a` (plus [`jitter`](Self::jitter)).
    pub fn factor(&self, a: usize) -> MatRef<'_, f64> {
        self.factors[a].as_ref()
    }

    /// The absolute jitter the factorisation of output `a` needed (0 usually).
    pub fn jitter(&self, a: usize) -> f64 {
        self.jitter[a]
    }

    /// `Ky_a^-1` (`n x n`, symmetric).
    pub fn ky_inv(&self, a: usize) -> MatRef<'_, f64> {
        self.ky_inv[a].as_ref().as_ref()
    }

    /// Predictive mean and latent variance at a deterministic input `x`
    /// (length `E`), off the tape: `m_a = m0_a + k_a(x, X) beta_a`,
    /// `v_a = sf2_a - k_a(x, X) Ky_a^-1 k_a(X, x)`.
    pub fn predict(&self, x: &[f64]) -> Result<(Vec<f64>, Vec<f64>)> {
        let (n, e, d) = (self.len(), self.input_dim(), self.num_outputs());
        if x.len() != e {
            return Err(MmError::shape("test input", format!("{e} values"), (1, x.len())));
        }
        let mut mean = vec![0.0; d];
        let mut var = vec![0.0; d];
        let mut k = vec![0.0; n];
        for a in 0..d {
            for i in 0..n {
                let mut d2 = 0.0;
                for c in 0..e {
                    let diff = x[c] - self.inputs[(i, c)];
                    d2 += diff * diff / (self.lengthscales[(a, c)] * self.lengthscales[(a, c)]);
                }
                k[i] = self.signal_variance[a] * (-0.5 * d2).exp();
            }
            mean[a] = self.prior_mean[a] + (0..n).map(|i| k[i] * self.beta[(i, a)]).sum::<f64>();
            let kinv = &self.ky_inv[a];
            let mut q = 0.0;
            for j in 0..n {
                let mut s = 0.0;
                for i in 0..n {
                    s += kinv[(i, j)] * k[i];
                }
                q += s * k[j];
            }
            var[a] = self.signal_variance[a] - q;
        }
        Ok((mean, var))
    }

    /// Puts the model's constants on `tape` (no gradients: for propagation
    /// the training data, `beta` and the hyperparameters are fixed).
    pub fn on_tape(&self, tape: &mut Tape) -> SeGpTape {
        let (e, d) = (self.input_dim(), self.num_outputs());
        let x = tape.constant_ref(self.inputs.as_ref());
        let mut inv_l2 = Vec::with_capacity(d);
        let mut beta = Vec::with_capacity(d);
        for a in 0..d {
            let row = Mat::from_fn(1, e, |_, k| {
                1.0 / (self.lengthscales[(a, k)] * self.lengthscales[(a, k)])
            });
            inv_l2.push(tape.constant(row));
            beta.push(tape.constant_ref(self.beta.as_ref().subcols(a, 1)));
        }
        SeGpTape {
            x,
            inv_l2,
            beta,
            log_sf2: self.signal_variance.iter().map(|s| s.ln()).collect(),
            signal_variance: self.signal_variance.clone(),
            prior_mean: self.prior_mean.clone(),
            ky_inv: self.ky_inv.clone(),
        }
    }
}

/// An [`SeGpModel`]'s constants on one tape, made by
/// [`SeGpModel::on_tape`]; valid until the tape is cleared.
#[derive(Debug, Clone)]
pub struct SeGpTape {
    /// Training inputs `X` (`n x E`).
    pub x: Var,
    /// `1 / l_a^2` as `1 x E` rows, one per output.
    pub inv_l2: Vec<Var>,
    /// `beta_a` as `n x 1` columns, one per output.
    pub beta: Vec<Var>,
    /// `log sf2_a`.
    pub log_sf2: Vec<f64>,
    /// `sf2_a`.
    pub signal_variance: Vec<f64>,
    /// `m0_a`.
    pub prior_mean: Vec<f64>,
    /// `Ky_a^-1`, shared with the model.
    pub ky_inv: Vec<Arc<Mat<f64>>>,
}

impl SeGpTape {
    /// Number of outputs `D`.
    pub fn num_outputs(&self) -> usize {
        self.beta.len()
    }
}

/// From a trained `gp` model: every output must use the SE kernel and share
/// the training inputs. Hyperparameters are taken in data units (so input
/// standardisation is folded into the lengthscales), and target
/// standardisation becomes the constant prior mean `m0_a`
/// (`Standardization::target_mean`; the scale is folded into `sf2`, `sn2`).
impl TryFrom<&gp::MultiOutputGp> for SeGpModel {
    type Error = MmError;

    fn try_from(model: &gp::MultiOutputGp) -> Result<Self> {
        let outputs = model.outputs();
        let first = outputs
            .first()
            .ok_or_else(|| MmError::invalid("gp model", "it has no outputs"))?;
        let x = first.inputs();
        let (n, e, d) = (x.nrows(), x.ncols(), outputs.len());
        let mut y = Mat::zeros(n, d);
        let mut ls = Mat::zeros(d, e);
        let mut sf2 = Vec::with_capacity(d);
        let mut sn2 = Vec::with_capacity(d);
        let mut mean = Vec::with_capacity(d);
        for (a, out) in outputs.iter().enumerate() {
            if out.config().kernel != gp::KernelKind::SquaredExponential {
                return Err(MmError::Unsupported {
                    what: format!(
                        "the {:?} kernel of output {a} (moment matching needs the SE kernel)",
                        out.config().kernel
                    ),
                });
            }
            if out.inputs() != x {
                return Err(MmError::invalid(
                    "gp model",
                    format!("output {a} has other training inputs than output 0"),
                ));
            }
            let h = out.hyperparameters();
            for k in 0..e {
                ls[(a, k)] = h.lengthscales[k];
            }
            let t = out.targets();
            for i in 0..n {
                y[(i, a)] = t[(i, 0)];
            }
            sf2.push(h.signal_variance);
            sn2.push(h.noise_variance);
            mean.push(out.standardization().target_mean);
        }
        Self::with_prior_mean(x, y.as_ref(), ls.as_ref(), &sf2, &sn2, &mean)
    }
}
