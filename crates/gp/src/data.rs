//! Training data: validation and optional standardisation.
//!
//! With standardisation on, the model sees `x_s = (x - mean_x) / scale_x`
//! per input column and `y_s = (y - mean_y) / scale_y`; predictions are
//! mapped back (`mean = mean_y + scale_y m_s`, `var = scale_y^2 v_s`) and
//! hyperparameters reported in data units (`l = scale_x l_s`,
//! `sf2 = scale_y^2 sf2_s`, `sn2 = scale_y^2 sn2_s`). A standardised SE GP
//! is therefore exactly an SE GP in data units with constant prior mean
//! `mean_y`. Scales are sample standard deviations; a constant column gets
//! scale 1.

use faer::{Mat, MatRef};
use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};
use crate::hyper::Hyperparameters;
use crate::util::check_finite;

/// Whether to standardise inputs and targets. Default: neither (the PILCO
/// convention; predictions and hyperparameters are in data units either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StandardizeConfig {
    /// Centre and scale every input column.
    pub inputs: bool,
    /// Centre and scale the targets (per output dimension).
    pub targets: bool,
}

/// The affine maps between data units and model units of one GP (saved with
/// the model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Standardization {
    /// Mean of each input column (0 when inputs are not standardised).
    pub input_mean: Vec<f64>,
    /// Scale of each input column (1 when not standardised).
    pub input_scale: Vec<f64>,
    /// Mean of the targets (0 when not standardised).
    pub target_mean: f64,
    /// Scale of the targets (1 when not standardised).
    pub target_scale: f64,
}

fn mean_and_scale(values: impl Iterator<Item = f64> + Clone, n: usize) -> (f64, f64) {
    let mean = values.clone().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 1.0);
    }
    let var = values.map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
    let sd = var.sqrt();
    if sd > 1e-12 * mean.abs().max(1.0) {
        (mean, sd)
    } else {
        (mean, 1.0)
    }
}

impl Standardization {
    /// The identity map for `input_dim` inputs.
    pub fn identity(input_dim: usize) -> Self {
        Self {
            input_mean: vec![0.0; input_dim],
            input_scale: vec![1.0; input_dim],
            target_mean: 0.0,
            target_scale: 1.0,
        }
    }

    /// The map fitted to training inputs `x` (`n x d`) and targets `y`
    /// (`n x 1`), for the parts `config` switches on.
    pub fn fit(x: MatRef<'_, f64>, y: MatRef<'_, f64>, config: StandardizeConfig) -> Self {
        let (n, d) = (x.nrows(), x.ncols());
        let mut s = Self::identity(d);
        if config.inputs {
            for k in 0..d {
                let (m, sc) = mean_and_scale((0..n).map(|i| x[(i, k)]), n);
                s.input_mean[k] = m;
                s.input_scale[k] = sc;
            }
        }
        if config.targets {
            let (m, sc) = mean_and_scale((0..n).map(|i| y[(i, 0)]), n);
            s.target_mean = m;
            s.target_scale = sc;
        }
        s
    }

    /// Whether the input map is the identity.
    pub fn inputs_identity(&self) -> bool {
        self.input_mean.iter().all(|&m| m == 0.0) && self.input_scale.iter().all(|&s| s == 1.0)
    }

    /// Whether the target map is the identity.
    pub fn targets_identity(&self) -> bool {
        self.target_mean == 0.0 && self.target_scale == 1.0
    }

    /// Checks the lengths against `input_dim` and that scales are positive
    /// and everything finite.
    pub fn validate(&self, input_dim: usize) -> Result<()> {
        let bad = |reason: String| Err(GpError::InvalidFile { reason });
        if self.input_mean.len() != input_dim || self.input_scale.len() != input_dim {
            return bad(format!(
                "standardization has {} input means and {} input scales for {input_dim} inputs",
                self.input_mean.len(),
                self.input_scale.len()
            ));
        }
        for (k, (&m, &s)) in self.input_mean.iter().zip(&self.input_scale).enumerate() {
            if !(m.is_finite() && s > 0.0 && s.is_finite()) {
                return bad(format!(
                    "standardization of input {k}: mean {m}, scale {s} (scales must be positive)"
                ));
            }
        }
        if !(self.target_mean.is_finite() && self.target_scale > 0.0 && self.target_scale.is_finite()) {
            return bad(format!(
                "target standardization: mean {}, scale {} (the scale must be positive)",
                self.target_mean, self.target_scale
            ));
        }
        Ok(())
    }

    /// `x` in model units (`n x d`).
    pub fn inputs_to_model(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        Mat::from_fn(x.nrows(), x.ncols(), |i, k| {
            (x[(i, k)] - self.input_mean[k]) / self.input_scale[k]
        })
    }

    /// `y` (`n x 1`) in model units.
    pub fn targets_to_model(&self, y: MatRef<'_, f64>) -> Mat<f64> {
        Mat::from_fn(y.nrows(), 1, |i, _| (y[(i, 0)] - self.target_mean) / self.target_scale)
    }

    /// Hyperparameters in model units to data units.
    pub fn hyperparameters_to_data(&self, h: &Hyperparameters) -> Hyperparameters {
        let s2 = self.target_scale * self.target_scale;
        Hyperparameters {
            lengthscales: h
                .lengthscales
                .iter()
                .zip(&self.input_scale)
                .map(|(l, s)| l * s)
                .collect(),
            signal_variance: h.signal_variance * s2,
            noise_variance: h.noise_variance * s2,
        }
    }

    /// Hyperparameters in data units to model units.
    pub fn hyperparameters_to_model(&self, h: &Hyperparameters) -> Hyperparameters {
        let s2 = self.target_scale * self.target_scale;
        Hyperparameters {
            lengthscales: h
                .lengthscales
                .iter()
                .zip(&self.input_scale)
                .map(|(l, s)| l / s)
                .collect(),
            signal_variance: h.signal_variance / s2,
            noise_variance: h.noise_variance / s2,
        }
    }
}

/// Checks training data: at least one row and one input column, `y` with
/// the rows of `x` and `outputs` columns, every entry finite.
pub(crate) fn validate_training(x: MatRef<'_, f64>, y: MatRef<'_, f64>, outputs: usize) -> Result<()> {
    if x.nrows() == 0 {
        return Err(GpError::NoData {
            what: "training inputs",
        });
    }
    if x.ncols() == 0 {
        return Err(GpError::NoInputDimensions {
            what: "training inputs",
        });
    }
    if y.nrows() != x.nrows() {
        return Err(GpError::DimensionMismatch {
            what: "rows of the training targets (one per input row)",
            expected: x.nrows(),
            got: y.nrows(),
        });
    }
    if y.ncols() != outputs {
        return Err(GpError::DimensionMismatch {
            what: "columns of the training targets (one per output dimension)",
            expected: outputs,
            got: y.ncols(),
        });
    }
    check_finite("training inputs", x)?;
    check_finite("training targets", y)
}

/// Checks test inputs: at least one row, `input_dim` columns, finite.
pub(crate) fn validate_test(x: MatRef<'_, f64>, input_dim: usize) -> Result<()> {
    if x.nrows() == 0 {
        return Err(GpError::EmptyTestSet);
    }
    if x.ncols() != input_dim {
        return Err(GpError::DimensionMismatch {
            what: "columns of the test inputs (the input dimension)",
            expected: input_dim,
            got: x.ncols(),
        });
    }
    check_finite("test inputs", x)
}

/// Data-based initial hyperparameters in model units (see
/// [`crate::InitialHyperparameters`]).
pub(crate) fn auto_hyperparameters(x: MatRef<'_, f64>, y: MatRef<'_, f64>) -> Hyperparameters {
    let (n, d) = (x.nrows(), x.ncols());
    let lengthscales = (0..d).map(|k| mean_and_scale((0..n).map(|i| x[(i, k)]), n).1).collect();
    let sd = mean_and_scale((0..n).map(|i| y[(i, 0)]), n).1;
    let sf2 = sd * sd;
    Hyperparameters::new(lengthscales, sf2, 0.01 * sf2)
}
