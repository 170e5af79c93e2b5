//! Positive hyperparameters through a transform with a lower bound.
//!
//! The optimiser works on unconstrained values `u`; a hyperparameter is
//! `theta = lower + f(u)` with `f` the softplus `log(1 + exp(u))` (the
//! default, as GPyTorch) or `exp(u)`. Softplus grows linearly for large `u`,
//! so a long L-BFGS step cannot overflow a variance; the lower bound keeps
//! the noise (and with it the kernel matrix) away from singular.

use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};

/// The map from an unconstrained value to a positive hyperparameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PositiveTransform {
    /// `theta = lower + log(1 + exp(u))`.
    #[default]
    Softplus,
    /// `theta = lower + exp(u)`.
    Exp,
}

/// `log(1 + exp(u))` without overflow.
#[inline]
fn softplus(u: f64) -> f64 {
    u.max(0.0) + (-u.abs()).exp().ln_1p()
}

/// `1 / (1 + exp(-u))` without overflow.
#[inline]
fn sigmoid(u: f64) -> f64 {
    if u >= 0.0 {
        1.0 / (1.0 + (-u).exp())
    } else {
        let e = u.exp();
        e / (1.0 + e)
    }
}

impl PositiveTransform {
    /// `theta = lower + f(u)`.
    pub fn forward(self, u: f64, lower: f64) -> f64 {
        lower
            + match self {
                PositiveTransform::Softplus => softplus(u),
                PositiveTransform::Exp => u.exp(),
            }
    }

    /// `d theta / d u = f'(u)`.
    pub fn derivative(self, u: f64) -> f64 {
        match self {
            PositiveTransform::Softplus => sigmoid(u),
            PositiveTransform::Exp => u.exp(),
        }
    }

    /// The `u` with `forward(u, lower) = theta`; an error naming `name` unless
    /// `theta > lower`.
    pub fn inverse(self, theta: f64, lower: f64, name: &str) -> Result<f64> {
        let v = theta - lower;
        if !(v > 0.0 && theta.is_finite()) {
            return Err(GpError::InvalidHyperparameter {
                name: name.to_string(),
                value: theta,
                reason: format!("must be finite and above its lower bound {lower:e}"),
            });
        }
        Ok(match self {
            // log(exp(v) - 1) = v + log(1 - exp(-v)), stable at both ends.
            PositiveTransform::Softplus => v + (-(-v).exp_m1()).ln(),
            PositiveTransform::Exp => v.ln(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_derivative() {
        for t in [PositiveTransform::Softplus, PositiveTransform::Exp] {
            for &theta in &[1e-5, 0.01, 0.7, 3.0, 250.0] {
                let u = t.inverse(theta, 1e-6, "x").unwrap();
                let back = t.forward(u, 1e-6);
                assert!((back - theta).abs() <= 1e-12 * theta, "{t:?} {theta} {back}");
                let h = 1e-6;
                let fd = (t.forward(u + h, 0.0) - t.forward(u - h, 0.0)) / (2.0 * h);
                assert!((fd - t.derivative(u)).abs() < 1e-6 * fd.abs().max(1.0));
            }
            assert!(t.inverse(1e-7, 1e-6, "noise").is_err());
            assert!(t.inverse(f64::NAN, 1e-6, "noise").is_err());
        }
    }
}
