//! [`MultiOutputGp`]: one independent exact GP per output dimension on
//! shared inputs, as PILCO models the state differences (maths.md section 1).

use std::sync::Arc;

use ad_core::optim::Control;
use ad_core::{Tape, Var};
use faer::{Mat, MatRef};
use rayon::prelude::*;

use crate::config::GpConfig;
use crate::data::{validate_test, validate_training};
use crate::error::{GpError, Result};
use crate::exact::ExactGp;
use crate::hyper::Hyperparameters;
use crate::posterior::{Posterior, TapePart, predict_part_means_on_tape, predict_parts_on_tape};
use crate::predict::{Prediction, Predictive, TapePrediction, VarianceKind};
use crate::train::{TrainProgress, TrainReport};

/// Independent GPs, one per column of the targets, on the same inputs. Each
/// output has its own hyperparameters, standardisation and posterior;
/// training runs the outputs in parallel (rayon), one tape per worker, each
/// output with its own seeds (derived from the base seed and the output
/// index, so results do not depend on scheduling).
///
/// ```
/// use gp::{GpConfig, MultiOutputGp, Predictive, VarianceKind};
/// let x = faer::Mat::from_fn(15, 2, |i, j| ((i * (j + 2)) % 7) as f64 / 7.0);
/// let y = faer::Mat::from_fn(15, 2, |i, a| if a == 0 { x[(i, 0)].sin() } else { x[(i, 1)].cos() });
/// let mut model = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref())?;
/// let reports = model.fit()?;
/// assert_eq!(reports.len(), 2);
/// let p = model.predict(x.as_ref(), VarianceKind::Noisy)?;
/// assert_eq!((p.mean.nrows(), p.mean.ncols()), (15, 2));
/// # Ok::<(), gp::GpError>(())
/// ```
#[derive(Debug, Clone)]
pub struct MultiOutputGp {
    outputs: Vec<ExactGp>,
}

impl MultiOutputGp {
    /// A model of targets `y` (`n x D`) at inputs `x` (`n x E`), all outputs
    /// with the same configuration.
    pub fn new(config: GpConfig, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<Self> {
        config.validate()?;
        if y.ncols() == 0 {
            return Err(GpError::NoInputDimensions {
                what: "training targets (a multi-output model needs at least one output column)",
            });
        }
        validate_training(x, y, y.ncols())?;
        let outputs = (0..y.ncols())
            .map(|a| {
                let ya = y.subcols(a, 1).to_owned();
                ExactGp::build(config.clone(), x.to_owned(), ya, a).map_err(|e| e.for_output(a))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { outputs })
    }

    /// Wraps already built single-output models (sharing inputs).
    pub(crate) fn from_outputs(mut outputs: Vec<ExactGp>) -> Self {
        for (a, gp) in outputs.iter_mut().enumerate() {
            gp.set_output_index(a);
        }
        Self { outputs }
    }

    /// Number of outputs `D`.
    pub fn num_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// Number of training points.
    pub fn len(&self) -> usize {
        self.outputs[0].len()
    }

    /// Whether there are no training points (never true).
    pub fn is_empty(&self) -> bool {
        self.outputs[0].is_empty()
    }

    /// Input dimension `E`.
    pub fn input_dim(&self) -> usize {
        self.outputs[0].input_dim()
    }

    /// The model of output `a`.
    ///
    /// # Panics
    ///
    /// If `a >= num_outputs()`.
    pub fn output(&self, a: usize) -> &ExactGp {
        &self.outputs[a]
    }

    /// The model of output `a`, mutably (e.g. to set its hyperparameters).
    ///
    /// # Panics
    ///
    /// If `a >= num_outputs()`.
    pub fn output_mut(&mut self, a: usize) -> &mut ExactGp {
        &mut self.outputs[a]
    }

    /// All output models.
    pub fn outputs(&self) -> &[ExactGp] {
        &self.outputs
    }

    /// Hyperparameters of every output (data units).
    pub fn hyperparameters(&self) -> Vec<Hyperparameters> {
        self.outputs.iter().map(ExactGp::hyperparameters).collect()
    }

    /// The posterior of every output.
    pub fn posteriors(&self) -> Result<Vec<Arc<Posterior>>> {
        self.outputs.iter().map(ExactGp::posterior).collect()
    }

    /// Replaces the training data of every output (`y`: `n x D`).
    pub fn set_data(&mut self, x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Result<()> {
        validate_training(x, y, self.num_outputs())?;
        for (a, gp) in self.outputs.iter_mut().enumerate() {
            gp.set_data(x, y.subcols(a, 1)).map_err(|e| e.for_output(a))?;
        }
        Ok(())
    }

    /// Appends training points to every output (`y_new`: `k x D`). On error
    /// the model is unchanged.
    pub fn append(&mut self, x_new: MatRef<'_, f64>, y_new: MatRef<'_, f64>) -> Result<()> {
        validate_training(x_new, y_new, self.num_outputs())?;
        let mut updated = self.outputs.clone();
        for (a, gp) in updated.iter_mut().enumerate() {
            gp.append(x_new, y_new.subcols(a, 1)).map_err(|e| e.for_output(a))?;
        }
        self.outputs = updated;
        Ok(())
    }

    /// Trains every output, in parallel.
    pub fn fit(&mut self) -> Result<Vec<TrainReport>> {
        self.fit_observed(&|_| Control::Continue)
    }

    /// Trains every output in parallel, calling `observer` (from the worker
    /// threads) after every evaluation.
    pub fn fit_observed(&mut self, observer: &(dyn Fn(&TrainProgress) -> Control + Sync)) -> Result<Vec<TrainReport>> {
        let results: Vec<Result<TrainReport>> = self
            .outputs
            .par_iter_mut()
            .map(|gp| gp.fit_observed(observer))
            .collect();
        results
            .into_iter()
            .enumerate()
            .map(|(a, r)| r.map_err(|e| e.for_output(a)))
            .collect()
    }

    /// The latent predictive covariance (`m x m`, data units) of the rows of
    /// `x`, one matrix per output.
    pub fn predict_covariance(&self, x: MatRef<'_, f64>) -> Result<Vec<Mat<f64>>> {
        self.outputs
            .iter()
            .enumerate()
            .map(|(a, gp)| gp.predict_covariance(x).map_err(|e| e.for_output(a)))
            .collect()
    }

    /// One tape part per output, for the prediction nodes.
    fn tape_parts(&self, variance: VarianceKind) -> Result<Vec<TapePart<crate::KernelKind>>> {
        self.outputs
            .iter()
            .enumerate()
            .map(|(a, gp)| gp.tape_part(variance).map_err(|e| e.for_output(a)))
            .collect()
    }
}

impl Predictive for MultiOutputGp {
    type Error = GpError;

    fn input_dim(&self) -> usize {
        self.outputs[0].input_dim()
    }

    fn output_dim(&self) -> usize {
        self.outputs.len()
    }

    fn predict(&self, x: MatRef<'_, f64>, variance: VarianceKind) -> Result<Prediction> {
        validate_test(x, self.input_dim())?;
        let (m, p) = (x.nrows(), self.outputs.len());
        let mut mean = Mat::zeros(m, p);
        let mut var = Mat::zeros(m, p);
        for (a, gp) in self.outputs.iter().enumerate() {
            let (mu, v) = gp.predict_columns(x, variance).map_err(|e| e.for_output(a))?;
            for j in 0..m {
                mean[(j, a)] = mu[j];
                var[(j, a)] = v[j];
            }
        }
        Ok(Prediction { mean, variance: var })
    }

    fn predict_on_tape(&self, tape: &mut Tape, x: Var, variance: VarianceKind) -> Result<TapePrediction> {
        predict_parts_on_tape(tape, x, self.tape_parts(variance)?)
    }

    fn predict_mean_on_tape(&self, tape: &mut Tape, x: Var) -> Result<Var> {
        predict_part_means_on_tape(tape, x, self.tape_parts(VarianceKind::Latent)?)
    }
}
