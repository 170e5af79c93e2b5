//! [`MultiDkl`]: a deep-kernel GP per output dimension on shared inputs, as
//! the thesis models the state differences: one network per output (the
//! default), or one network shared by all outputs.

use std::sync::{Arc, OnceLock};

use ad_core::optim::Control;
use ad_core::{JitterPolicy, Tape, Var};
use faer::{Mat, MatRef};
use gp::{
    Hyperparameters, Kernel, KernelKind, Posterior, Prediction, Predictive, Standardization, TapePrediction,
    VarianceKind,
};
use rayon::prelude::*;

use crate::config::DklConfig;
use crate::data::{derive_seed, validate_test, validate_training};
use crate::error::{DklError, Result};
use crate::kernel::DeepKernel;
use crate::mlp::{EvalNetwork, Mlp};
use crate::model::{
    DklGp, TapeHead, head_mean_on_tape, head_prediction, hypers_to_data, initial_hyperparameters,
    inputs_to_model_on_tape, log_marginal_likelihood, prediction_head, vstack,
};
use crate::train::{self, EpochRecord, Parts, TrainReport};

/// One network, one GP per output over its features.
#[derive(Debug, Clone)]
pub(crate) struct Shared<K: Kernel> {
    pub(crate) config: DklConfig,
    pub(crate) kernel: DeepKernel<K>,
    pub(crate) x: Mat<f64>,
    /// `n x D`, data units.
    pub(crate) y: Mat<f64>,
    /// Per output (the input parts are equal).
    pub(crate) standardization: Vec<Standardization>,
    pub(crate) x_model: Mat<f64>,
    pub(crate) y_model: Vec<Mat<f64>>,
    /// Per output, model units.
    pub(crate) hypers: Vec<Hyperparameters>,
    pub(crate) policy: JitterPolicy,
    cache: OnceLock<Arc<SharedFitted<K>>>,
}

#[derive(Debug)]
struct SharedFitted<K: Kernel> {
    eval: EvalNetwork,
    posteriors: Vec<Arc<Posterior<K>>>,
}

#[derive(Debug, Clone)]
pub(crate) enum Layout<K: Kernel> {
    Independent(Vec<DklGp<K>>),
    Shared(Box<Shared<K>>),
}

/// Deep-kernel GPs for `D` outputs on the same inputs (`n x E` inputs,
/// `n x D` targets).
///
/// - Independent (default, the thesis's setting): one [`DklGp`] per output,
///   each with its own network (seeded from the network seed and the
///   output index), standardisation and hyperparameters, trained in
///   parallel (rayon; per-output seeds, so the result does not depend on
///   scheduling).
/// - Shared (`config.shared_network = true`): one network, one set of
///   kernel hyperparameters per output; training minimises the sum of the
///   outputs' objectives.
///
/// ```
/// use dkl::{DklConfig, MultiDkl};
/// use gp::{Predictive, VarianceKind};
/// let x = faer::Mat::from_fn(24, 2, |i, j| ((i * (j + 2)) % 9) as f64 / 9.0);
/// let y = faer::Mat::from_fn(24, 2, |i, a| if a == 0 { x[(i, 0)].sin() } else { x[(i, 1)] });
/// let mut config = DklConfig::default();
/// config.network.hidden = vec![8];
/// config.training.epochs = 5;
/// let mut model = MultiDkl::new(config, x.as_ref(), y.as_ref())?;
/// let reports = model.fit()?;
/// assert_eq!(reports.len(), 2);
/// let p = model.predict(x.as_ref(), VarianceKind::Noisy)?;
/// assert_eq!((p.mean.nrows(), p.mean.ncols()), (24, 2));
/// # Ok::<(), dkl::DklError>(())
/// ```
#[derive(Debug, Clone)]
pub struct MultiDkl<K: Kernel = KernelKind> {
    pub(crate) layout: Layout<K>,
}

impl MultiDkl<KernelKind> {
    /// A model of targets `y` (`n x D`) at inputs `x` (`n x E`) with kernel
    /// `config.kernel` over fresh networks `config.network`, one per output
    /// or one shared as `config.shared_network` says.
    pub fn new(config: DklConfig, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<Self> {
        config.validate()?;
        check_outputs(y)?;
        validate_training(x, y, y.ncols())?;
        if config.shared_network {
            let net = Mlp::new(x.ncols(), &config.network)?;
            let kernel = DeepKernel::new(config.kernel, net);
            return Self::shared_with_kernel(config, kernel, x, y);
        }
        let outputs = (0..y.ncols())
            .map(|a| {
                let seed = derive_seed(config.network.seed, &[a as u64]);
                let net = Mlp::with_seed(x.ncols(), &config.network, seed)?;
                let kernel = DeepKernel::new(config.kernel, net);
                DklGp::build(config.clone(), kernel, x.to_owned(), y.subcols(a, 1).to_owned(), a)
                    .map_err(|e| e.for_output(a))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            layout: Layout::Independent(outputs),
        })
    }
}

fn check_outputs(y: MatRef<'_, f64>) -> Result<()> {
    if y.ncols() == 0 {
        return Err(DklError::NoData {
            what: "the training targets (0 columns: a multi-output model needs at least one output)",
        });
    }
    Ok(())
}

impl<K: Kernel> MultiDkl<K> {
    /// Independent outputs from single-output models on the same inputs.
    pub fn from_outputs(mut outputs: Vec<DklGp<K>>) -> Result<Self> {
        let Some(first) = outputs.first() else {
            return Err(DklError::NoData {
                what: "the list of outputs (empty)",
            });
        };
        let x0 = first.inputs().to_owned();
        for (a, m) in outputs.iter_mut().enumerate() {
            if m.inputs() != x0.as_ref() {
                return Err(DklError::InvalidConfig {
                    field: "outputs",
                    reason: format!("output {a} has other training inputs than output 0"),
                });
            }
            m.set_output_index(a);
        }
        Ok(Self {
            layout: Layout::Independent(outputs),
        })
    }

    /// One shared network (the deep kernel's) for every column of `y`.
    pub fn shared_with_kernel(
        config: DklConfig,
        kernel: DeepKernel<K>,
        x: MatRef<'_, f64>,
        y: MatRef<'_, f64>,
    ) -> Result<Self> {
        config.validate()?;
        check_outputs(y)?;
        validate_training(x, y, y.ncols())?;
        if kernel.input_dim() != x.ncols() {
            return Err(DklError::DimensionMismatch {
                what: "network input width (the columns of the training inputs)",
                expected: x.ncols(),
                got: kernel.input_dim(),
            });
        }
        let d = y.ncols();
        let mut standardization = Vec::with_capacity(d);
        let mut y_model = Vec::with_capacity(d);
        let mut hypers = Vec::with_capacity(d);
        for a in 0..d {
            let ya = y.subcols(a, 1);
            let st = Standardization::fit(x, ya, config.standardize.into());
            let ym = st.targets_to_model(ya);
            let xm = st.inputs_to_model(x);
            hypers
                .push(initial_hyperparameters(&config, kernel.network(), &xm, &ym, &st).map_err(|e| e.for_output(a))?);
            y_model.push(ym);
            standardization.push(st);
        }
        let x_model = standardization[0].inputs_to_model(x);
        Ok(Self {
            layout: Layout::Shared(Box::new(Shared {
                config,
                kernel,
                x: x.to_owned(),
                y: y.to_owned(),
                standardization,
                x_model,
                y_model,
                hypers,
                policy: JitterPolicy::default(),
                cache: OnceLock::new(),
            })),
        })
    }

    /// Whether one network serves every output.
    pub fn is_shared(&self) -> bool {
        matches!(self.layout, Layout::Shared(_))
    }

    /// Number of outputs `D`.
    pub fn num_outputs(&self) -> usize {
        match &self.layout {
            Layout::Independent(o) => o.len(),
            Layout::Shared(s) => s.y_model.len(),
        }
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        match &self.layout {
            Layout::Independent(o) => o[0].len(),
            Layout::Shared(s) => s.x.nrows(),
        }
    }

    /// Whether there are no training points (never true).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The per-output models, when the networks are independent.
    pub fn outputs(&self) -> Option<&[DklGp<K>]> {
        match &self.layout {
            Layout::Independent(o) => Some(o),
            Layout::Shared(_) => None,
        }
    }

    /// The networks: one per output, or the shared one.
    pub fn networks(&self) -> Vec<&Mlp> {
        match &self.layout {
            Layout::Independent(o) => o.iter().map(DklGp::network).collect(),
            Layout::Shared(s) => vec![s.kernel.network()],
        }
    }

    /// The hyperparameters of every output (variances in data units).
    pub fn hyperparameters(&self) -> Vec<Hyperparameters> {
        match &self.layout {
            Layout::Independent(o) => o.iter().map(DklGp::hyperparameters).collect(),
            Layout::Shared(s) => s
                .hypers
                .iter()
                .zip(&s.standardization)
                .map(|(h, st)| hypers_to_data(h, st))
                .collect(),
        }
    }

    /// Replaces the training data (`y`: `n x D`); standardisations are kept.
    pub fn set_data(&mut self, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<()> {
        validate_training(x, y, self.num_outputs())?;
        match &mut self.layout {
            Layout::Independent(o) => {
                let mut updated = o.clone();
                for (a, m) in updated.iter_mut().enumerate() {
                    m.set_data(x, y.subcols(a, 1)).map_err(|e| e.for_output(a))?;
                }
                *o = updated;
            }
            Layout::Shared(s) => {
                if x.ncols() != s.x.ncols() {
                    return Err(DklError::DimensionMismatch {
                        what: "columns of the new training inputs (the input dimension)",
                        expected: s.x.ncols(),
                        got: x.ncols(),
                    });
                }
                s.x = x.to_owned();
                s.y = y.to_owned();
                s.x_model = s.standardization[0].inputs_to_model(x);
                for (a, st) in s.standardization.iter().enumerate() {
                    s.y_model[a] = st.targets_to_model(y.subcols(a, 1));
                }
                s.cache = OnceLock::new();
            }
        }
        Ok(())
    }

    /// Appends training points (`k x E`, `k x D`).
    pub fn append(&mut self, x_new: MatRef<'_, f64>, y_new: MatRef<'_, f64>) -> Result<()> {
        validate_training(x_new, y_new, self.num_outputs())?;
        let (x, y) = match &self.layout {
            Layout::Independent(o) => {
                let x = o[0].inputs();
                let y = Mat::from_fn(x.nrows(), o.len(), |i, a| o[a].targets()[(i, 0)]);
                (vstack(x, x_new, x.ncols())?, vstack(y.as_ref(), y_new, o.len())?)
            }
            Layout::Shared(s) => (
                vstack(s.x.as_ref(), x_new, s.x.ncols())?,
                vstack(s.y.as_ref(), y_new, s.y.ncols())?,
            ),
        };
        self.set_data(x.as_ref(), y.as_ref())
    }

    /// Trains every output (independent networks in parallel); one report
    /// per network.
    pub fn fit(&mut self) -> Result<Vec<TrainReport>> {
        self.fit_observed(&|_| Control::Continue)
    }

    /// Trains, calling `observer` (from worker threads for independent
    /// networks) after every epoch of every network.
    pub fn fit_observed(&mut self, observer: &(dyn Fn(&EpochRecord) -> Control + Sync)) -> Result<Vec<TrainReport>> {
        match &mut self.layout {
            Layout::Independent(o) => {
                let results: Vec<Result<TrainReport>> = o.par_iter_mut().map(|m| m.fit_observed(observer)).collect();
                results
                    .into_iter()
                    .enumerate()
                    .map(|(a, r)| r.map_err(|e| e.for_output(a)))
                    .collect()
            }
            Layout::Shared(s) => {
                let policy = s.policy.clone();
                let config = s.config.clone();
                let result = {
                    let (base, net) = s.kernel.parts_mut();
                    let mut parts = Parts {
                        base,
                        net,
                        x: s.x_model.as_ref(),
                        ys: &s.y_model,
                        hypers: &mut s.hypers,
                    };
                    let mut obs = |r: &EpochRecord| observer(r);
                    train::run(&mut parts, &config, &policy, 0, &mut obs)
                };
                s.cache = OnceLock::new();
                let mut report = result?;
                report.log_marginal_likelihood = self.log_marginal_likelihood()?;
                report.hyperparameters = self.hyperparameters();
                Ok(vec![report])
            }
        }
    }

    /// `log p(Y | X)` summed over the outputs, eval mode, data units.
    pub fn log_marginal_likelihood(&self) -> Result<f64> {
        match &self.layout {
            Layout::Independent(o) => o
                .iter()
                .enumerate()
                .map(|(a, m)| m.log_marginal_likelihood().map_err(|e| e.for_output(a)))
                .sum(),
            Layout::Shared(s) => {
                let f = s.fitted()?;
                Ok(f.posteriors
                    .iter()
                    .zip(&s.y_model)
                    .zip(&s.standardization)
                    .map(|((p, y), st)| log_marginal_likelihood(p, y.as_ref(), st.target_scale))
                    .sum())
            }
        }
    }

    /// The eval-mode posterior of every output (model units).
    pub fn posteriors(&self) -> Result<Vec<Arc<Posterior<K>>>> {
        match &self.layout {
            Layout::Independent(o) => o.iter().map(DklGp::posterior).collect(),
            Layout::Shared(s) => Ok(s.fitted()?.posteriors.clone()),
        }
    }

    fn input_width(&self) -> usize {
        match &self.layout {
            Layout::Independent(o) => o[0].input_dim(),
            Layout::Shared(s) => s.x.ncols(),
        }
    }
}

impl<K: Kernel> Shared<K> {
    fn fitted(&self) -> Result<Arc<SharedFitted<K>>> {
        if let Some(f) = self.cache.get() {
            return Ok(Arc::clone(f));
        }
        let eval = self.kernel.network().eval_network();
        let phi = eval.forward(self.x_model.as_ref());
        let posteriors = self
            .y_model
            .iter()
            .zip(&self.hypers)
            .enumerate()
            .map(|(a, (y, h))| {
                Posterior::new(
                    self.kernel.base().clone(),
                    phi.clone(),
                    y.clone(),
                    h.clone(),
                    &self.policy,
                )
                .map(Arc::new)
                .map_err(|e| DklError::from(e).for_output(a))
            })
            .collect::<Result<Vec<_>>>()?;
        let f = Arc::new(SharedFitted { eval, posteriors });
        let _ = self.cache.set(Arc::clone(&f));
        Ok(f)
    }

    pub(crate) fn from_saved(
        config: DklConfig,
        kernel: DeepKernel<K>,
        x: Mat<f64>,
        y: Mat<f64>,
        standardization: Vec<Standardization>,
        hypers: Vec<Hyperparameters>,
    ) -> Self {
        let x_model = standardization[0].inputs_to_model(x.as_ref());
        let y_model = standardization
            .iter()
            .enumerate()
            .map(|(a, st)| st.targets_to_model(y.subcols(a, 1)))
            .collect();
        Self {
            config,
            kernel,
            x,
            y,
            standardization,
            x_model,
            y_model,
            hypers,
            policy: JitterPolicy::default(),
            cache: OnceLock::new(),
        }
    }
}

impl<K: Kernel> Predictive for MultiDkl<K> {
    type Error = DklError;

    fn input_dim(&self) -> usize {
        self.input_width()
    }

    fn output_dim(&self) -> usize {
        self.num_outputs()
    }

    fn predict(&self, x: MatRef<'_, f64>, variance: VarianceKind) -> Result<Prediction> {
        validate_test(x, self.input_width())?;
        let (m, p) = (x.nrows(), self.num_outputs());
        let mut mean = Mat::zeros(m, p);
        let mut var = Mat::zeros(m, p);
        let mut put = |a: usize, (mu, v): (Vec<f64>, Vec<f64>)| {
            for j in 0..m {
                mean[(j, a)] = mu[j];
                var[(j, a)] = v[j];
            }
        };
        match &self.layout {
            Layout::Independent(o) => {
                for (a, model) in o.iter().enumerate() {
                    put(a, model.predict_columns(x, variance).map_err(|e| e.for_output(a))?);
                }
            }
            Layout::Shared(s) => {
                let f = s.fitted()?;
                let phi = f.eval.forward(s.standardization[0].inputs_to_model(x).as_ref());
                for (a, (post, st)) in f.posteriors.iter().zip(&s.standardization).enumerate() {
                    put(a, head_prediction(post, phi.as_ref(), st, variance)?);
                }
            }
        }
        Ok(Prediction { mean, variance: var })
    }

    fn predict_on_tape(&self, tape: &mut Tape, x: Var, variance: VarianceKind) -> Result<TapePrediction> {
        let heads = self.tape_heads(tape, x, &prediction_head(variance))?;
        let (means, vars): (Vec<Var>, Vec<Var>) = heads.into_iter().unzip();
        Ok(TapePrediction {
            mean: side_by_side(tape, &means)?,
            variance: side_by_side(tape, &vars)?,
        })
    }

    fn predict_mean_on_tape(&self, tape: &mut Tape, x: Var) -> Result<Var> {
        let means = self.tape_heads(tape, x, &head_mean_on_tape)?;
        side_by_side(tape, &means)
    }
}

impl<K: Kernel> MultiDkl<K> {
    /// `head` of every output at the rows of `x`, in output order (a shared
    /// network puts `x` through it once).
    fn tape_heads<T>(&self, tape: &mut Tape, x: Var, head: &impl TapeHead<K, T>) -> Result<Vec<T>> {
        validate_test(tape.value(x)?, self.input_width())?;
        match &self.layout {
            Layout::Independent(o) => o
                .iter()
                .enumerate()
                .map(|(a, model)| model.tape_head(tape, x, head).map_err(|e| e.for_output(a)))
                .collect(),
            Layout::Shared(s) => {
                let f = s.fitted()?;
                let xs = inputs_to_model_on_tape(tape, x, &s.standardization[0])?;
                let phi = f.eval.forward_on_tape(tape, xs)?;
                f.posteriors
                    .iter()
                    .zip(&s.standardization)
                    .map(|(post, st)| head(tape, post, phi, st))
                    .collect()
            }
        }
    }
}

/// One output's column as it is, several side by side.
fn side_by_side(tape: &mut Tape, columns: &[Var]) -> Result<Var> {
    match columns {
        [one] => Ok(*one),
        _ => Ok(tape.hcat(columns)?),
    }
}
