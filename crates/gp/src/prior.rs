//! Gamma hyper-priors (maths.md section 2): optional, they turn maximum
//! likelihood into maximum a posteriori.
//!
//! A prior is on the natural hyperparameter `theta` (not on the
//! unconstrained `u`), and the objective adds `-log p(theta)` without a
//! Jacobian term, so the optimum is the mode of the posterior density of
//! `theta` whatever the transform.

use serde::{Deserialize, Serialize};

use crate::error::{GpError, Result};

/// `Gamma(shape a, rate b)`: `log p(x) = a log b - lnGamma(a) + (a - 1) log x - b x`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GammaPrior {
    /// Shape `a > 0`.
    pub shape: f64,
    /// Rate `b > 0` (inverse scale).
    pub rate: f64,
}

impl GammaPrior {
    /// `Gamma(shape, rate)`.
    pub fn new(shape: f64, rate: f64) -> Self {
        Self { shape, rate }
    }

    /// Checks that both parameters are positive and finite.
    pub fn validate(&self, field: &'static str) -> Result<()> {
        if !(self.shape > 0.0 && self.shape.is_finite() && self.rate > 0.0 && self.rate.is_finite()) {
            return Err(GpError::InvalidConfig {
                field,
                reason: format!(
                    "Gamma prior needs positive finite shape and rate, got shape {} and rate {}",
                    self.shape, self.rate
                ),
            });
        }
        Ok(())
    }

    /// `log p(x)` for `x > 0`.
    pub fn log_density(&self, x: f64) -> f64 {
        let (a, b) = (self.shape, self.rate);
        a * b.ln() - ln_gamma(a) + (a - 1.0) * x.ln() - b * x
    }

    /// `d log p(x) / dx = (a - 1) / x - b`.
    pub fn log_density_derivative(&self, x: f64) -> f64 {
        (self.shape - 1.0) / x - self.rate
    }
}

/// A prior on one kind of hyperparameter, as a config file writes it:
/// `{ kind = "gamma", shape = 1.1, rate = 0.1 }` or `{ kind = "none" }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Prior {
    /// No prior (a flat density). An empty struct variant, so that a
    /// `{ kind = "none" }` table with other keys is refused.
    None {},
    /// A Gamma prior.
    Gamma(GammaPrior),
}

impl Prior {
    /// `log p(x)` (0 for [`Prior::None`]).
    pub fn log_density(&self, x: f64) -> f64 {
        match self {
            Prior::None {} => 0.0,
            Prior::Gamma(g) => g.log_density(x),
        }
    }

    /// `d log p(x) / dx` (0 for [`Prior::None`]).
    pub fn log_density_derivative(&self, x: f64) -> f64 {
        match self {
            Prior::None {} => 0.0,
            Prior::Gamma(g) => g.log_density_derivative(x),
        }
    }

    fn validate(&self, field: &'static str) -> Result<()> {
        match self {
            Prior::None {} => Ok(()),
            Prior::Gamma(g) => g.validate(field),
        }
    }
}

/// The priors of one GP. Each lengthscale gets the lengthscale prior.
///
/// Defaults are those of maths.md section 2 (the GPflow PILCO peer):
/// lengthscale `Gamma(1.1, 0.1)`, signal variance `Gamma(1.5, 0.5)`, noise
/// variance `Gamma(1.2, 20)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HyperPriors {
    /// Prior of every lengthscale.
    pub lengthscale: Prior,
    /// Prior of the signal variance.
    pub signal_variance: Prior,
    /// Prior of the noise variance.
    pub noise_variance: Prior,
}

impl Default for HyperPriors {
    fn default() -> Self {
        Self {
            lengthscale: Prior::Gamma(GammaPrior::new(1.1, 0.1)),
            signal_variance: Prior::Gamma(GammaPrior::new(1.5, 0.5)),
            noise_variance: Prior::Gamma(GammaPrior::new(1.2, 20.0)),
        }
    }
}

impl HyperPriors {
    /// Checks every prior.
    pub fn validate(&self) -> Result<()> {
        self.lengthscale.validate("priors.lengthscale")?;
        self.signal_variance.validate("priors.signal_variance")?;
        self.noise_variance.validate("priors.noise_variance")
    }
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms; relative error
/// below 1e-14 over the range priors use).
pub fn ln_gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection: Gamma(x) Gamma(1 - x) = pi / sin(pi x).
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + G + 0.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_known_values() {
        let cases = [
            (1.0, 0.0),
            (2.0, 0.0),
            (0.5, 0.5723649429247004),
            (1.1, -0.04987244125984036),
            (1.5, -0.12078223763524543),
            (1.2, -0.08537409000331608),
            (10.0, 12.801827480081467),
        ];
        for (x, want) in cases {
            assert!((ln_gamma(x) - want).abs() < 1e-13, "{x}: {}", ln_gamma(x));
        }
    }

    #[test]
    fn gamma_density_integrates_to_one_and_derivative() {
        let p = GammaPrior::new(1.5, 0.5);
        // Trapezoid over (0, 80].
        let h = 1e-3;
        let s: f64 = (1..80_000).map(|i| p.log_density(i as f64 * h).exp() * h).sum();
        assert!((s - 1.0).abs() < 2e-3, "{s}");
        let x = 1.7;
        let fd = (p.log_density(x + 1e-6) - p.log_density(x - 1e-6)) / 2e-6;
        assert!((fd - p.log_density_derivative(x)).abs() < 1e-7);
    }
}
