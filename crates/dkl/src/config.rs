//! Configuration of a deep-kernel model, as a `[dkl]` table of a config file.
//!
//! Every struct rejects unknown fields and every field has a default, so an
//! empty table is the thesis's setting (Table 3-1 and Algorithm 5):
//!
//! ```toml
//! kernel = "se"                   # any gp kernel over Phi(x)
//! shared_network = false          # multi-output: one network per output
//!
//! [network]
//! hidden = [32, 64, 16]           # Linear -> BatchNorm -> activation each
//! activation = "relu"             # "relu" | "tanh" | "elu"
//! batch_norm = true
//! momentum = 0.1                  # running statistics
//! eps = 1e-5
//! init = "uniform"                # "uniform" | "he_normal" | "xavier_normal"
//! seed = 0
//! skip_input = false              # true: Phi(x) = [f(x), x]
//!
//! [standardize]                   # on by default (unlike gp)
//! inputs = true
//! targets = true
//!
//! [training]
//! full_batch = false              # mini-batches of `batch_size`
//! batch_size = 64
//! epochs = 1000
//! # learning_rate = 1e-3          # default: 1e-3 mini-batch, 1e-2 full batch
//! weight_decay = 0.0
//! validation_fraction = 0.0
//! seed = 0
//! # early_stopping = { patience = 20, min_delta = 0.0, restore_best = true }
//! ```
//!
//! The hyperparameter pieces (`transform`, `lower_bounds`, `initial`,
//! `fixed`, `priors`) are those of `gp`, with one difference: lengthscales
//! live in feature space (the output of `Phi`), so they have no data units;
//! variances are in data units as in `gp`.

use gp::prior::HyperPriors;
use gp::transform::PositiveTransform;
use gp::{FixedHyperparameters, InitialHyperparameters, KernelKind, LowerBounds};
use serde::{Deserialize, Serialize};

use crate::error::{DklError, Result};

/// The nonlinearity after each hidden layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `max(x, 0)` (thesis Table 3-1).
    #[default]
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// `x` for `x > 0`, `exp(x) - 1` otherwise.
    Elu,
}

/// How the weights of a linear layer are drawn (seeded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// PyTorch's `nn.Linear` default: weights and biases uniform in
    /// `[-1/sqrt(fan_in), 1/sqrt(fan_in)]` (the thesis's network).
    #[default]
    Uniform,
    /// Weights `N(0, 2 / fan_in)`, biases 0.
    HeNormal,
    /// Weights `N(0, 2 / (fan_in + fan_out))`, biases 0.
    XavierNormal,
}

/// The feature network `Phi` (maths.md section 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Widths of the hidden layers; default `[32, 64, 16]` (thesis Table 3-1).
    /// Each is `Linear -> BatchNorm -> activation`; empty gives one linear map.
    pub hidden: Vec<usize>,
    /// Width of the output (the kernel's input dimension); default `None`,
    /// the input dimension `E = D + F`.
    pub output_dim: Option<usize>,
    /// Nonlinearity; default ReLU.
    pub activation: Activation,
    /// Batch normalisation after each hidden linear layer; default on.
    pub batch_norm: bool,
    /// Momentum of the running statistics, in `(0, 1]`; default 0.1
    /// (`running = (1 - momentum) running + momentum batch`).
    pub momentum: f64,
    /// Added to the variance before the square root, `> 0`; default 1e-5.
    pub eps: f64,
    /// Weight initialisation; default PyTorch's uniform.
    pub init: Init,
    /// Seed of the initialisation; default 0 (each output of a multi-output
    /// model derives its own stream from it).
    pub seed: u64,
    /// Append the (standardised) input to the network's output, `Phi(x) =
    /// [f(x), x]`, so the kernel over `Phi` is the product of a kernel on
    /// the learned features and an ARD kernel on the inputs; default false
    /// (the thesis's network). Why: a learned map can place inputs far from
    /// every training point next to training points in feature space, and
    /// the GP is then confident where it has no data; with the input
    /// appended, correlations still decay with distance in the input space
    /// (the plain SE-GP is the special case of features the kernel ignores).
    pub skip_input: bool,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32, 64, 16],
            output_dim: None,
            activation: Activation::Relu,
            batch_norm: true,
            momentum: 0.1,
            eps: 1e-5,
            init: Init::Uniform,
            seed: 0,
            skip_input: false,
        }
    }
}

impl NetworkConfig {
    /// Checks every setting, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        if let Some(k) = self.hidden.iter().position(|&w| w == 0) {
            return Err(invalid("network.hidden", format!("layer {k} has width 0")));
        }
        if self.output_dim == Some(0) {
            return Err(invalid("network.output_dim", "must be at least 1".into()));
        }
        if !(self.momentum > 0.0 && self.momentum <= 1.0) {
            return Err(invalid(
                "network.momentum",
                format!("must be in (0, 1], got {}", self.momentum),
            ));
        }
        if !(self.eps > 0.0 && self.eps.is_finite()) {
            return Err(invalid(
                "network.eps",
                format!("must be positive and finite, got {}", self.eps),
            ));
        }
        Ok(())
    }
}

/// Stop training when the monitored loss (validation loss if there is a
/// validation split, else the training loss) has not improved for
/// `patience` epochs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EarlyStopping {
    /// Epochs without improvement before stopping, `>= 1`; default 20.
    pub patience: usize,
    /// An improvement must lower the loss by more than this; default 0.
    pub min_delta: f64,
    /// Go back to the parameters of the best epoch when stopping (or at the
    /// end); default true.
    pub restore_best: bool,
}

impl Default for EarlyStopping {
    fn default() -> Self {
        Self {
            patience: 20,
            min_delta: 0.0,
            restore_best: true,
        }
    }
}

/// Training by thesis Algorithm 5: Adam on mini-batches of the negative log
/// marginal likelihood, network weights and kernel hyperparameters jointly.
///
/// The objective of a step is the batch's negative log marginal likelihood
/// (minus the log prior, with priors) divided by the batch size, the
/// convention of GPyTorch's `ExactMarginalLogLikelihood`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// One step per epoch on all training points; default false.
    pub full_batch: bool,
    /// Mini-batch size, `>= 2` with batch norm; default 64 (thesis). A
    /// trailing batch of one sample is merged into the previous batch.
    pub batch_size: usize,
    /// Passes over the training data; default 1000 (the thesis gives no
    /// number; measured on one random 80-step mountain-car trial, where the
    /// velocity model is still improving at 500 epochs of two batches).
    pub epochs: usize,
    /// Adam step size; default `None`: 1e-3 with mini-batches, 1e-2 with
    /// `full_batch` (thesis section 4-5).
    pub learning_rate: Option<f64>,
    /// Adam first-moment decay; default 0.9.
    pub beta1: f64,
    /// Adam second-moment decay; default 0.999.
    pub beta2: f64,
    /// Adam epsilon; default 1e-8.
    pub epsilon: f64,
    /// L2 penalty on the network parameters only (PyTorch's Adam
    /// `weight_decay` on the feature extractor's parameter group: adds
    /// `weight_decay * w` to the gradient); default 0.
    pub weight_decay: f64,
    /// Rescale the whole gradient to at most this norm; default none.
    pub clip_grad_norm: Option<f64>,
    /// Fraction of the data held out (seeded) to record a validation loss
    /// every epoch, in `[0, 1)`; default 0 (no split).
    pub validation_fraction: f64,
    /// Early stopping; default none (all epochs run).
    pub early_stopping: Option<EarlyStopping>,
    /// Seed of the validation split and of the shuffling; default 0.
    pub seed: u64,
    /// Let the backward pass of the marginal likelihood split `Ky^-1` over
    /// two threads of the rayon pool (from `n = 512`; `gp`'s
    /// `MarginalLikelihood::with_two_threads`); default false, because a
    /// [`crate::MultiDkl`] already trains its networks in parallel. For one
    /// large full-batch model on an otherwise idle machine.
    pub two_threads: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            full_batch: false,
            batch_size: 64,
            epochs: 1000,
            learning_rate: None,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-8,
            weight_decay: 0.0,
            clip_grad_norm: None,
            validation_fraction: 0.0,
            early_stopping: None,
            seed: 0,
            two_threads: false,
        }
    }
}

impl TrainConfig {
    /// The learning rate in force: the configured one, or the thesis's
    /// default for the batch mode.
    pub fn effective_learning_rate(&self) -> f64 {
        self.learning_rate.unwrap_or(if self.full_batch { 1e-2 } else { 1e-3 })
    }

    /// Checks every setting, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        if !self.full_batch && self.batch_size == 0 {
            return Err(invalid("training.batch_size", "must be at least 1".into()));
        }
        let lr = self.effective_learning_rate();
        if !(lr > 0.0 && lr.is_finite()) {
            return Err(invalid(
                "training.learning_rate",
                format!("must be positive and finite, got {lr}"),
            ));
        }
        if !(0.0..1.0).contains(&self.beta1) {
            return Err(invalid(
                "training.beta1",
                format!("must be in [0, 1), got {}", self.beta1),
            ));
        }
        if !(0.0..1.0).contains(&self.beta2) {
            return Err(invalid(
                "training.beta2",
                format!("must be in [0, 1), got {}", self.beta2),
            ));
        }
        if !(self.epsilon > 0.0 && self.epsilon.is_finite()) {
            return Err(invalid(
                "training.epsilon",
                format!("must be positive, got {}", self.epsilon),
            ));
        }
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return Err(invalid(
                "training.weight_decay",
                format!("must be non-negative and finite, got {}", self.weight_decay),
            ));
        }
        if let Some(c) = self.clip_grad_norm.filter(|c| !(*c > 0.0)) {
            return Err(invalid("training.clip_grad_norm", format!("must be positive, got {c}")));
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return Err(invalid(
                "training.validation_fraction",
                format!("must be in [0, 1), got {}", self.validation_fraction),
            ));
        }
        if let Some(es) = &self.early_stopping {
            if es.patience == 0 {
                return Err(invalid("training.early_stopping.patience", "must be at least 1".into()));
            }
            if !(es.min_delta >= 0.0 && es.min_delta.is_finite()) {
                return Err(invalid(
                    "training.early_stopping.min_delta",
                    format!("must be non-negative and finite, got {}", es.min_delta),
                ));
            }
        }
        Ok(())
    }
}

/// Whether inputs and targets are centred and scaled before the network
/// (per input column, per output). Default: both on, because state
/// differences are often far smaller than the noise lower bound of 1e-6
/// (mountain-car velocity differences have variance about 1e-6).
/// Predictions and variances are in data units either way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Standardize {
    /// Centre and scale every input column; default true.
    pub inputs: bool,
    /// Centre and scale the targets; default true.
    pub targets: bool,
}

impl Default for Standardize {
    fn default() -> Self {
        Self {
            inputs: true,
            targets: true,
        }
    }
}

impl From<Standardize> for gp::StandardizeConfig {
    fn from(s: Standardize) -> Self {
        gp::StandardizeConfig {
            inputs: s.inputs,
            targets: s.targets,
        }
    }
}

/// Everything that defines a deep-kernel model apart from its data.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DklConfig {
    /// The feature network; default thesis Table 3-1.
    pub network: NetworkConfig,
    /// The kernel over the features; default SE with ARD lengthscales.
    pub kernel: KernelKind,
    /// Positive transform of the hyperparameters; default softplus.
    pub transform: PositiveTransform,
    /// Lower bounds of the hyperparameters (model units); default 1e-6 each.
    pub lower_bounds: LowerBounds,
    /// Initial hyperparameters; lengthscales in feature units, variances in
    /// data units; default: lengthscales the standard deviations of the
    /// initial features, signal variance the target variance, noise 1% of it.
    pub initial: InitialHyperparameters,
    /// Hyperparameters training leaves alone; default none.
    pub fixed: FixedHyperparameters,
    /// Hyper-priors (MAP) when present; default none.
    pub priors: Option<HyperPriors>,
    /// Standardisation of inputs and targets; default both on.
    pub standardize: Standardize,
    /// Training; default thesis Algorithm 5 (batch 64, learning rate 1e-3).
    pub training: TrainConfig,
    /// Multi-output models: one network shared by every output (each output
    /// keeps its own kernel hyperparameters) instead of one network per
    /// output (the thesis's setting); default false.
    pub shared_network: bool,
}

impl DklConfig {
    /// Checks every setting, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        self.network.validate()?;
        self.training.validate()?;
        self.lower_bounds.validate()?;
        if let Some(p) = &self.priors {
            p.validate()?;
        }
        let init = &self.initial;
        if let Some(ls) = &init.lengthscales
            && let Some(k) = ls.iter().position(|l| !(*l > 0.0 && l.is_finite()))
        {
            return Err(invalid(
                "initial.lengthscales",
                format!("entry {k} is {}: must be positive and finite", ls[k]),
            ));
        }
        for (field, v) in [
            ("initial.signal_variance", init.signal_variance),
            ("initial.noise_variance", init.noise_variance),
        ] {
            if let Some(v) = v.filter(|v| !(*v > 0.0 && v.is_finite())) {
                return Err(invalid(field, format!("must be positive and finite, got {v}")));
            }
        }
        Ok(())
    }
}

fn invalid(field: &'static str, reason: String) -> DklError {
    DklError::InvalidConfig { field, reason }
}
