//! The PILCO propagation step (maths.md 6), implementing [`ut::Propagate`].
//!
//! For `x_t ~ N(m_x, S_x)`:
//!
//! ```text
//! 1. (optional, maths.md 6.3) append (sin th, cos th) of the angle dimensions: z = [x, trig]
//! 2. policy at the marginal of its inputs:  (M_u, S_u, V_u = S_in^-1 cov(z_in, u))
//!    append u:  cov(z, u) = S_z[:, in] V_u
//! 3. GP moment matching at the marginal x~ of the model inputs and u:
//!    (mu_D, S_D, V_D = S~^-1 cov(x~, Delta))
//! 4. C = cov(x, Delta) = S_z[x, model inputs] V_D
//!    m' = m_x + mu_D,   S' = sym(S_x + S_D + C + C^T)
//! ```
//!
//! Without angles, and with the policy and the model seeing the whole state
//! (the defaults), step 2 is `S~ = [[S_x, S_x V_u], [(S_x V_u)^T, S_u]]` and
//! step 4 is `C = s1 V_D` with `s1 = [S_x, S_x V_u]`: maths.md 6's
//! `S' = S_x + S_D + s1 V + V^T s1^T`, exactly the GPflow peer's
//! `propagate` (which does not symmetrise; here `S'` is exactly symmetric).
//!
//! Before the model stage the joint input covariance `S~` is checked
//! positive semi-definite ([`MmConfig::psd_tolerance`]); a failure is
//! [`MmError::NotPsd`] naming the stage, wrapped by the rollout in
//! [`ut::UtError::AtStep`] naming the step. The rollout itself checks
//! every predicted state.

use ad_core::{Tape, Var};
use policies::{AnyPolicy, PolicyVars};
use serde::{Deserialize, Serialize};
use ut::{Belief, Propagate};

use crate::error::{MmError, Result};
use crate::gp_moments::gp_moments;
use crate::joint::{Joint, check_psd};
use crate::model::{SeGpModel, SeGpTape};
use crate::moments::Moments;
use crate::policy::MmPolicy;
use crate::trig::trig_moments;

/// How the state is presented to the policy and the model.
///
/// Indices of [`policy_inputs`](Self::policy_inputs) and
/// [`model_inputs`](Self::model_inputs) refer to the augmented vector
/// `z = [x_1..x_D, sin th_1, cos th_1, sin th_2, cos th_2, ...]` (the
/// angles in the order of [`angles`](Self::angles)); the model always gets
/// the action appended after its state inputs. The defaults: the angle
/// dimensions replaced by their `(sin, cos)` pairs (all of `x` when there
/// are no angles), for both.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MmConfig {
    /// State dimensions that are angles (maths.md 6.3); default none.
    pub angles: Vec<usize>,
    /// Inputs of the policy (indices into `z`); default as above.
    pub policy_inputs: Option<Vec<usize>>,
    /// State inputs of the dynamics model (indices into `z`); default as above.
    pub model_inputs: Option<Vec<usize>>,
    /// Relative tolerance of the check that the joint state-action
    /// covariance is positive semi-definite; default `1e-9`.
    pub psd_tolerance: f64,
}

impl Default for MmConfig {
    fn default() -> Self {
        Self {
            angles: Vec::new(),
            policy_inputs: None,
            model_inputs: None,
            psd_tolerance: 1e-9,
        }
    }
}

/// The resolved index lists of one state dimension.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Layout {
    state_dim: usize,
    angles: Vec<usize>,
    policy_inputs: Vec<usize>,
    model_inputs: Vec<usize>,
}

impl MmConfig {
    fn layout(&self, state_dim: usize) -> Result<Layout> {
        if !(self.psd_tolerance >= 0.0 && self.psd_tolerance.is_finite()) {
            return Err(MmError::invalid(
                "psd_tolerance",
                format!("{}; it must be finite and non-negative", self.psd_tolerance),
            ));
        }
        let mut seen = vec![false; state_dim];
        for &a in &self.angles {
            if a >= state_dim || seen[a] {
                return Err(MmError::invalid(
                    "angles",
                    format!(
                        "{:?} for a {state_dim}-dimensional state (out of range or repeated)",
                        self.angles
                    ),
                ));
            }
            seen[a] = true;
        }
        let aug = state_dim + 2 * self.angles.len();
        let default: Vec<usize> = (0..state_dim).filter(|i| !seen[*i]).chain(state_dim..aug).collect();
        let check = |what: &'static str, v: &Option<Vec<usize>>| -> Result<Vec<usize>> {
            let v = v.clone().unwrap_or_else(|| default.clone());
            if v.is_empty() || v.iter().any(|&i| i >= aug) {
                return Err(MmError::invalid(
                    what,
                    format!("{v:?} for an augmented state of dimension {aug}"),
                ));
            }
            Ok(v)
        };
        Ok(Layout {
            state_dim,
            angles: self.angles.clone(),
            policy_inputs: check("policy_inputs", &self.policy_inputs)?,
            model_inputs: check("model_inputs", &self.model_inputs)?,
        })
    }
}

/// Every quantity of one step, for inspection and tests.
#[derive(Debug, Clone)]
pub struct MmStep {
    /// The action's moments `(M_u, S_u, V_u)` (`V_u` against the policy inputs).
    pub action: Moments,
    /// The joint Gaussian `[x, trig, u]` the model inputs are read from.
    pub joint: Joint,
    /// The model input `x~ ~ N(mean, cov)`: `(mean, cov)`.
    pub model_input: (Var, Var),
    /// The model's moments `(mu_D, S_D, V_D)`.
    pub delta: Moments,
    /// `cov(x_t, Delta)`, `D x D`.
    pub cross: Var,
    /// The successor belief.
    pub next: Belief,
}

/// The PILCO step over an SE-GP model and a policy, both on one tape
/// (module docs). Valid until the tape is cleared.
#[derive(Debug, Clone)]
pub struct MmPropagator {
    model: SeGpTape,
    policy: MmPolicy,
    layout: Layout,
    psd_tolerance: f64,
}

impl MmPropagator {
    /// A propagator from the model's and the policy's tape variables,
    /// checking that their dimensions fit `config`.
    pub fn new(tape: &Tape, model: SeGpTape, policy: MmPolicy, config: &MmConfig) -> Result<Self> {
        let d = model.num_outputs();
        let layout = config.layout(d)?;
        let e = tape.shape(model.x)?.1;
        if policy.state_dim != layout.policy_inputs.len() {
            return Err(MmError::shape(
                "policy input",
                format!("{} inputs (the policy's state dimension)", policy.state_dim),
                (1, layout.policy_inputs.len()),
            ));
        }
        let want = layout.model_inputs.len() + policy.action_dim();
        if e != want {
            return Err(MmError::shape(
                "model input",
                format!("{e} inputs (the model's input dimension) = state inputs + actions"),
                (1, want),
            ));
        }
        Ok(Self {
            model,
            policy,
            layout,
            psd_tolerance: config.psd_tolerance,
        })
    }

    /// Puts `model` on `tape` and wraps `policy`, whose variables `vars` are
    /// already there ([`policies::Policy::vars`] with `Leaf::Param` for a
    /// gradient, `Leaf::Constant` for predictions only).
    pub fn build(
        tape: &mut Tape,
        model: &SeGpModel,
        policy: &AnyPolicy,
        vars: &PolicyVars,
        config: &MmConfig,
    ) -> Result<Self> {
        let gp = model.on_tape(tape);
        let pol = MmPolicy::from_any(policy, vars)?;
        Self::new(tape, gp, pol, config)
    }

    /// The model's tape constants.
    pub fn model(&self) -> &SeGpTape {
        &self.model
    }

    /// The policy.
    pub fn policy(&self) -> &MmPolicy {
        &self.policy
    }

    /// One step with all intermediate quantities (module docs).
    pub fn step(&self, tape: &mut Tape, belief: &Belief) -> Result<MmStep> {
        let d = belief.dim(tape)?;
        if d != self.layout.state_dim {
            return Err(MmError::shape(
                "state belief",
                format!("dimension {}", self.layout.state_dim),
                (1, d),
            ));
        }
        let mut joint = Joint::new(tape, belief)?;
        if !self.layout.angles.is_empty() {
            let (m, s) = joint.marginal(tape, &self.layout.angles)?;
            let trig = trig_moments(tape, m, s)?;
            joint = joint.append(tape, &self.layout.angles, &trig)?;
        }
        let (pm, ps) = joint.marginal(tape, &self.layout.policy_inputs)?;
        let action = self.policy.moments(tape, pm, ps)?;
        let before_u = joint.dim();
        joint = joint.append(tape, &self.layout.policy_inputs, &action)?;
        let model_idx: Vec<usize> = self
            .layout
            .model_inputs
            .iter()
            .copied()
            .chain(before_u..before_u + self.policy.action_dim())
            .collect();
        let (mm, ms) = joint.marginal(tape, &model_idx)?;
        check_psd(tape, ms, "joint state-action", self.psd_tolerance)?;
        let delta = gp_moments(tape, &self.model, mm, ms)?;
        let cross = joint.cross(tape, 0..d, &model_idx, delta.v)?;
        let mean = tape.add(belief.mean, delta.mean)?;
        let cov = ut::sym_sum(tape, &[(belief.cov, 1.0), (delta.cov, 1.0), (cross, 2.0)])?;
        Ok(MmStep {
            action,
            joint,
            model_input: (mm, ms),
            delta,
            cross,
            next: Belief { mean, cov },
        })
    }
}

impl Propagate for MmPropagator {
    type Error = MmError;

    fn step(&self, tape: &mut Tape, belief: &Belief, _t: usize) -> Result<ut::Step> {
        let s = MmPropagator::step(self, tape, belief)?;
        Ok(ut::Step {
            next: s.next,
            action: Some(Belief {
                mean: s.action.mean,
                cov: s.action.cov,
            }),
        })
    }
}
