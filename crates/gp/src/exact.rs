//! [`ExactGp`]: one exact GP regression model (one output), with its data,
//! hyperparameters, training and cached posterior.

use std::sync::{Arc, OnceLock};

use ad_core::optim::Control;
use ad_core::{JitterPolicy, Tape, Var};
use faer::{Mat, MatRef};

use crate::config::GpConfig;
use crate::data::{Standardization, auto_hyperparameters, validate_test, validate_training};
use crate::error::{GpError, Result};
use crate::hyper::{HyperLayout, Hyperparameters};
use crate::posterior::{Posterior, TapePart, predict_part_means_on_tape, predict_parts_on_tape};
use crate::predict::{Prediction, Predictive, TapePrediction, VarianceKind};
use crate::train::{Objective, TrainProgress, TrainReport, TrainSetup, train};

/// An exact Gaussian-process regression model with one output (maths.md
/// section 2).
///
/// Hyperparameters are given and reported in data units; with
/// standardisation on, the model works in model units internally (see
/// [`Standardization`]). The posterior (`L`, `beta`) is computed on first
/// use and cached until the data or the hyperparameters change.
///
/// ```
/// use gp::{ExactGp, GpConfig, Predictive, VarianceKind};
/// let x = faer::Mat::from_fn(20, 1, |i, _| i as f64 / 19.0);
/// let y = faer::Mat::from_fn(20, 1, |i, _| (6.0 * x[(i, 0)]).sin());
/// let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref())?;
/// let report = gp.fit()?;
/// assert!(report.log_marginal_likelihood.is_finite());
/// let p = gp.predict(faer::mat![[0.5]].as_ref(), VarianceKind::Latent)?;
/// assert!((p.mean[(0, 0)] - 3.0f64.sin()).abs() < 0.05);
/// # Ok::<(), gp::GpError>(())
/// ```
#[derive(Debug, Clone)]
pub struct ExactGp {
    config: GpConfig,
    output: usize,
    x: Mat<f64>,
    y: Mat<f64>,
    standardization: Standardization,
    x_model: Mat<f64>,
    y_model: Mat<f64>,
    /// Model units.
    hypers: Hyperparameters,
    policy: JitterPolicy,
    cache: OnceLock<Arc<Posterior>>,
}

impl ExactGp {
    /// A model of targets `y` (`n x 1`) at inputs `x` (`n x d`), with
    /// initial hyperparameters from `config.initial` and the data.
    pub fn new(config: GpConfig, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<Self> {
        config.validate()?;
        validate_training(x, y, 1)?;
        Self::build(config, x.to_owned(), y.to_owned(), 0)
    }

    pub(crate) fn build(config: GpConfig, x: Mat<f64>, y: Mat<f64>, output: usize) -> Result<Self> {
        let standardization = Standardization::fit(x.as_ref(), y.as_ref(), config.standardize);
        let x_model = standardization.inputs_to_model(x.as_ref());
        let y_model = standardization.targets_to_model(y.as_ref());
        let hypers = initial_hyperparameters(&config, &standardization, &x_model, &y_model)?;
        Ok(Self {
            config,
            output,
            x,
            y,
            standardization,
            x_model,
            y_model,
            hypers,
            policy: JitterPolicy::default(),
            cache: OnceLock::new(),
        })
    }

    /// Rebuilds a model from saved parts (no refitting of the scalings).
    pub(crate) fn from_parts(
        config: GpConfig,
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
            output,
            x,
            y,
            standardization,
            x_model,
            y_model,
            hypers: model_hypers,
            policy: JitterPolicy::default(),
            cache: OnceLock::new(),
        }
    }

    pub(crate) fn set_output_index(&mut self, output: usize) {
        self.output = output;
    }

    /// The configuration.
    pub fn config(&self) -> &GpConfig {
        &self.config
    }

    /// Which output dimension this model is (0 unless part of a
    /// [`crate::MultiOutputGp`]); errors name it.
    pub fn output_index(&self) -> usize {
        self.output
    }

    /// Number of training points `n`.
    pub fn len(&self) -> usize {
        self.x.nrows()
    }

    /// Whether the model has no training points (never true: a model needs one).
    pub fn is_empty(&self) -> bool {
        self.x.nrows() == 0
    }

    /// Input dimension `d`.
    pub fn input_dim(&self) -> usize {
        self.x.ncols()
    }

    /// Training inputs (`n x d`, data units).
    pub fn inputs(&self) -> MatRef<'_, f64> {
        self.x.as_ref()
    }

    /// Training targets (`n x 1`, data units).
    pub fn targets(&self) -> MatRef<'_, f64> {
        self.y.as_ref()
    }

    /// The maps between data and model units.
    pub fn standardization(&self) -> &Standardization {
        &self.standardization
    }

    /// The hyperparameters in data units.
    pub fn hyperparameters(&self) -> Hyperparameters {
        self.standardization.hyperparameters_to_data(&self.hypers)
    }

    /// The hyperparameters in model units (what the optimiser and the
    /// [`Posterior`] see).
    pub fn model_hyperparameters(&self) -> &Hyperparameters {
        &self.hypers
    }

    /// Sets the hyperparameters (data units). Free ones must lie above
    /// their lower bounds (model units).
    pub fn set_hyperparameters(&mut self, h: Hyperparameters) -> Result<()> {
        h.validate(self.input_dim())?;
        let model = self.standardization.hyperparameters_to_model(&h);
        self.set_model_hyperparameters(model)
    }

    /// Sets the hyperparameters in model units.
    pub fn set_model_hyperparameters(&mut self, h: Hyperparameters) -> Result<()> {
        h.validate(self.input_dim())?;
        check_free_bounds(&self.config, &h)?;
        self.hypers = h;
        self.cache = OnceLock::new();
        Ok(())
    }

    /// Re-initialises the hyperparameters from the configuration and the
    /// current data.
    pub fn reset_hyperparameters(&mut self) -> Result<()> {
        self.hypers = initial_hyperparameters(&self.config, &self.standardization, &self.x_model, &self.y_model)?;
        self.cache = OnceLock::new();
        Ok(())
    }

    /// The jitter ladder used for every factorisation (maths.md default).
    pub fn jitter_policy(&self) -> &JitterPolicy {
        &self.policy
    }

    /// Replaces the jitter ladder.
    pub fn set_jitter_policy(&mut self, policy: JitterPolicy) {
        self.policy = policy;
        self.cache = OnceLock::new();
    }

    /// Replaces the training data. The scalings are refitted (when
    /// standardisation is on) and the hyperparameters keep their values in
    /// data units; the input dimension must not change.
    pub fn set_data(&mut self, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<()> {
        validate_training(x, y, 1)?;
        if x.ncols() != self.input_dim() {
            return Err(GpError::DimensionMismatch {
                what: "columns of the new training inputs (the input dimension)",
                expected: self.input_dim(),
                got: x.ncols(),
            });
        }
        let data_hypers = self.hyperparameters();
        let st = Standardization::fit(x, y, self.config.standardize);
        let hypers = st.hyperparameters_to_model(&data_hypers);
        self.x_model = st.inputs_to_model(x);
        self.y_model = st.targets_to_model(y);
        self.x = x.to_owned();
        self.y = y.to_owned();
        self.standardization = st;
        self.hypers = hypers;
        self.cache = OnceLock::new();
        Ok(())
    }

    /// Appends training points (`x_new`: `k x d`, `y_new`: `k x 1`, data
    /// units). The scalings are kept; a cached posterior is extended by a
    /// block update of its factor instead of being recomputed. On error the
    /// model is unchanged.
    pub fn append(&mut self, x_new: MatRef<'_, f64>, y_new: MatRef<'_, f64>) -> Result<()> {
        validate_training(x_new, y_new, 1)?;
        if x_new.ncols() != self.input_dim() {
            return Err(GpError::DimensionMismatch {
                what: "columns of the appended inputs (the input dimension)",
                expected: self.input_dim(),
                got: x_new.ncols(),
            });
        }
        let xm_new = self.standardization.inputs_to_model(x_new);
        let ym_new = self.standardization.targets_to_model(y_new);
        let extended = match self.cache.get() {
            Some(p) => Some(Arc::new(p.extended(xm_new.as_ref(), ym_new.as_ref(), &self.policy)?)),
            None => None,
        };
        self.x = vstack(self.x.as_ref(), x_new);
        self.y = vstack(self.y.as_ref(), y_new);
        self.x_model = vstack(self.x_model.as_ref(), xm_new.as_ref());
        self.y_model = vstack(self.y_model.as_ref(), ym_new.as_ref());
        self.cache = OnceLock::new();
        if let Some(p) = extended {
            let _ = self.cache.set(p);
        }
        Ok(())
    }

    /// The posterior (`L`, `beta`, model units), computed now if the data or
    /// hyperparameters changed since it was last computed.
    pub fn posterior(&self) -> Result<Arc<Posterior>> {
        if let Some(p) = self.cache.get() {
            return Ok(Arc::clone(p));
        }
        let p = Arc::new(Posterior::for_output(
            self.config.kernel,
            self.x_model.clone(),
            self.y_model.clone(),
            self.hypers.clone(),
            &self.policy,
            self.output,
        )?);
        // Another thread may have won the race; either value is the same.
        let _ = self.cache.set(Arc::clone(&p));
        Ok(p)
    }

    /// Whether the posterior is currently cached.
    pub fn has_cached_posterior(&self) -> bool {
        self.cache.get().is_some()
    }

    /// Trains the hyperparameters: minimises the negative log marginal
    /// likelihood (minus the log prior with priors) over the free
    /// hyperparameters with the optimiser of [`crate::TrainingConfig`], from
    /// the current values and from its seeded random restarts, and keeps the
    /// best. A point where even the jitter ladder cannot factorise `Ky` is
    /// reported to the optimiser as `+inf` so that a line search backs off.
    pub fn fit(&mut self) -> Result<TrainReport> {
        self.fit_observed(|_| Control::Continue)
    }

    /// Trains, calling `observer` after every objective evaluation; it may
    /// stop the current start.
    pub fn fit_observed(&mut self, mut observer: impl FnMut(&TrainProgress) -> Control) -> Result<TrainReport> {
        let setup = TrainSetup {
            kernel: self.config.kernel,
            layout: self.layout(),
            priors: self.config.priors,
            training: &self.config.training,
            policy: &self.policy,
            output: self.output,
        };
        let (h, mut report) = train(
            &setup,
            self.x_model.as_ref(),
            self.y_model.as_ref(),
            &self.hypers,
            &mut observer,
        )?;
        report.hyperparameters = self.standardization.hyperparameters_to_data(&h);
        self.hypers = h;
        self.cache = OnceLock::new();
        Ok(report)
    }

    fn layout(&self) -> HyperLayout {
        HyperLayout {
            dim: self.input_dim(),
            fixed: self.config.fixed,
            transform: self.config.transform,
            bounds: self.config.lower_bounds,
        }
    }

    /// `log p(y | X, theta)` of the training targets in data units.
    pub fn log_marginal_likelihood(&self) -> Result<f64> {
        let p = self.posterior()?;
        let n = self.len();
        let (l, beta) = (p.factor(), p.beta());
        let mut v = -0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        for i in 0..n {
            v -= 0.5 * self.y_model[(i, 0)] * beta[(i, 0)] + l[(i, i)].ln();
        }
        Ok(v - n as f64 * self.standardization.target_scale.ln())
    }

    /// `log p(y | X, theta)` (data units) and its gradient with respect to
    /// the natural hyperparameters in data units, by the fused node of
    /// [`crate::MarginalLikelihood`].
    pub fn log_marginal_likelihood_and_gradient(&self) -> Result<(f64, Hyperparameters)> {
        let mut obj = Objective::new(
            self.config.kernel,
            self.x_model.as_ref(),
            self.y_model.as_ref(),
            self.layout(),
            None,
            self.hypers.clone(),
            &self.policy,
            self.output,
        );
        let (nlml, g) = obj.nlml_natural(&self.hypers)?;
        let st = &self.standardization;
        let s2 = st.target_scale * st.target_scale;
        let grad = Hyperparameters {
            lengthscales: g
                .lengthscales
                .iter()
                .zip(&st.input_scale)
                .map(|(g, s)| -g / s)
                .collect(),
            signal_variance: -g.signal_variance / s2,
            noise_variance: -g.noise_variance / s2,
        };
        let n = self.len() as f64;
        Ok((-nlml - n * st.target_scale.ln(), grad))
    }

    /// The latent predictive covariance (`m x m`, data units) of the rows of
    /// `x` (`m x d`).
    pub fn predict_covariance(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        validate_test(x, self.input_dim())?;
        let xs = self.standardization.inputs_to_model(x);
        let c = self.posterior()?.covariance(xs.as_ref())?;
        let s2 = self.standardization.target_scale.powi(2);
        Ok(Mat::from_fn(c.nrows(), c.ncols(), |i, j| s2 * c[(i, j)]))
    }

    pub(crate) fn tape_part(&self, variance: VarianceKind) -> Result<TapePart<crate::KernelKind>> {
        let st = &self.standardization;
        let standardization = (!(st.inputs_identity() && st.targets_identity())).then(|| st.clone());
        Ok(TapePart {
            posterior: self.posterior()?,
            standardization,
            noisy: variance == VarianceKind::Noisy,
        })
    }

    /// Mean and variance per row of `x`, as columns (data units).
    pub(crate) fn predict_columns(&self, x: MatRef<'_, f64>, variance: VarianceKind) -> Result<(Vec<f64>, Vec<f64>)> {
        validate_test(x, self.input_dim())?;
        let post = self.posterior()?;
        let st = &self.standardization;
        let xs;
        let xm = if st.inputs_identity() {
            x
        } else {
            xs = st.inputs_to_model(x);
            xs.as_ref()
        };
        let (mut mean, mut var) = post.mean_and_variance(xm)?;
        let noise = match variance {
            VarianceKind::Latent => 0.0,
            VarianceKind::Noisy => self.hypers.noise_variance,
        };
        let (ym, ys) = (st.target_mean, st.target_scale);
        for (m, v) in mean.iter_mut().zip(var.iter_mut()) {
            *m = ym + ys * *m;
            *v = ys * ys * (*v + noise);
        }
        Ok((mean, var))
    }
}

impl Predictive for ExactGp {
    type Error = GpError;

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
        predict_parts_on_tape(tape, x, vec![self.tape_part(variance)?])
    }

    fn predict_mean_on_tape(&self, tape: &mut Tape, x: Var) -> Result<Var> {
        predict_part_means_on_tape(tape, x, vec![self.tape_part(VarianceKind::Latent)?])
    }
}

/// Rows of `a` then rows of `b`.
pub(crate) fn vstack(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let n0 = a.nrows();
    Mat::from_fn(n0 + b.nrows(), a.ncols(), |i, j| {
        if i < n0 { a[(i, j)] } else { b[(i - n0, j)] }
    })
}

/// Free hyperparameters must lie above their lower bounds.
fn check_free_bounds(config: &GpConfig, h: &Hyperparameters) -> Result<()> {
    let b = &config.lower_bounds;
    let check = |name: String, v: f64, lower: f64| {
        if v > lower {
            Ok(())
        } else {
            Err(GpError::InvalidHyperparameter {
                name,
                value: v,
                reason: format!("a trained hyperparameter must lie above its lower bound {lower:e} (model units)"),
            })
        }
    };
    if !config.fixed.lengthscales {
        for (k, &l) in h.lengthscales.iter().enumerate() {
            check(format!("lengthscales[{k}]"), l, b.lengthscale)?;
        }
    }
    if !config.fixed.signal_variance {
        check("signal_variance".into(), h.signal_variance, b.signal_variance)?;
    }
    if !config.fixed.noise_variance {
        check("noise_variance".into(), h.noise_variance, b.noise_variance)?;
    }
    Ok(())
}

/// Initial hyperparameters in model units: explicit values of
/// `config.initial` (data units) over data-based ones.
pub(crate) fn initial_hyperparameters(
    config: &GpConfig,
    st: &Standardization,
    x_model: &Mat<f64>,
    y_model: &Mat<f64>,
) -> Result<Hyperparameters> {
    let d = x_model.ncols();
    let auto = auto_hyperparameters(x_model.as_ref(), y_model.as_ref());
    let b = &config.lower_bounds;
    let init = &config.initial;
    let s2 = st.target_scale * st.target_scale;
    let lengthscales = match &init.lengthscales {
        Some(ls) => {
            if ls.len() != d {
                return Err(GpError::DimensionMismatch {
                    what: "number of initial lengthscales (initial.lengthscales) for the input dimension",
                    expected: d,
                    got: ls.len(),
                });
            }
            ls.iter().zip(&st.input_scale).map(|(l, s)| l / s).collect()
        }
        None => auto.lengthscales.iter().map(|&l| l.max(10.0 * b.lengthscale)).collect(),
    };
    let signal_variance = init
        .signal_variance
        .map_or(auto.signal_variance.max(10.0 * b.signal_variance), |v| v / s2);
    let noise_variance = init
        .noise_variance
        .map_or(auto.noise_variance.max(10.0 * b.noise_variance), |v| v / s2);
    let h = Hyperparameters::new(lengthscales, signal_variance, noise_variance);
    h.validate(d)?;
    check_free_bounds(config, &h)?;
    Ok(h)
}
