//! [`AnyPolicy`]: the concrete policies as one enum, what a config builds
//! and a file holds.

use ad_core::{Tape, Var};

use crate::error::Result;
use crate::linear::LinearPolicy;
use crate::mlp::MlpPolicy;
use crate::policy::{Leaf, Policy, PolicyVars};
use crate::rbf::RbfPolicy;
use crate::squash::Squash;

/// One of the crate's policies. It implements [`Policy`] by delegation.
// A few hundred bytes, built once per run: boxing would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum AnyPolicy {
    /// The RBF network (maths.md 6.1).
    Rbf(RbfPolicy),
    /// The linear policy.
    Linear(LinearPolicy),
    /// The MLP policy.
    Mlp(MlpPolicy),
}

impl AnyPolicy {
    /// The RBF policy, if this is one (moment matching needs its parts).
    pub fn as_rbf(&self) -> Option<&RbfPolicy> {
        match self {
            AnyPolicy::Rbf(p) => Some(p),
            _ => None,
        }
    }

    /// The config `kind` of this policy: `"rbf"`, `"linear"` or `"mlp"`.
    pub fn kind(&self) -> &'static str {
        match self {
            AnyPolicy::Rbf(_) => "rbf",
            AnyPolicy::Linear(_) => "linear",
            AnyPolicy::Mlp(_) => "mlp",
        }
    }

    fn inner(&self) -> &dyn Policy {
        match self {
            AnyPolicy::Rbf(p) => p,
            AnyPolicy::Linear(p) => p,
            AnyPolicy::Mlp(p) => p,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn Policy {
        match self {
            AnyPolicy::Rbf(p) => p,
            AnyPolicy::Linear(p) => p,
            AnyPolicy::Mlp(p) => p,
        }
    }
}

impl From<RbfPolicy> for AnyPolicy {
    fn from(p: RbfPolicy) -> Self {
        AnyPolicy::Rbf(p)
    }
}

impl From<LinearPolicy> for AnyPolicy {
    fn from(p: LinearPolicy) -> Self {
        AnyPolicy::Linear(p)
    }
}

impl From<MlpPolicy> for AnyPolicy {
    fn from(p: MlpPolicy) -> Self {
        AnyPolicy::Mlp(p)
    }
}

impl Policy for AnyPolicy {
    fn state_dim(&self) -> usize {
        self.inner().state_dim()
    }

    fn action_dim(&self) -> usize {
        self.inner().action_dim()
    }

    fn action_max(&self) -> &[f64] {
        self.inner().action_max()
    }

    fn squash(&self) -> Squash {
        self.inner().squash()
    }

    fn param_shapes(&self) -> Vec<(usize, usize)> {
        self.inner().param_shapes()
    }

    fn params_into(&self, out: &mut [f64]) -> Result<()> {
        self.inner().params_into(out)
    }

    fn set_params(&mut self, theta: &[f64]) -> Result<()> {
        self.inner_mut().set_params(theta)
    }

    fn vars_from_blocks(&self, tape: &mut Tape, params: Vec<Var>) -> Result<PolicyVars> {
        self.inner().vars_from_blocks(tape, params)
    }

    fn vars(&self, tape: &mut Tape, theta: &[f64], leaf: Leaf) -> Result<PolicyVars> {
        self.inner().vars(tape, theta, leaf)
    }

    fn forward_unsquashed(&self, tape: &mut Tape, vars: &PolicyVars, x: Var) -> Result<Var> {
        self.inner().forward_unsquashed(tape, vars, x)
    }

    fn act(&self, x: &[f64], u: &mut [f64]) -> Result<()> {
        self.inner().act(x, u)
    }
}
