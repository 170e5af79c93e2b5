//! Hyperparameters: their natural values, lower bounds, which are fixed,
//! initial values, and the packing of the free ones into the unconstrained
//! vector an optimiser sees.

use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};
use crate::prior::HyperPriors;
use crate::transform::PositiveTransform;

/// The hyperparameters of one GP in natural (positive) units: ARD
/// lengthscales `l` (one per input dimension), signal variance `sf2`, noise
/// variance `sn2` (maths.md section 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hyperparameters {
    /// `l`, one per input dimension.
    pub lengthscales: Vec<f64>,
    /// `sf2`.
    pub signal_variance: f64,
    /// `sn2`.
    pub noise_variance: f64,
}

impl Hyperparameters {
    /// Gathers the three parts.
    pub fn new(lengthscales: Vec<f64>, signal_variance: f64, noise_variance: f64) -> Self {
        Self {
            lengthscales,
            signal_variance,
            noise_variance,
        }
    }

    /// Checks the number of lengthscales against the input dimension and that
    /// every value is positive and finite.
    pub fn validate(&self, input_dim: usize) -> Result<()> {
        if self.lengthscales.len() != input_dim {
            return Err(GpError::DimensionMismatch {
                what: "number of lengthscales for the input dimension",
                expected: input_dim,
                got: self.lengthscales.len(),
            });
        }
        for (k, &l) in self.lengthscales.iter().enumerate() {
            positive(&format!("lengthscales[{k}]"), l)?;
        }
        positive("signal_variance", self.signal_variance)?;
        positive("noise_variance", self.noise_variance)
    }

    /// Checks that every value lies above its lower bound.
    pub fn validate_bounds(&self, bounds: &LowerBounds) -> Result<()> {
        for (k, &l) in self.lengthscales.iter().enumerate() {
            above(&format!("lengthscales[{k}]"), l, bounds.lengthscale)?;
        }
        above("signal_variance", self.signal_variance, bounds.signal_variance)?;
        above("noise_variance", self.noise_variance, bounds.noise_variance)
    }

    /// `log p(theta)` under `priors` and its gradient with respect to each
    /// natural hyperparameter (same layout as `self`).
    pub fn log_prior(&self, priors: &HyperPriors) -> (f64, Hyperparameters) {
        let mut value = 0.0;
        let mut grad = self.clone();
        for (g, &l) in grad.lengthscales.iter_mut().zip(&self.lengthscales) {
            value += priors.lengthscale.log_density(l);
            *g = priors.lengthscale.log_density_derivative(l);
        }
        value += priors.signal_variance.log_density(self.signal_variance);
        grad.signal_variance = priors.signal_variance.log_density_derivative(self.signal_variance);
        value += priors.noise_variance.log_density(self.noise_variance);
        grad.noise_variance = priors.noise_variance.log_density_derivative(self.noise_variance);
        (value, grad)
    }
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(GpError::InvalidHyperparameter {
            name: name.to_string(),
            value: v,
            reason: "must be positive and finite".into(),
        })
    }
}

fn above(name: &str, v: f64, lower: f64) -> Result<()> {
    if v > lower {
        Ok(())
    } else {
        Err(GpError::InvalidHyperparameter {
            name: name.to_string(),
            value: v,
            reason: format!("must be above its lower bound {lower:e}"),
        })
    }
}

/// Lower bounds of the hyperparameters (model units): the transform maps
/// onto `(bound, inf)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LowerBounds {
    /// Every lengthscale; default `1e-6`.
    pub lengthscale: f64,
    /// Signal variance; default `1e-6`.
    pub signal_variance: f64,
    /// Noise variance; default `1e-6` (maths.md section 2).
    pub noise_variance: f64,
}

impl Default for LowerBounds {
    fn default() -> Self {
        Self {
            lengthscale: 1e-6,
            signal_variance: 1e-6,
            noise_variance: 1e-6,
        }
    }
}

impl LowerBounds {
    /// Checks that every bound is non-negative and finite.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("lower_bounds.lengthscale", self.lengthscale),
            ("lower_bounds.signal_variance", self.signal_variance),
            ("lower_bounds.noise_variance", self.noise_variance),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(GpError::InvalidConfig {
                    field,
                    reason: format!("must be non-negative and finite, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// Which hyperparameters training leaves alone (e.g. a noise fixed at a
/// known value, as the PILCO mountain-car example fixes it). Default: none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FixedHyperparameters {
    /// Keep every lengthscale.
    pub lengthscales: bool,
    /// Keep the signal variance.
    pub signal_variance: bool,
    /// Keep the noise variance.
    pub noise_variance: bool,
}

/// Initial hyperparameters in data units; each one left out is chosen from
/// the training data: lengthscale `k` = standard deviation of input column
/// `k`, signal variance = variance of the targets, noise variance = 1% of
/// it (constant columns and targets give 1 instead of 0).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialHyperparameters {
    /// One per input dimension.
    pub lengthscales: Option<Vec<f64>>,
    /// Signal variance.
    pub signal_variance: Option<f64>,
    /// Noise variance.
    pub noise_variance: Option<f64>,
}

/// How the free hyperparameters map to the optimiser's vector
/// `u = [u_l (d, if free), u_sf2 (if free), u_sn2 (if free)]`.
#[derive(Debug, Clone)]
pub(crate) struct HyperLayout {
    pub(crate) dim: usize,
    pub(crate) fixed: FixedHyperparameters,
    pub(crate) transform: PositiveTransform,
    pub(crate) bounds: LowerBounds,
}

impl HyperLayout {
    /// Length of the unconstrained vector.
    pub(crate) fn len(&self) -> usize {
        let mut n = 0;
        if !self.fixed.lengthscales {
            n += self.dim;
        }
        if !self.fixed.signal_variance {
            n += 1;
        }
        if !self.fixed.noise_variance {
            n += 1;
        }
        n
    }

    /// The unconstrained vector of the free hyperparameters of `h`.
    pub(crate) fn pack(&self, h: &Hyperparameters) -> Result<Vec<f64>> {
        let t = self.transform;
        let mut u = Vec::with_capacity(self.len());
        if !self.fixed.lengthscales {
            for (k, &l) in h.lengthscales.iter().enumerate() {
                u.push(t.inverse(l, self.bounds.lengthscale, &format!("lengthscales[{k}]"))?);
            }
        }
        if !self.fixed.signal_variance {
            u.push(t.inverse(h.signal_variance, self.bounds.signal_variance, "signal_variance")?);
        }
        if !self.fixed.noise_variance {
            u.push(t.inverse(h.noise_variance, self.bounds.noise_variance, "noise_variance")?);
        }
        Ok(u)
    }

    /// Writes the natural values of `u` into the free slots of `h` (the fixed
    /// slots keep their values).
    pub(crate) fn unpack_into(&self, u: &[f64], h: &mut Hyperparameters) {
        let t = self.transform;
        let mut i = 0;
        if !self.fixed.lengthscales {
            for l in h.lengthscales.iter_mut() {
                *l = t.forward(u[i], self.bounds.lengthscale);
                i += 1;
            }
        }
        if !self.fixed.signal_variance {
            h.signal_variance = t.forward(u[i], self.bounds.signal_variance);
            i += 1;
        }
        if !self.fixed.noise_variance {
            h.noise_variance = t.forward(u[i], self.bounds.noise_variance);
        }
    }

    /// Chain rule: the gradient with respect to `u` from the gradient with
    /// respect to the natural values (`grad` has the layout of
    /// [`Hyperparameters`]).
    pub(crate) fn chain(&self, u: &[f64], grad: &Hyperparameters, out: &mut [f64]) {
        let t = self.transform;
        let mut i = 0;
        if !self.fixed.lengthscales {
            for &g in &grad.lengthscales {
                out[i] = g * t.derivative(u[i]);
                i += 1;
            }
        }
        if !self.fixed.signal_variance {
            out[i] = grad.signal_variance * t.derivative(u[i]);
            i += 1;
        }
        if !self.fixed.noise_variance {
            out[i] = grad.noise_variance * t.derivative(u[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_unpack_respects_fixed_slots() {
        let layout = HyperLayout {
            dim: 2,
            fixed: FixedHyperparameters {
                noise_variance: true,
                ..Default::default()
            },
            transform: PositiveTransform::Softplus,
            bounds: LowerBounds::default(),
        };
        let h = Hyperparameters::new(vec![0.5, 2.0], 1.3, 0.05);
        let u = layout.pack(&h).unwrap();
        assert_eq!(u.len(), 3);
        let mut back = Hyperparameters::new(vec![1.0, 1.0], 1.0, 0.05);
        layout.unpack_into(&u, &mut back);
        for (a, b) in back.lengthscales.iter().zip(&h.lengthscales) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!((back.signal_variance - 1.3).abs() < 1e-12);
        assert_eq!(back.noise_variance, 0.05);
    }

    #[test]
    fn validation_names_the_bad_value() {
        let h = Hyperparameters::new(vec![0.5, -1.0], 1.0, 0.1);
        let e = h.validate(2).unwrap_err().to_string();
        assert!(e.contains("lengthscales[1]"), "{e}");
        let e = h.validate(3).unwrap_err().to_string();
        assert!(e.contains("expected 3"), "{e}");
    }
}
