//! The policy as moment matching sees it: [`MmPolicy`], the RBF or the
//! linear policy on a tape, with sine squashing or none.
//!
//! For a state belief `x ~ N(m, S)` the policy's moments are
//! `(M_u, S_u, V_u = S^-1 cov(x, u))`: those of the raw output
//! ([`crate::rbf_moments`], [`crate::linear_moments`]) and, with
//! [`policies::Squash::Sin`], those of `a_max sin(u~)` ([`crate::sin_squash`])
//! with `V_u = V_raw C`. Tanh squashing has no closed-form moments and is
//! refused ([`MmError::Unsupported`]), as is the MLP policy.

use ad_core::{Tape, Var};
use policies::{AnyPolicy, LinearPolicy, Policy, PolicyVars, RbfPolicy, RbfTapeParts, Squash};

use crate::error::{MmError, Result};
use crate::linear::linear_moments;
use crate::moments::Moments;
use crate::rbf_moments::rbf_moments;
use crate::squash::{chain_v, sin_squash};

/// Which controller, with its tape variables.
#[derive(Debug, Clone)]
pub enum PolicyKind {
    /// The RBF network (maths.md 6.1).
    Rbf(RbfTapeParts),
    /// `u~ = x W^T + b`: `weight` `F x D`, `bias` `1 x F`.
    Linear {
        /// `W`.
        weight: Var,
        /// `b`.
        bias: Var,
    },
}

/// A policy on one tape, ready for moment matching (module docs). Valid
/// until the tape is cleared.
#[derive(Debug, Clone)]
pub struct MmPolicy {
    /// The controller.
    pub kind: PolicyKind,
    /// `a_max`, one per control.
    pub action_max: Vec<f64>,
    /// Whether `u = a_max sin(u~)` (else `u = u~`).
    pub sin_squash: bool,
    /// State (input) dimension `D`.
    pub state_dim: usize,
}

fn squash_flag(s: Squash) -> Result<bool> {
    match s {
        Squash::Sin => Ok(true),
        Squash::None => Ok(false),
        Squash::Tanh => Err(MmError::Unsupported {
            what: "tanh squashing (use `Squash::Sin`, PILCO's gSin, or none)".into(),
        }),
    }
}

impl MmPolicy {
    /// The RBF policy whose variables `vars` (from [`Policy::vars`]) are on
    /// the tape.
    pub fn rbf(policy: &RbfPolicy, vars: &PolicyVars) -> Result<Self> {
        Ok(Self {
            kind: PolicyKind::Rbf(policy.tape_parts(vars)?),
            action_max: policy.action_max().to_vec(),
            sin_squash: squash_flag(policy.squash())?,
            state_dim: policy.state_dim(),
        })
    }

    /// The linear policy whose variables `vars` are on the tape.
    pub fn linear(policy: &LinearPolicy, vars: &PolicyVars) -> Result<Self> {
        let p = vars.params();
        if p.len() != 2 {
            return Err(MmError::invalid(
                "linear policy variables",
                format!("{} blocks, expected 2 (W, b)", p.len()),
            ));
        }
        Ok(Self {
            kind: PolicyKind::Linear {
                weight: p[0],
                bias: p[1],
            },
            action_max: policy.action_max().to_vec(),
            sin_squash: squash_flag(policy.squash())?,
            state_dim: policy.state_dim(),
        })
    }

    /// Any policy of crate `policies` that moment matching supports (RBF or
    /// linear, sine squashing or none).
    pub fn from_any(policy: &AnyPolicy, vars: &PolicyVars) -> Result<Self> {
        match policy {
            AnyPolicy::Rbf(p) => Self::rbf(p, vars),
            AnyPolicy::Linear(p) => Self::linear(p, vars),
            other => Err(MmError::Unsupported {
                what: format!(
                    "the {} policy (moment matching needs the RBF or the linear policy)",
                    other.kind()
                ),
            }),
        }
    }

    /// Control dimension `F`.
    pub fn action_dim(&self) -> usize {
        self.action_max.len()
    }

    /// The moments of the raw output `u~` at `x ~ N(mean, cov)`.
    pub fn raw_moments(&self, tape: &mut Tape, mean: Var, cov: Var) -> Result<Moments> {
        match &self.kind {
            PolicyKind::Rbf(parts) => rbf_moments(tape, parts, mean, cov),
            PolicyKind::Linear { weight, bias } => linear_moments(tape, *weight, *bias, mean, cov),
        }
    }

    /// The moments of the action `u` at `x ~ N(mean, cov)`: mean `1 x F`,
    /// covariance `F x F`, `V = cov^-1 cov(x, u)` `D x F`.
    pub fn moments(&self, tape: &mut Tape, mean: Var, cov: Var) -> Result<Moments> {
        let raw = self.raw_moments(tape, mean, cov)?;
        if !self.sin_squash {
            return Ok(raw);
        }
        let sq = sin_squash(tape, raw.mean, raw.cov, &self.action_max)?;
        let v = chain_v(tape, raw.v, sq.v)?;
        Ok(Moments {
            mean: sq.mean,
            cov: sq.cov,
            v,
        })
    }
}
