//! The configuration of a GP model, as a `[gp]` table of a config file.
//!
//! ```toml
//! kernel = "se"                 # "se" | "matern32" | "matern52"
//! transform = "softplus"        # "softplus" | "exp"
//!
//! [lower_bounds]                # model units
//! noise_variance = 1e-6
//!
//! [initial]                     # data units; omitted values come from the data
//! noise_variance = 0.05
//!
//! [fixed]
//! noise_variance = true         # e.g. the PILCO mountain-car setting
//!
//! [priors]                      # present = MAP with the maths.md's Gamma priors
//! noise_variance = { kind = "gamma", shape = 1.2, rate = 20.0 }
//!
//! [standardize]
//! inputs = false
//! targets = false
//!
//! [training]
//! restarts = 2
//! seed = 7
//! optimizer = { kind = "lbfgs", max_iters = 200 }
//! ```

use serde::{Deserialize, Serialize};

use crate::data::StandardizeConfig;
use crate::error::{GpError, Result};
use crate::hyper::{FixedHyperparameters, InitialHyperparameters, LowerBounds};
use crate::kernel::KernelKind;
use crate::prior::HyperPriors;
use crate::train::TrainingConfig;
use crate::transform::PositiveTransform;

/// Everything that defines a GP model apart from its data.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpConfig {
    /// The kernel; default SE with ARD lengthscales.
    pub kernel: KernelKind,
    /// The positive transform of the hyperparameters; default softplus.
    pub transform: PositiveTransform,
    /// Lower bounds of the hyperparameters; default `1e-6` each.
    pub lower_bounds: LowerBounds,
    /// Initial hyperparameters; default: chosen from the data.
    pub initial: InitialHyperparameters,
    /// Hyperparameters training leaves alone; default none.
    pub fixed: FixedHyperparameters,
    /// Hyper-priors (MAP) when present; default none (maximum likelihood).
    pub priors: Option<HyperPriors>,
    /// Standardisation of inputs and targets; default off.
    pub standardize: StandardizeConfig,
    /// The optimiser and its restarts; default L-BFGS, no restarts.
    pub training: TrainingConfig,
}

impl GpConfig {
    /// The default configuration with another kernel.
    pub fn with_kernel(kernel: KernelKind) -> Self {
        Self {
            kernel,
            ..Self::default()
        }
    }

    /// Checks every setting, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        self.lower_bounds.validate()?;
        if let Some(p) = &self.priors {
            p.validate()?;
        }
        self.training.validate()?;
        let init = &self.initial;
        if init.lengthscales.as_ref().is_some_and(Vec::is_empty) {
            return Err(GpError::InvalidConfig {
                field: "initial.lengthscales",
                reason: "must hold one value per input dimension, got none".into(),
            });
        }
        for (field, v) in [
            ("initial.signal_variance", init.signal_variance),
            ("initial.noise_variance", init.noise_variance),
        ] {
            if let Some(v) = v.filter(|v| !(*v > 0.0 && v.is_finite())) {
                return Err(GpError::InvalidConfig {
                    field,
                    reason: format!("must be positive and finite, got {v}"),
                });
            }
        }
        Ok(())
    }
}
