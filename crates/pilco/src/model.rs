//! The dynamics model of a run, chosen by config: a Gaussian belief over the
//! state difference `Delta = x_{t+1} - x_t` given `[z(x), u]`.

use ad_core::optim::Control;
use ad_core::{Mat, Tape, Var};
use gp::{Predictive, VarianceKind};
use serde::{Deserialize, Serialize};

use crate::config::ModelConfig;
use crate::error::Result;

/// A trained dynamics model.
#[derive(Debug, Clone)]
pub enum DynamicsModel {
    /// One SE-ARD GP per state dimension.
    SeGp(gp::MultiOutputGp),
    /// One deep-kernel GP per state dimension.
    Dkl(dkl::MultiDkl),
}

/// One step of model training, as a progress display sees it (called
/// from the training threads, one output per thread).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelProgress {
    /// The output (state dimension) being trained.
    pub output: usize,
    /// The optimiser evaluation (SE-GP) or epoch (DKL), from its start.
    pub step: usize,
    /// The objective there (negative log marginal likelihood, or the
    /// epoch's mean training loss).
    pub objective: f64,
}

/// An observer of model training; it must be callable from several threads.
pub type ModelObserver<'a> = &'a (dyn Fn(&ModelProgress) + Sync);

/// A summary of one model training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelReport {
    /// Final objective per output (negative log marginal likelihood or MAP).
    pub objectives: Vec<f64>,
    /// Optimiser iterations per output.
    pub iterations: Vec<usize>,
}

impl DynamicsModel {
    /// Trains a model of the configured kind on inputs `x` (`n x (Z + F)`)
    /// and targets `y` (`n x D`); `seed` seeds the restarts.
    pub fn train(config: &ModelConfig, x: &Mat<f64>, y: &Mat<f64>, seed: u64) -> Result<(Self, ModelReport)> {
        Self::train_observed(config, x, y, seed, &|_| {})
    }

    /// [`train`](Self::train), showing every training step to `observer`.
    pub fn train_observed(
        config: &ModelConfig,
        x: &Mat<f64>,
        y: &Mat<f64>,
        seed: u64,
        observer: ModelObserver<'_>,
    ) -> Result<(Self, ModelReport)> {
        match config {
            ModelConfig::SeGp(c) => {
                let (x, y) = most_recent(x, y, c.max_points);
                let mut gpc = c.gp.clone();
                gpc.training.seed = gpc.training.seed.wrapping_add(seed);
                let mut model = gp::MultiOutputGp::new(gpc, x.as_ref(), y.as_ref())?;
                let reports = model.fit_observed(&|p: &gp::TrainProgress| {
                    observer(&ModelProgress {
                        output: p.output,
                        step: p.evaluation,
                        objective: p.objective,
                    });
                    Control::Continue
                })?;
                let report = ModelReport {
                    objectives: reports.iter().map(|r| r.objective).collect(),
                    iterations: reports.iter().map(|r| r.iterations).collect(),
                };
                Ok((DynamicsModel::SeGp(model), report))
            }
            ModelConfig::Dkl(c) => {
                let (x, y) = most_recent(x, y, c.max_points);
                let mut dc = c.dkl.clone();
                dc.network.seed = dc.network.seed.wrapping_add(seed);
                dc.training.seed = dc.training.seed.wrapping_add(seed);
                let mut model = dkl::MultiDkl::new(dc, x.as_ref(), y.as_ref())?;
                let reports = model.fit_observed(&|r: &dkl::EpochRecord| {
                    observer(&ModelProgress {
                        output: r.output,
                        step: r.epoch,
                        objective: r.train_loss,
                    });
                    Control::Continue
                })?;
                let report = ModelReport {
                    objectives: reports
                        .iter()
                        .map(|r| r.epochs.last().map_or(f64::NAN, |e| e.train_loss))
                        .collect(),
                    iterations: reports.iter().map(|r| r.steps).collect(),
                };
                Ok((DynamicsModel::Dkl(model), report))
            }
        }
    }

    /// Predictive means and latent variances of `Delta` at the rows of `x`.
    pub fn predict(&self, x: &Mat<f64>) -> Result<(Mat<f64>, Mat<f64>)> {
        self.predict_with(x, VarianceKind::Latent)
    }

    /// Predictive means and variances of the kind asked (latent, or of a
    /// noisy observation: what a predictive density of observed
    /// transitions needs) at the rows of `x`.
    pub fn predict_with(&self, x: &Mat<f64>, kind: VarianceKind) -> Result<(Mat<f64>, Mat<f64>)> {
        match self {
            DynamicsModel::SeGp(m) => {
                let p = m.predict(x.as_ref(), kind)?;
                Ok((p.mean, p.variance))
            }
            DynamicsModel::Dkl(m) => {
                let p = m.predict(x.as_ref(), kind)?;
                Ok((p.mean, p.variance))
            }
        }
    }

    /// The same on the tape, for propagation (gradients reach `x` only);
    /// without `want_variance` the mean alone, which skips the variance's
    /// `O(n^2)` solves (propagation without model variance, thesis
    /// Algorithm 3).
    pub fn predict_on_tape(&self, tape: &mut Tape, x: Var, want_variance: bool) -> ut::Result<ut::Prediction> {
        if !want_variance {
            let mean = match self {
                DynamicsModel::SeGp(m) => m
                    .predict_mean_on_tape(tape, x)
                    .map_err(|e| ut::UtError::external("SE-GP model", e))?,
                DynamicsModel::Dkl(m) => m
                    .predict_mean_on_tape(tape, x)
                    .map_err(|e| ut::UtError::external("DKL model", e))?,
            };
            return Ok(ut::Prediction { mean, variance: None });
        }
        self.predict_variance_on_tape(tape, x, VarianceKind::Latent)
    }

    /// Means and variances of `Delta` on the tape, the variance of the
    /// `kind` asked for (the latent one, or with the likelihood noise, the
    /// process noise a state filter needs).
    pub fn predict_variance_on_tape(&self, tape: &mut Tape, x: Var, kind: VarianceKind) -> ut::Result<ut::Prediction> {
        match self {
            DynamicsModel::SeGp(m) => {
                let p = m
                    .predict_on_tape(tape, x, kind)
                    .map_err(|e| ut::UtError::external("SE-GP model", e))?;
                Ok(ut::Prediction {
                    mean: p.mean,
                    variance: Some(p.variance),
                })
            }
            DynamicsModel::Dkl(m) => {
                let p = m
                    .predict_on_tape(tape, x, kind)
                    .map_err(|e| ut::UtError::external("DKL model", e))?;
                Ok(ut::Prediction {
                    mean: p.mean,
                    variance: Some(p.variance),
                })
            }
        }
    }

    /// A model saved by [`to_json`](Self::to_json), of the kind `config` names.
    pub fn from_json(config: &ModelConfig, json: &str) -> Result<Self> {
        Ok(match config {
            ModelConfig::SeGp(_) => DynamicsModel::SeGp(gp::MultiOutputGp::from_json(json)?),
            ModelConfig::Dkl(_) => DynamicsModel::Dkl(dkl::MultiDkl::from_json(json)?),
        })
    }

    /// The model as JSON, for the run directory.
    pub fn to_json(&self) -> Result<String> {
        match self {
            DynamicsModel::SeGp(m) => Ok(m.to_json()?),
            DynamicsModel::Dkl(m) => Ok(m.to_json()?),
        }
    }
}

/// The last `max` rows of `x` and `y` (all of them when `max` is `None`).
fn most_recent(x: &Mat<f64>, y: &Mat<f64>, max: Option<usize>) -> (Mat<f64>, Mat<f64>) {
    let n = x.nrows();
    let keep = max.map_or(n, |m| m.min(n));
    let start = n - keep;
    (
        x.as_ref().subrows(start, keep).to_owned(),
        y.as_ref().subrows(start, keep).to_owned(),
    )
}
