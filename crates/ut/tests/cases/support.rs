//! Shared test (and bench) helpers: a Box-Muller normal sampler, a random
//! SE-GP dynamics model and an RBF-like policy written directly with
//! `ad-core` ops, and error plumbing for `check_vjp`.
#![allow(dead_code)]

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape, Var};
use faer::MatRef;
use rand::{Rng, RngExt};
use ut::{Prediction, UtError};

/// Maps a `ut` result into the `ad-core` result `check_vjp` wants.
pub fn ad<T>(r: ut::Result<T>) -> ad_core::Result<T> {
    r.map_err(|e| match e {
        UtError::Ad(a) => a,
        other => panic!("unexpected ut error in a gradient check: {other}"),
    })
}

/// One standard normal draw (Box-Muller, the cosine half).
pub fn normal(r: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - r.random_range(0.0..1.0);
    let u2: f64 = r.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `n` draws of `N(m, S)`, one a row (`S = L L^T` by faer's Cholesky).
pub fn mvn_samples(r: &mut impl Rng, m: MatRef<'_, f64>, s: MatRef<'_, f64>, n: usize) -> Mat<f64> {
    let d = m.ncols();
    let l = s.llt(faer::Side::Lower).expect("SPD covariance").L().to_owned();
    let mut z = vec![0.0; d];
    let mut out = Mat::<f64>::zeros(n, d);
    for i in 0..n {
        for zj in z.iter_mut() {
            *zj = normal(r);
        }
        for a in 0..d {
            let mut v = m[(0, a)];
            for b in 0..=a {
                v += l[(a, b)] * z[b];
            }
            out[(i, a)] = v;
        }
    }
    out
}

/// Sample mean (`1 x d`) and covariance (`d x d`, divided by `n - 1`) of the
/// rows of `x`.
pub fn sample_moments(x: MatRef<'_, f64>) -> (Mat<f64>, Mat<f64>) {
    let (n, d) = (x.nrows(), x.ncols());
    let mean = Mat::from_fn(1, d, |_, j| (0..n).map(|i| x[(i, j)]).sum::<f64>() / n as f64);
    let c = Mat::from_fn(n, d, |i, j| x[(i, j)] - mean[(0, j)]);
    let cov = c.transpose() * &c * (1.0 / (n as f64 - 1.0));
    (mean, cov)
}

/// Frobenius norm of `a - b`.
pub fn diff_norm(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    let mut s = 0.0;
    for i in 0..a.nrows() {
        for j in 0..a.ncols() {
            s += (a[(i, j)] - b[(i, j)]).powi(2);
        }
    }
    s.sqrt()
}

/// A random SPD matrix with entries of order `scale`.
pub fn spd(r: &mut impl Rng, n: usize, scale: f64) -> Mat<f64> {
    ad_core::testing::random_spd(r, n, 0.3) * scale
}

// ----- an SE-GP dynamics model ------------------------------------------------

/// One output of a GP: `m(x) = k(x, X) beta`, `v(x) = sf2 - k Ky^-1 k^T`.
#[derive(Clone)]
pub struct GpOutput {
    /// `1 / l^2`, `1 x E`.
    pub inv_l2: Mat<f64>,
    /// Signal variance.
    pub sf2: f64,
    /// Noise variance.
    pub sn2: f64,
    /// Lower Cholesky factor of `Ky = K + sn2 I`.
    pub chol: Mat<f64>,
    /// `Ky^-1 y`, `n x 1`.
    pub beta: Mat<f64>,
}

/// Independent SE-ARD GPs, one per state dimension, on shared inputs.
#[derive(Clone)]
pub struct SeGp {
    /// Training inputs `n x E`.
    pub x: Mat<f64>,
    /// One model per output.
    pub outputs: Vec<GpOutput>,
}

fn se_kernel(a: MatRef<'_, f64>, b: MatRef<'_, f64>, inv_l2: MatRef<'_, f64>, sf2: f64) -> Mat<f64> {
    Mat::from_fn(a.nrows(), b.nrows(), |i, j| {
        let mut d2 = 0.0;
        for k in 0..a.ncols() {
            d2 += inv_l2[(0, k)] * (a[(i, k)] - b[(j, k)]).powi(2);
        }
        sf2 * (-0.5 * d2).exp()
    })
}

impl SeGp {
    /// A random GP: `n` inputs uniform in `[-2, 2]^E`, targets a smooth
    /// function of the inputs scaled by `target_scale` plus noise,
    /// lengthscales in `[0.8, 2]`, signal variance of the targets' order.
    pub fn random(seed: u64, n: usize, e: usize, d: usize, target_scale: f64) -> Self {
        let mut r = rng(seed);
        let x = random_matrix(&mut r, n, e) * 2.0;
        let proj = random_matrix(&mut r, e, d);
        let outputs = (0..d)
            .map(|a| {
                let inv_l2 = Mat::from_fn(1, e, |_, _| {
                    let l: f64 = r.random_range(0.8..2.0);
                    1.0 / (l * l)
                });
                let sf2 = target_scale * target_scale * r.random_range(0.5..1.5);
                let sn2 = sf2 * r.random_range(0.01..0.05);
                let y = Mat::from_fn(n, 1, |i, _| {
                    let z: f64 = (0..e).map(|k| x[(i, k)] * proj[(k, a)]).sum();
                    target_scale * z.sin() + 0.1 * target_scale * normal(&mut r)
                });
                let mut ky = se_kernel(x.as_ref(), x.as_ref(), inv_l2.as_ref(), sf2);
                for i in 0..n {
                    ky[(i, i)] += sn2;
                }
                let chol = ky.llt(faer::Side::Lower).expect("Ky is SPD").L().to_owned();
                let mut beta = y.clone();
                faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                    chol.as_ref(),
                    beta.as_mut(),
                    faer::Par::Seq,
                );
                faer::linalg::triangular_solve::solve_upper_triangular_in_place(
                    chol.transpose(),
                    beta.as_mut(),
                    faer::Par::Seq,
                );
                GpOutput {
                    inv_l2,
                    sf2,
                    sn2,
                    chol,
                    beta,
                }
            })
            .collect();
        Self { x, outputs }
    }

    /// Input dimension `E`.
    pub fn input_dim(&self) -> usize {
        self.x.ncols()
    }

    /// Puts the model's constants on `tape`.
    pub fn vars(&self, tape: &mut Tape) -> GpVars {
        self.vars_for(tape, true)
    }

    /// Puts the model's constants on `tape`; the `n x n` factors only when
    /// `variance` (a mean-only model never reads them, and copying them is
    /// most of the cost of putting the model on the tape).
    pub fn vars_for(&self, tape: &mut Tape, variance: bool) -> GpVars {
        GpVars {
            x: tape.constant_ref(self.x.as_ref()),
            outputs: self
                .outputs
                .iter()
                .map(|o| GpOutputVars {
                    inv_l2: tape.constant_ref(o.inv_l2.as_ref()),
                    sf2: o.sf2,
                    chol: variance.then(|| tape.constant_ref(o.chol.as_ref())),
                    beta: tape.constant_ref(o.beta.as_ref()),
                })
                .collect(),
        }
    }

    /// Means and latent variances at the rows of `xs`, evaluated with the
    /// same ad-core ops on a tape of constants (compiled optimised, so Monte
    /// Carlo over many samples stays fast), in chunks of 20,000 rows.
    pub fn predict_values(&self, xs: MatRef<'_, f64>) -> (Mat<f64>, Mat<f64>) {
        let d = self.outputs.len();
        let n = xs.nrows();
        let mut mean = Mat::<f64>::zeros(n, d);
        let mut var = Mat::<f64>::zeros(n, d);
        let mut tape = Tape::new();
        let mut start = 0;
        while start < n {
            let rows = (n - start).min(20_000);
            tape.clear();
            let gpv = self.vars(&mut tape);
            let x = tape.constant_ref(xs.subrows(start, rows));
            let p = gpv.predict(&mut tape, x, true).expect("prediction");
            mean.as_mut()
                .subrows_mut(start, rows)
                .copy_from(tape.value(p.mean).unwrap());
            var.as_mut()
                .subrows_mut(start, rows)
                .copy_from(tape.value(p.variance.unwrap()).unwrap());
            start += rows;
        }
        (mean, var)
    }
}

/// One GP output's constants on a tape.
#[derive(Clone, Copy)]
pub struct GpOutputVars {
    inv_l2: Var,
    sf2: f64,
    /// `None` when put on the tape for the mean only.
    chol: Option<Var>,
    beta: Var,
}

/// A GP's constants on a tape; [`GpVars::predict`] is the model closure.
#[derive(Clone)]
pub struct GpVars {
    x: Var,
    outputs: Vec<GpOutputVars>,
}

impl GpVars {
    /// Means `n x D` and (when asked) latent variances `n x D` at the rows
    /// of `xs`, with ad-core ops on the kernel in the `n x m` layout
    /// `k* = k(X, xs)` (its loops run over the `n` training points):
    /// `k* = sf2 exp(-d2 / 2)`, `m = k*^T beta`,
    /// `v = sf2 - sum_rows((L^-1 k*)^2)`.
    pub fn predict(&self, t: &mut Tape, xs: Var, want_variance: bool) -> ut::Result<Prediction> {
        let mut means = Vec::with_capacity(self.outputs.len());
        let mut vars = Vec::with_capacity(self.outputs.len());
        for o in &self.outputs {
            let d2 = t.sqdist(self.x, xs, Some(o.inv_l2))?;
            let h = t.scale(d2, -0.5)?;
            let e = t.exp(h)?;
            let ks = t.scale(e, o.sf2)?;
            means.push(t.matmul_tn(ks, o.beta)?);
            if want_variance {
                let chol = o.chol.ok_or(UtError::MissingVariance)?;
                let v = t.solve_lower(chol, ks)?;
                let sq = t.square(v)?;
                let s = t.sum_rows(sq)?;
                let st = t.transpose(s)?;
                let neg = t.neg(st)?;
                vars.push(t.shift(neg, o.sf2)?);
            }
        }
        let mean = t.hcat(&means)?;
        let variance = if want_variance { Some(t.hcat(&vars)?) } else { None };
        Ok(Prediction { mean, variance })
    }
}

// ----- an RBF-like policy -------------------------------------------------------

/// `u = a_max tanh(sum_j w_j exp(-1/2 |(x - c_j) / l|^2) / a_max)`.
#[derive(Clone)]
pub struct RbfPolicy {
    /// Centres `Nb x D`.
    pub centres: Mat<f64>,
    /// Weights `Nb x F`.
    pub weights: Mat<f64>,
    /// `log l`, `1 x D`.
    pub log_ls: Mat<f64>,
    /// Action limit (all controls).
    pub a_max: f64,
}

impl RbfPolicy {
    /// Random centres in `[-spread, spread]^D`, weights in `[-w, w]`,
    /// lengthscales in `[0.5, 1.5]`.
    pub fn random(seed: u64, nb: usize, d: usize, f: usize, spread: f64, w: f64, a_max: f64) -> Self {
        let mut r = rng(seed);
        let centres = random_matrix(&mut r, nb, d) * spread;
        let weights = random_matrix(&mut r, nb, f) * w;
        let log_ls = Mat::from_fn(1, d, |_, _| r.random_range(0.5f64..1.5).ln());
        Self {
            centres,
            weights,
            log_ls,
            a_max,
        }
    }

    /// The parameter blocks, in the order [`rbf_policy`] takes them.
    pub fn blocks(&self) -> Vec<Mat<f64>> {
        vec![self.centres.clone(), self.weights.clone(), self.log_ls.clone()]
    }

    /// Number of controls `F`.
    pub fn controls(&self) -> usize {
        self.weights.ncols()
    }
}

/// The policy closure over parameter variables `[centres, weights, log_ls]`
/// and the `1 x F` constant `a_max`.
pub fn rbf_policy(params: [Var; 3], a_max: Var) -> impl Fn(&mut Tape, Var) -> ut::Result<Var> + Clone + use<> {
    let [centres, weights, log_ls] = params;
    move |t: &mut Tape, x: Var| {
        let s = t.scale(log_ls, -2.0)?;
        let inv = t.exp(s)?;
        let d2 = t.sqdist(x, centres, Some(inv))?;
        let h = t.scale(d2, -0.5)?;
        let phi = t.exp(h)?;
        let raw = t.matmul(phi, weights)?;
        ut::tanh_squash(t, raw, a_max)
    }
}

/// The same policy off the tape, for Monte Carlo.
pub fn rbf_values(p: &RbfPolicy, x: MatRef<'_, f64>) -> Mat<f64> {
    let (nb, f) = (p.centres.nrows(), p.weights.ncols());
    Mat::from_fn(x.nrows(), f, |i, c| {
        let mut raw = 0.0;
        for j in 0..nb {
            let mut d2 = 0.0;
            for k in 0..x.ncols() {
                let l2 = (2.0 * p.log_ls[(0, k)]).exp();
                d2 += (x[(i, k)] - p.centres[(j, k)]).powi(2) / l2;
            }
            raw += p.weights[(j, c)] * (-0.5 * d2).exp();
        }
        p.a_max * (raw / p.a_max).tanh()
    })
}

/// Puts the policy's blocks on `tape` as parameters (or constants) and
/// returns the closure.
pub fn rbf_on_tape(
    tape: &mut Tape,
    p: &RbfPolicy,
    trainable: bool,
) -> ([Var; 3], impl Fn(&mut Tape, Var) -> ut::Result<Var> + Clone + use<>) {
    let put = |t: &mut Tape, m: &Mat<f64>| {
        if trainable {
            t.param_ref(m.as_ref())
        } else {
            t.constant_ref(m.as_ref())
        }
    };
    let vars = [put(tape, &p.centres), put(tape, &p.weights), put(tape, &p.log_ls)];
    let a_max = tape.constant(Mat::from_fn(1, p.controls(), |_, _| p.a_max));
    (vars, rbf_policy(vars, a_max))
}
