//! [`DklGp`]: one output modelled by a GP over the features of a network,
//! with its data, training and cached eval-mode posterior.

use std::sync::{Arc, OnceLock};

use ad_core::optim::Control;
use ad_core::{JitterPolicy, Tape, Var};
use faer::{Mat, MatRef};
use gp::{
    Hyperparameters, Kernel, KernelKind, Posterior, Prediction, Predictive, Standardization, TapePrediction,
    VarianceKind,
};

use crate::config::DklConfig;
use crate::data::{validate_test, validate_training};
use crate::error::{DklError, Result};
use crate::kernel::{DeepKernel, check_architecture};
use crate::mlp::{EvalNetwork, Mlp};
use crate::train::{self, EpochRecord, Parts, TrainReport};

/// The eval-mode state predictions need: the folded network and the
/// posterior on `Phi(X)` (model units).
#[derive(Debug)]
pub(crate) struct Fitted<K: Kernel> {
    pub(crate) eval: EvalNetwork,
    pub(crate) posterior: Arc<Posterior<K>>,
}

/// A deep-kernel GP with one output (maths.md section 3): targets `y`
/// (`n x 1`) at inputs `x` (`n x E`), kernel `k(Phi(p), Phi(q))`.
///
/// Inputs and targets are standardised by default (see
/// [`crate::Standardize`]); predictions, variances and the signal and noise
/// variances are in data units at the API, lengthscales in feature units.
/// The posterior (`Phi(X)` in eval mode, `L`, `beta`, on all the data) is
/// computed on first use and cached until the data, the network or the
/// hyperparameters change.
///
/// ```
/// use dkl::{DklConfig, DklGp};
/// use gp::{Predictive, VarianceKind};
/// let x = faer::Mat::from_fn(40, 1, |i, _| i as f64 / 39.0);
/// let y = faer::Mat::from_fn(40, 1, |i, _| (6.0 * x[(i, 0)]).sin());
/// let mut config = DklConfig::default();
/// config.network.hidden = vec![16, 8];
/// config.training.full_batch = true; // learning rate 1e-2
/// config.training.epochs = 300;
/// let mut model = DklGp::new(config, x.as_ref(), y.as_ref())?;
/// model.fit()?;
/// let p = model.predict(faer::mat![[0.5]].as_ref(), VarianceKind::Latent)?;
/// assert!((p.mean[(0, 0)] - 3.0f64.sin()).abs() < 0.1);
/// # Ok::<(), dkl::DklError>(())
/// ```
#[derive(Debug, Clone)]
pub struct DklGp<K: Kernel = KernelKind> {
    pub(crate) config: DklConfig,
    pub(crate) kernel: DeepKernel<K>,
    x: Mat<f64>,
    y: Mat<f64>,
    standardization: Standardization,
    pub(crate) x_model: Mat<f64>,
    pub(crate) y_model: Mat<f64>,
    /// Model units.
    pub(crate) hypers: Hyperparameters,
    policy: JitterPolicy,
    output: usize,
    cache: OnceLock<Arc<Fitted<K>>>,
}

impl DklGp<KernelKind> {
    /// A model with the kernel `config.kernel` over a fresh network
    /// `config.network` (input width `x.ncols()`).
    pub fn new(config: DklConfig, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<Self> {
        config.validate()?;
        validate_training(x, y, 1)?;
        let net = Mlp::new(x.ncols(), &config.network)?;
        let kernel = DeepKernel::new(config.kernel, net);
        Self::build(config, kernel, x.to_owned(), y.to_owned(), 0)
    }
}

impl<K: Kernel> DklGp<K> {
    /// A model with a given deep kernel (its own network and base kernel;
    /// `config.network` and `config.kernel` are then not used).
    pub fn with_kernel(
        config: DklConfig,
        kernel: DeepKernel<K>,
        x: MatRef<'_, f64>,
        y: MatRef<'_, f64>,
    ) -> Result<Self> {
        config.validate()?;
        validate_training(x, y, 1)?;
        Self::build(config, kernel, x.to_owned(), y.to_owned(), 0)
    }

    pub(crate) fn build(
        config: DklConfig,
        kernel: DeepKernel<K>,
        x: Mat<f64>,
        y: Mat<f64>,
        output: usize,
    ) -> Result<Self> {
        if kernel.input_dim() != x.ncols() {
            return Err(DklError::DimensionMismatch {
                what: "network input width (the columns of the training inputs)",
                expected: x.ncols(),
                got: kernel.input_dim(),
            });
        }
        let standardization = Standardization::fit(x.as_ref(), y.as_ref(), config.standardize.into());
        let x_model = standardization.inputs_to_model(x.as_ref());
        let y_model = standardization.targets_to_model(y.as_ref());
        let hypers = initial_hyperparameters(&config, kernel.network(), &x_model, &y_model, &standardization)?;
        Ok(Self {
            config,
            kernel,
            x,
            y,
            standardization,
            x_model,
            y_model,
            hypers,
            policy: JitterPolicy::default(),
            output,
            cache: OnceLock::new(),
        })
    }

    /// Rebuilds a model from saved parts (nothing refitted).
    pub(crate) fn from_parts(
        config: DklConfig,
        kernel: DeepKernel<K>,
        x: Mat<f64>,
        y: Mat<f64>,
        standardization: Standardization,
        model_hypers: Hyperparameters,
        output: usize,
    ) -> Self {
        let x_model = standardization.inputs_to_model(x.as_ref());
        let y_model = standardization.targets_to_model(y.as_ref());
        Self {
            config,
            kernel,
            x,
            y,
            standardization,
            x_model,
            y_model,
            hypers: model_hypers,
            policy: JitterPolicy::default(),
            output,
            cache: OnceLock::new(),
        }
    }

    pub(crate) fn set_output_index(&mut self, output: usize) {
        self.output = output;
    }

    pub(crate) fn invalidate(&mut self) {
        self.cache = OnceLock::new();
    }

    /// The configuration.
    pub fn config(&self) -> &DklConfig {
        &self.config
    }

    /// The deep kernel (network and base kernel).
    pub fn kernel(&self) -> &DeepKernel<K> {
        &self.kernel
    }

    /// The feature network.
    pub fn network(&self) -> &Mlp {
        self.kernel.network()
    }

    /// Replaces the feature network (same input and output widths).
    pub fn set_network(&mut self, net: Mlp) -> Result<()> {
        if net.input_dim() != self.input_dim() {
            return Err(DklError::DimensionMismatch {
                what: "network input width (the input dimension)",
                expected: self.input_dim(),
                got: net.input_dim(),
            });
        }
        check_architecture(&net, self.hypers.lengthscales.len(), "the number of lengthscales")?;
        *self.kernel.network_mut() = net;
        self.invalidate();
        Ok(())
    }

    /// Which output dimension this model is (0 unless part of a
    /// [`crate::MultiDkl`]).
    pub fn output_index(&self) -> usize {
        self.output
    }

    /// Number of training points `n`.
    pub fn len(&self) -> usize {
        self.x.nrows()
    }

    /// Whether the model has no training points (never true).
    pub fn is_empty(&self) -> bool {
        self.x.nrows() == 0
    }

    /// Input dimension `E`.
    pub fn input_dim(&self) -> usize {
        self.x.ncols()
    }

    /// Feature dimension (the network's output width).
    pub fn feature_dim(&self) -> usize {
        self.kernel.feature_dim()
    }

    /// Training inputs (`n x E`, data units).
    pub fn inputs(&self) -> MatRef<'_, f64> {
        self.x.as_ref()
    }

    /// Training targets (`n x 1`, data units).
    pub fn targets(&self) -> MatRef<'_, f64> {
        self.y.as_ref()
    }

    /// The maps between data and model units (fitted at construction).
    pub fn standardization(&self) -> &Standardization {
        &self.standardization
    }

    /// The hyperparameters: lengthscales in feature units, variances in
    /// data units.
    pub fn hyperparameters(&self) -> Hyperparameters {
        hypers_to_data(&self.hypers, &self.standardization)
    }

    /// The hyperparameters in model units.
    pub fn model_hyperparameters(&self) -> &Hyperparameters {
        &self.hypers
    }

    /// Sets the hyperparameters (lengthscales in feature units, variances
    /// in data units). One lengthscale per feature
    /// ([`DklError::ArchitectureMismatch`] otherwise); free ones above their
    /// lower bounds.
    pub fn set_hyperparameters(&mut self, h: Hyperparameters) -> Result<()> {
        let s2 = self.standardization.target_scale.powi(2);
        let model = Hyperparameters::new(h.lengthscales, h.signal_variance / s2, h.noise_variance / s2);
        self.set_model_hyperparameters(model)
    }

    /// Sets the hyperparameters in model units.
    pub fn set_model_hyperparameters(&mut self, h: Hyperparameters) -> Result<()> {
        check_hypers(&self.config, self.kernel.network(), &h)?;
        self.hypers = h;
        self.invalidate();
        Ok(())
    }

    /// The jitter ladder of every factorisation (maths.md default).
    pub fn jitter_policy(&self) -> &JitterPolicy {
        &self.policy
    }

    /// Replaces the jitter ladder.
    pub fn set_jitter_policy(&mut self, policy: JitterPolicy) {
        self.policy = policy;
        self.invalidate();
    }

    /// Replaces the training data (same input dimension). The
    /// standardisation fitted at construction is kept, because the network
    /// was trained on inputs in its units.
    pub fn set_data(&mut self, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<()> {
        validate_training(x, y, 1)?;
        if x.ncols() != self.input_dim() {
            return Err(DklError::DimensionMismatch {
                what: "columns of the new training inputs (the input dimension)",
                expected: self.input_dim(),
                got: x.ncols(),
            });
        }
        self.x = x.to_owned();
        self.y = y.to_owned();
        self.x_model = self.standardization.inputs_to_model(x);
        self.y_model = self.standardization.targets_to_model(y);
        self.invalidate();
        Ok(())
    }

    /// Appends training points (`k x E`, `k x 1`, data units).
    pub fn append(&mut self, x_new: MatRef<'_, f64>, y_new: MatRef<'_, f64>) -> Result<()> {
        validate_training(x_new, y_new, 1)?;
        let x = vstack(self.x.as_ref(), x_new, self.input_dim())?;
        let y = vstack(self.y.as_ref(), y_new, 1)?;
        self.set_data(x.as_ref(), y.as_ref())
    }

    /// The eval-mode posterior on all the data (model units), computed now
    /// if anything changed since it was last computed.
    pub fn posterior(&self) -> Result<Arc<Posterior<K>>> {
        Ok(Arc::clone(&self.fitted()?.posterior))
    }

    pub(crate) fn fitted(&self) -> Result<Arc<Fitted<K>>> {
        if let Some(f) = self.cache.get() {
            return Ok(Arc::clone(f));
        }
        let eval = self.kernel.network().eval_network();
        let phi = eval.forward(self.x_model.as_ref());
        let posterior = Posterior::new(
            self.kernel.base().clone(),
            phi,
            self.y_model.clone(),
            self.hypers.clone(),
            &self.policy,
        )
        .map_err(|e| DklError::from(e).for_output(self.output))?;
        let f = Arc::new(Fitted {
            eval,
            posterior: Arc::new(posterior),
        });
        let _ = self.cache.set(Arc::clone(&f));
        Ok(f)
    }

    /// Eval-mode features `Phi(x)` of test inputs in data units (`m x E`).
    pub fn features(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        validate_test(x, self.input_dim())?;
        let xs = self.standardization.inputs_to_model(x);
        self.kernel.network().features(xs.as_ref())
    }

    /// Trains the network and the hyperparameters (thesis Algorithm 5; see
    /// [`crate::train`]), then resets to the full data and recomputes the
    /// posterior.
    pub fn fit(&mut self) -> Result<TrainReport> {
        self.fit_observed(|_| Control::Continue)
    }

    /// Trains, calling `observer` after every epoch; it may stop training.
    pub fn fit_observed(&mut self, mut observer: impl FnMut(&EpochRecord) -> Control) -> Result<TrainReport> {
        let output = self.output;
        let policy = self.policy.clone();
        let config = self.config.clone();
        let result = {
            let mut parts = self.parts();
            train::run(&mut parts, &config, &policy, output, &mut observer)
        };
        self.invalidate();
        let mut report = result.map_err(|e| e.for_output_if(output, self.output != 0))?;
        report.log_marginal_likelihood = self.log_marginal_likelihood()?;
        report.hyperparameters = vec![self.hyperparameters()];
        Ok(report)
    }

    pub(crate) fn parts(&mut self) -> Parts<'_, K> {
        let (base, net) = self.kernel.parts_mut();
        Parts {
            base,
            net,
            x: self.x_model.as_ref(),
            ys: std::slice::from_ref(&self.y_model),
            hypers: std::slice::from_mut(&mut self.hypers),
        }
    }

    /// `log p(y | X)` on all the data in eval mode, data units.
    pub fn log_marginal_likelihood(&self) -> Result<f64> {
        let p = self.posterior()?;
        Ok(log_marginal_likelihood(
            &p,
            self.y_model.as_ref(),
            self.standardization.target_scale,
        ))
    }

    /// The latent predictive covariance (`m x m`, data units) of the rows
    /// of `x`.
    pub fn predict_covariance(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        validate_test(x, self.input_dim())?;
        let f = self.fitted()?;
        let phi = f.eval.forward(self.standardization.inputs_to_model(x).as_ref());
        let c = f.posterior.covariance(phi.as_ref())?;
        let s2 = self.standardization.target_scale.powi(2);
        Ok(Mat::from_fn(c.nrows(), c.ncols(), |i, j| s2 * c[(i, j)]))
    }

    /// Means and variances (data units) per row of `x`.
    pub(crate) fn predict_columns(&self, x: MatRef<'_, f64>, variance: VarianceKind) -> Result<(Vec<f64>, Vec<f64>)> {
        validate_test(x, self.input_dim())?;
        let f = self.fitted()?;
        let xs = self.standardization.inputs_to_model(x);
        let phi = f.eval.forward(xs.as_ref());
        Ok(head_prediction(
            &f.posterior,
            phi.as_ref(),
            &self.standardization,
            variance,
        )?)
    }

    /// `head` (a prediction from the posterior at the features node) at
    /// the rows of `x`: the inputs through the eval-mode network on the
    /// tape, then `head`.
    pub(crate) fn tape_head<T>(&self, tape: &mut Tape, x: Var, head: &impl TapeHead<K, T>) -> Result<T> {
        validate_test(tape.value(x)?, self.input_dim())?;
        let f = self.fitted()?;
        let xs = inputs_to_model_on_tape(tape, x, &self.standardization)?;
        let phi = f.eval.forward_on_tape(tape, xs)?;
        head(tape, &f.posterior, phi, &self.standardization)
    }
}

/// [`head_prediction_on_tape`] with `variance` fixed, as a [`TapeHead`].
pub(crate) fn prediction_head<K: Kernel>(variance: VarianceKind) -> impl TapeHead<K, (Var, Var)> {
    move |t: &mut Tape, post: &Arc<Posterior<K>>, phi: Var, st: &Standardization| {
        head_prediction_on_tape(t, post, phi, st, variance)
    }
}

/// A prediction of one output from its posterior at the features node
/// `phi` (`head_prediction_on_tape`, `head_mean_on_tape`).
pub(crate) trait TapeHead<K: Kernel, T>:
    Fn(&mut Tape, &Arc<Posterior<K>>, Var, &Standardization) -> Result<T>
{
}

impl<K: Kernel, T, F: Fn(&mut Tape, &Arc<Posterior<K>>, Var, &Standardization) -> Result<T>> TapeHead<K, T> for F {}

impl DklError {
    fn for_output_if(self, output: usize, tag: bool) -> Self {
        if tag { self.for_output(output) } else { self }
    }
}

impl<K: Kernel> Predictive for DklGp<K> {
    type Error = DklError;

    fn input_dim(&self) -> usize {
        self.x.ncols()
    }

    fn output_dim(&self) -> usize {
        1
    }

    fn predict(&self, x: MatRef<'_, f64>, variance: VarianceKind) -> Result<Prediction> {
        let (mean, var) = self.predict_columns(x, variance)?;
        Ok(Prediction {
            mean: Mat::from_fn(mean.len(), 1, |i, _| mean[i]),
            variance: Mat::from_fn(var.len(), 1, |i, _| var[i]),
        })
    }

    fn predict_on_tape(&self, tape: &mut Tape, x: Var, variance: VarianceKind) -> Result<TapePrediction> {
        let (mean, variance) = self.tape_head(tape, x, &prediction_head(variance))?;
        Ok(TapePrediction { mean, variance })
    }

    fn predict_mean_on_tape(&self, tape: &mut Tape, x: Var) -> Result<Var> {
        self.tape_head(tape, x, &head_mean_on_tape)
    }
}

/// `log p(y | X)` in data units from a posterior in model units.
pub(crate) fn log_marginal_likelihood<K: Kernel>(p: &Posterior<K>, y_model: MatRef<'_, f64>, target_scale: f64) -> f64 {
    let n = p.len();
    let (l, beta) = (p.factor(), p.beta());
    let mut v = -0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
    for i in 0..n {
        v -= 0.5 * y_model[(i, 0)] * beta[(i, 0)] + l[(i, i)].ln();
    }
    v - n as f64 * target_scale.ln()
}

/// Mean and variance in data units of one output at features `phi`.
pub(crate) fn head_prediction<K: Kernel>(
    post: &Posterior<K>,
    phi: MatRef<'_, f64>,
    st: &Standardization,
    variance: VarianceKind,
) -> gp::Result<(Vec<f64>, Vec<f64>)> {
    let (mut mean, mut var) = post.mean_and_variance(phi)?;
    let noise = match variance {
        VarianceKind::Latent => 0.0,
        VarianceKind::Noisy => post.hyperparameters().noise_variance,
    };
    let (ym, ys) = (st.target_mean, st.target_scale);
    for (m, v) in mean.iter_mut().zip(var.iter_mut()) {
        *m = ym + ys * *m;
        *v = ys * ys * (*v + noise);
    }
    Ok((mean, var))
}

/// `(x - mean) / scale` per column on the tape (nothing when the map is the
/// identity).
pub(crate) fn inputs_to_model_on_tape(tape: &mut Tape, x: Var, st: &Standardization) -> Result<Var> {
    if st.inputs_identity() {
        return Ok(x);
    }
    let c = st.input_mean.len();
    let inv: Vec<f64> = st.input_scale.iter().map(|s| 1.0 / s).collect();
    let mean = tape.constant_slice(1, c, &st.input_mean)?;
    let inv = tape.constant_slice(1, c, &inv)?;
    let xc = tape.sub(x, mean)?;
    Ok(tape.mul(xc, inv)?)
}

/// One output's prediction on the tape at features `phi`, mapped to data
/// units: `(mean, variance)`, each `m x 1`.
pub(crate) fn head_prediction_on_tape<K: Kernel>(
    tape: &mut Tape,
    post: &Arc<Posterior<K>>,
    phi: Var,
    st: &Standardization,
    variance: VarianceKind,
) -> Result<(Var, Var)> {
    let p = post.predict_on_tape(tape, phi, variance == VarianceKind::Noisy)?;
    if st.targets_identity() {
        return Ok((p.mean, p.variance));
    }
    let (ym, ys) = (st.target_mean, st.target_scale);
    let m = tape.scale(p.mean, ys)?;
    let m = tape.shift(m, ym)?;
    let v = tape.scale(p.variance, ys * ys)?;
    Ok((m, v))
}

/// The mean alone (data units) of one output at the features node `phi`.
pub(crate) fn head_mean_on_tape<K: Kernel>(
    tape: &mut Tape,
    post: &Arc<Posterior<K>>,
    phi: Var,
    st: &Standardization,
) -> Result<Var> {
    let m = post.predict_mean_on_tape(tape, phi)?;
    if st.targets_identity() {
        return Ok(m);
    }
    let m = tape.scale(m, st.target_scale)?;
    Ok(tape.shift(m, st.target_mean)?)
}

/// Hyperparameters in model units to the API's units (variances in data
/// units, lengthscales unchanged: they live in feature space).
pub(crate) fn hypers_to_data(h: &Hyperparameters, st: &Standardization) -> Hyperparameters {
    let s2 = st.target_scale * st.target_scale;
    Hyperparameters::new(h.lengthscales.clone(), h.signal_variance * s2, h.noise_variance * s2)
}

/// One lengthscale per feature, positive values, free ones above their
/// lower bounds.
pub(crate) fn check_hypers(config: &DklConfig, net: &Mlp, h: &Hyperparameters) -> Result<()> {
    check_architecture(net, h.lengthscales.len(), "the number of lengthscales")?;
    h.validate(net.output_dim())?;
    let b = &config.lower_bounds;
    let fixed = &config.fixed;
    let bad = |name: String, v: f64, lower: f64| {
        Err(DklError::Gp(gp::GpError::InvalidHyperparameter {
            name,
            value: v,
            reason: format!("a trained hyperparameter must lie above its lower bound {lower:e} (model units)"),
        }))
    };
    if !fixed.lengthscales {
        for (k, &l) in h.lengthscales.iter().enumerate() {
            if !(l > b.lengthscale) {
                return bad(format!("lengthscales[{k}]"), l, b.lengthscale);
            }
        }
    }
    if !fixed.signal_variance && !(h.signal_variance > b.signal_variance) {
        return bad("signal_variance".into(), h.signal_variance, b.signal_variance);
    }
    if !fixed.noise_variance && !(h.noise_variance > b.noise_variance) {
        return bad("noise_variance".into(), h.noise_variance, b.noise_variance);
    }
    Ok(())
}

/// Sample standard deviation (`n - 1`), 1 for constant or single columns.
fn scale_of(values: impl Iterator<Item = f64> + Clone, n: usize) -> f64 {
    if n < 2 {
        return 1.0;
    }
    let mean = values.clone().sum::<f64>() / n as f64;
    let var = values.map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let sd = var.sqrt();
    if sd > 1e-12 * mean.abs().max(1.0) { sd } else { 1.0 }
}

/// Initial hyperparameters in model units: `config.initial` over values
/// from the data (lengthscales: standard deviations of the train-mode
/// features of all inputs; signal variance: target variance; noise: 1% of
/// it), each at least ten times its lower bound.
pub(crate) fn initial_hyperparameters(
    config: &DklConfig,
    net: &Mlp,
    x_model: &Mat<f64>,
    y_model: &Mat<f64>,
    st: &Standardization,
) -> Result<Hyperparameters> {
    let d = net.output_dim();
    let b = &config.lower_bounds;
    let init = &config.initial;
    let lengthscales = match &init.lengthscales {
        Some(ls) => {
            check_architecture(
                net,
                ls.len(),
                "the number of initial lengthscales (initial.lengthscales)",
            )?;
            ls.clone()
        }
        None => {
            let n = x_model.nrows();
            let phi = if net.has_batch_norm() && n >= 2 {
                net.features_train(x_model.as_ref())?
            } else {
                net.features(x_model.as_ref())?
            };
            (0..d)
                .map(|k| scale_of((0..n).map(|i| phi[(i, k)]), n).max(10.0 * b.lengthscale))
                .collect()
        }
    };
    let n = y_model.nrows();
    let sf2_auto = scale_of((0..n).map(|i| y_model[(i, 0)]), n).powi(2);
    let s2 = st.target_scale * st.target_scale;
    let signal_variance = init
        .signal_variance
        .map_or(sf2_auto.max(10.0 * b.signal_variance), |v| v / s2);
    let noise_variance = init
        .noise_variance
        .map_or((0.01 * sf2_auto).max(10.0 * b.noise_variance), |v| v / s2);
    let h = Hyperparameters::new(lengthscales, signal_variance, noise_variance);
    check_hypers(config, net, &h)?;
    Ok(h)
}

/// Rows of `a` then rows of `b` (both `cols` wide).
pub(crate) fn vstack(a: MatRef<'_, f64>, b: MatRef<'_, f64>, cols: usize) -> Result<Mat<f64>> {
    if b.ncols() != cols {
        return Err(DklError::DimensionMismatch {
            what: "columns of the appended rows",
            expected: cols,
            got: b.ncols(),
        });
    }
    let n0 = a.nrows();
    Ok(Mat::from_fn(n0 + b.nrows(), cols, |i, j| {
        if i < n0 { a[(i, j)] } else { b[(i - n0, j)] }
    }))
}
