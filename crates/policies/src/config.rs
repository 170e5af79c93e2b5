//! Policy configuration as read from a config file, and building a policy
//! from it.
//!
//! ```toml
//! [policy]
//! kind = "rbf"          # or "linear", "mlp"
//! num_basis = 50
//! squash = "tanh"       # or "sin", "none"
//! ```
//!
//! Every field has a documented default, so `kind` alone is a complete
//! config. Unknown keys are errors. [`PolicyConfig::validate`] checks the
//! values and names the offending key; [`PolicyConfig::build`] validates and
//! builds a seeded [`AnyPolicy`].

use serde::{Deserialize, Serialize};

use crate::any::AnyPolicy;
use crate::error::{PolicyError, Result};
use crate::init::{StateDistribution, policy_rng};
use crate::linear::LinearPolicy;
use crate::mlp::{Activation, MlpPolicy};
use crate::rbf::{DEFAULT_TARGET_NOISE, LENGTHSCALE_MIN, RbfOptions, RbfPolicy, RbfWeights};
use crate::squash::Squash;

/// Which policy, with its settings (`kind = "rbf" | "linear" | "mlp"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PolicyConfig {
    /// The RBF network of PILCO (maths.md 6.1).
    Rbf(RbfConfig),
    /// `u = squash(W x + b)`.
    Linear(LinearConfig),
    /// A multilayer perceptron.
    Mlp(MlpConfig),
}

impl Default for PolicyConfig {
    /// An RBF policy with the [`RbfConfig`] defaults.
    fn default() -> Self {
        PolicyConfig::Rbf(RbfConfig::default())
    }
}

/// Settings of the RBF policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RbfConfig {
    /// Number of basis functions `N_b` (default 50; at least 1).
    pub num_basis: usize,
    /// Output squashing (default `tanh`; `sin` for moment matching).
    pub squash: Squash,
    /// Meaning of the weight parameters (default `pseudo_targets`, as PILCO).
    pub weights: RbfWeights,
    /// Pseudo-target noise `sn2` (default `1e-4`; positive).
    pub target_noise: f64,
    /// Initial lengthscale of every input and control (default 1; above
    /// `1e-3`).
    pub init_lengthscale: f64,
    /// Standard deviation of the initial pseudo-targets or weights (default
    /// 0.1; non-negative).
    pub init_target_std: f64,
}

impl Default for RbfConfig {
    fn default() -> Self {
        Self {
            num_basis: 50,
            squash: Squash::Tanh,
            weights: RbfWeights::PseudoTargets,
            target_noise: DEFAULT_TARGET_NOISE,
            init_lengthscale: 1.0,
            init_target_std: 0.1,
        }
    }
}

impl RbfConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<()> {
        if self.num_basis == 0 {
            return Err(invalid("rbf.num_basis", 0.0, "must be at least 1"));
        }
        if !(self.target_noise.is_finite() && self.target_noise > 0.0) {
            return Err(invalid(
                "rbf.target_noise",
                self.target_noise,
                "must be finite and positive",
            ));
        }
        if !(self.init_lengthscale.is_finite() && self.init_lengthscale > LENGTHSCALE_MIN) {
            return Err(invalid(
                "rbf.init_lengthscale",
                self.init_lengthscale,
                "must be finite and above 1e-3",
            ));
        }
        if !(self.init_target_std.is_finite() && self.init_target_std >= 0.0) {
            return Err(invalid(
                "rbf.init_target_std",
                self.init_target_std,
                "must be finite and non-negative",
            ));
        }
        Ok(())
    }

    /// The settings that stay with the built policy.
    pub fn options(&self) -> RbfOptions {
        RbfOptions {
            squash: self.squash,
            weights: self.weights,
            target_noise: self.target_noise,
        }
    }
}

/// Settings of the linear policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinearConfig {
    /// Output squashing (default `tanh`).
    pub squash: Squash,
    /// Standard deviation of the initial weights (default 0.1; non-negative).
    pub init_std: f64,
}

impl Default for LinearConfig {
    fn default() -> Self {
        Self {
            squash: Squash::Tanh,
            init_std: 0.1,
        }
    }
}

impl LinearConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<()> {
        if !(self.init_std.is_finite() && self.init_std >= 0.0) {
            return Err(invalid(
                "linear.init_std",
                self.init_std,
                "must be finite and non-negative",
            ));
        }
        Ok(())
    }
}

/// Settings of the MLP policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MlpConfig {
    /// Widths of the hidden layers, input side first (default `[32, 32]`;
    /// each at least 1; may be empty, giving an affine policy).
    pub hidden: Vec<usize>,
    /// Hidden-layer nonlinearity (default `tanh`).
    pub activation: Activation,
    /// Output squashing (default `tanh`).
    pub squash: Squash,
}

impl Default for MlpConfig {
    fn default() -> Self {
        Self {
            hidden: vec![32, 32],
            activation: Activation::Tanh,
            squash: Squash::Tanh,
        }
    }
}

impl MlpConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<()> {
        if self.hidden.contains(&0) {
            return Err(PolicyError::InvalidConfig {
                key: "mlp.hidden",
                value: format!("{:?}", self.hidden),
                reason: "every hidden layer needs at least one unit",
            });
        }
        Ok(())
    }
}

impl PolicyConfig {
    /// Checks every value; the error names the key.
    pub fn validate(&self) -> Result<()> {
        match self {
            PolicyConfig::Rbf(c) => c.validate(),
            PolicyConfig::Linear(c) => c.validate(),
            PolicyConfig::Mlp(c) => c.validate(),
        }
    }

    /// Validates, then builds the policy with limits `action_max` (one per
    /// control) for inputs distributed as `initial` (its dimension is the
    /// policy's `D`; the RBF centres are drawn from it), all draws from the
    /// generator [`policy_rng`]`(seed)`.
    pub fn build(&self, action_max: &[f64], initial: &StateDistribution, seed: u64) -> Result<AnyPolicy> {
        self.validate()?;
        let mut rng = policy_rng(seed);
        let d = initial.dim();
        Ok(match self {
            PolicyConfig::Rbf(c) => AnyPolicy::Rbf(RbfPolicy::init(c, action_max, initial, &mut rng)?),
            PolicyConfig::Linear(c) => AnyPolicy::Linear(LinearPolicy::init(c, d, action_max, &mut rng)?),
            PolicyConfig::Mlp(c) => AnyPolicy::Mlp(MlpPolicy::init(c, d, action_max, &mut rng)?),
        })
    }
}

fn invalid(key: &'static str, value: f64, reason: &'static str) -> PolicyError {
    PolicyError::InvalidConfig {
        key,
        value: format!("{value}"),
        reason,
    }
}
