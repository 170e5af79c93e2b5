//! The RBF network policy of PILCO (maths.md 6.1): a deterministic GP mean.
//!
//! For control `a = 1..F`:
//!
//! ```text
//! u~_a(x) = sum_j beta_ja exp(-1/2 (x - c_j)^T Lambda_a^-1 (x - c_j)),   Lambda_a = diag(l_a^2)
//! u_a     = squash(u~_a)                                                 (crate::Squash)
//! ```
//!
//! with centres `c_j` (`N_b x D`, shared by all controls), per-control
//! lengthscales `l_a` (`F x D`) and signal variance fixed to 1.
//!
//! # Parameterisation
//!
//! The flat parameter vector is `[centres, targets, lengthscale_params]`,
//! blocks of shapes `N_b x D`, `N_b x F` and `F x D`, each row-major.
//!
//! - **Weights** ([`RbfWeights`]). By default ([`RbfWeights::PseudoTargets`])
//!   the second block holds the pseudo-targets `Y` of a GP with noise
//!   `sn2` (default `1e-4`) through the centres, as in both PILCO peers:
//!   `beta_a = (K_a + sn2 I)^-1 y_a` with `K_a[i, j] = exp(-1/2 |c_i - c_j|^2_{Lambda_a})`.
//!   GPflow stores that noise as `1.0000000000000011e-4`
//!   ([`GPFLOW_TARGET_NOISE`]); use it to reproduce the GPflow numbers
//!   exactly. With [`RbfWeights::Direct`] the block is `beta` itself.
//! - **Lengthscales** are positive with lower bound `1e-3` (GPflow's
//!   `positive(lower=1e-3)`): `l = 1e-3 + softplus(p)` for the unconstrained
//!   parameter `p` ([`lengthscale_from_param`], [`lengthscale_to_param`]).
//!
//! Moment matching (crate `mm`) needs `centres`, the lengthscales and the
//! effective weights `beta`: off the tape from [`RbfPolicy::centres`],
//! [`RbfPolicy::lengthscales`], [`RbfPolicy::beta`]; on the tape, with
//! gradients, from [`RbfPolicy::tape_parts`].
//!
//! # Initialisation (PILCO)
//!
//! [`RbfPolicy::init`]: centres drawn from the initial-state distribution
//! `N(m0, S0)` (one row after the other), then targets `N(0, sigma^2)`
//! (`sigma` = `init_target_std`, default 0.1) row by row, lengthscales all
//! `init_lengthscale` (default 1).

use ad_core::{Tape, Var};
use faer::{Mat, MatRef};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::RbfConfig;
use crate::error::{PolicyError, Result};
use crate::init::{StateDistribution, standard_normal};
use crate::policy::{
    Leaf, Policy, PolicyVars, check_act, check_action_max, check_batch, check_mat_finite, check_shape, check_theta,
    read_block, write_block,
};
use crate::squash::Squash;

/// Lower bound of every RBF lengthscale (GPflow's `positive(lower=1e-3)`).
pub const LENGTHSCALE_MIN: f64 = 1e-3;

/// The pseudo-target noise `sn2` of the PILCO peers, `1e-4`.
pub const DEFAULT_TARGET_NOISE: f64 = 1e-4;

/// The pseudo-target noise exactly as GPflow stores it (after its positive
/// transform): `1.0000000000000011e-4`.
pub const GPFLOW_TARGET_NOISE: f64 = 1.0000000000000011e-4;

/// What the second parameter block of an [`RbfPolicy`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RbfWeights {
    /// Pseudo-targets `Y`: `beta_a = (K_a + sn2 I)^-1 y_a` (PILCO; the default).
    #[default]
    PseudoTargets,
    /// The weights `beta` themselves.
    Direct,
}

/// The lengthscale of an unconstrained parameter: `1e-3 + softplus(p)`.
pub fn lengthscale_from_param(p: f64) -> f64 {
    (p.max(0.0) + (-p.abs()).exp().ln_1p()) + LENGTHSCALE_MIN
}

/// The unconstrained parameter of a lengthscale `l > 1e-3`:
/// `softplus^-1(l - 1e-3) = log(expm1(l - 1e-3))`.
pub fn lengthscale_to_param(l: f64) -> Result<f64> {
    let y = l - LENGTHSCALE_MIN;
    if !(l.is_finite() && y > 0.0) {
        return Err(PolicyError::InvalidConfig {
            key: "lengthscales",
            value: format!("{l}"),
            reason: "every lengthscale must be finite and above 1e-3",
        });
    }
    // log(expm1(y)) = y + log(1 - exp(-y)), which does not overflow.
    Ok(if y > 30.0 {
        y + (-(-y).exp()).ln_1p()
    } else {
        y.exp_m1().ln()
    })
}

/// Settings of an [`RbfPolicy`] that are not parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RbfOptions {
    /// Output squashing (default tanh).
    pub squash: Squash,
    /// Meaning of the weight block (default pseudo-targets).
    pub weights: RbfWeights,
    /// Pseudo-target noise `sn2` (default `1e-4`; unused for direct weights).
    pub target_noise: f64,
}

impl Default for RbfOptions {
    fn default() -> Self {
        Self {
            squash: Squash::Tanh,
            weights: RbfWeights::PseudoTargets,
            target_noise: DEFAULT_TARGET_NOISE,
        }
    }
}

impl RbfOptions {
    fn check(&self) -> Result<()> {
        if !(self.target_noise.is_finite() && self.target_noise > 0.0) {
            return Err(PolicyError::InvalidConfig {
                key: "rbf.target_noise",
                value: format!("{}", self.target_noise),
                reason: "must be finite and positive",
            });
        }
        Ok(())
    }
}

/// The RBF policy's quantities on a tape, for moment matching (maths.md 6.1).
#[derive(Debug, Clone)]
pub struct RbfTapeParts {
    /// Centres `c` (`N_b x D`).
    pub centres: Var,
    /// Lengthscales `l` (`F x D`, row `a` for control `a`).
    pub lengthscales: Var,
    /// `1 / l_a^2` as `1 x D` rows, one per control.
    pub inv_lengthscales_sq: Vec<Var>,
    /// Effective weights `beta_a` as `N_b x 1` columns, one per control.
    pub beta: Vec<Var>,
}

/// The RBF network policy (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct RbfPolicy {
    centres: Mat<f64>,
    targets: Mat<f64>,
    lengthscale_params: Mat<f64>,
    action_max: Vec<f64>,
    options: RbfOptions,
    // Derived, recomputed by the tape code itself whenever the parameters
    // change, so the fast path sees bit-identical values.
    lengthscales: Mat<f64>,
    inv_lengthscales_sq: Mat<f64>,
    beta: Mat<f64>,
}

impl RbfPolicy {
    /// A policy from centres (`N_b x D`), the weight block (`N_b x F`,
    /// pseudo-targets or weights by `options.weights`) and natural
    /// lengthscales (`F x D`, each above `1e-3`).
    pub fn new(
        centres: Mat<f64>,
        targets: Mat<f64>,
        lengthscales: MatRef<'_, f64>,
        action_max: Vec<f64>,
        options: RbfOptions,
    ) -> Result<Self> {
        let (f, d) = (lengthscales.nrows(), lengthscales.ncols());
        let mut params = Mat::zeros(f, d);
        for a in 0..f {
            for k in 0..d {
                params[(a, k)] = lengthscale_to_param(lengthscales[(a, k)])?;
            }
        }
        Self::from_params(centres, targets, params, action_max, options)
    }

    /// A policy from its parameter blocks, the lengthscales given by their
    /// unconstrained parameters `p` (`l = 1e-3 + softplus(p)`).
    pub fn from_params(
        centres: Mat<f64>,
        targets: Mat<f64>,
        lengthscale_params: Mat<f64>,
        action_max: Vec<f64>,
        options: RbfOptions,
    ) -> Result<Self> {
        options.check()?;
        let (nb, d) = (centres.nrows(), centres.ncols());
        let f = action_max.len();
        check_action_max(&action_max, f)?;
        if nb == 0 {
            return Err(PolicyError::InvalidConfig {
                key: "rbf.num_basis",
                value: "0".into(),
                reason: "needs at least one basis function",
            });
        }
        if d == 0 {
            return Err(PolicyError::StateDim { expected: 1, got: 0 });
        }
        check_shape("targets", targets.as_ref(), (nb, f))?;
        check_shape("lengthscale_params", lengthscale_params.as_ref(), (f, d))?;
        check_mat_finite("centres", centres.as_ref())?;
        check_mat_finite("targets", targets.as_ref())?;
        check_mat_finite("lengthscale_params", lengthscale_params.as_ref())?;
        let mut policy = Self {
            centres,
            targets,
            lengthscale_params,
            action_max,
            options,
            lengthscales: Mat::zeros(f, d),
            inv_lengthscales_sq: Mat::zeros(f, d),
            beta: Mat::zeros(nb, f),
        };
        policy.refresh()?;
        Ok(policy)
    }

    /// PILCO's seeded initialisation (module docs): centres from `initial`,
    /// targets `N(0, init_target_std^2)`, lengthscales `init_lengthscale`.
    pub fn init<R: Rng + ?Sized>(
        config: &RbfConfig,
        action_max: &[f64],
        initial: &StateDistribution,
        rng: &mut R,
    ) -> Result<Self> {
        config.validate()?;
        let (nb, d) = (config.num_basis, initial.dim());
        let mut centres = Mat::zeros(nb, d);
        let mut row = vec![0.0; d];
        for j in 0..nb {
            initial.sample_into(rng, &mut row);
            for k in 0..d {
                centres[(j, k)] = row[k];
            }
        }
        Self::init_from_centres(config, centres, action_max, rng)
    }

    /// As [`init`](Self::init) with centres drawn by the caller (any sampler).
    pub fn init_from_centres<R: Rng + ?Sized>(
        config: &RbfConfig,
        centres: Mat<f64>,
        action_max: &[f64],
        rng: &mut R,
    ) -> Result<Self> {
        config.validate()?;
        let (nb, d, f) = (centres.nrows(), centres.ncols(), action_max.len());
        let mut targets = Mat::zeros(nb, f);
        for j in 0..nb {
            for a in 0..f {
                targets[(j, a)] = config.init_target_std * standard_normal(rng);
            }
        }
        let lengthscales = Mat::from_fn(f, d, |_, _| config.init_lengthscale);
        Self::new(
            centres,
            targets,
            lengthscales.as_ref(),
            action_max.to_vec(),
            config.options(),
        )
    }

    /// Number of basis functions `N_b`.
    pub fn num_basis(&self) -> usize {
        self.centres.nrows()
    }

    /// The centres `c` (`N_b x D`).
    pub fn centres(&self) -> MatRef<'_, f64> {
        self.centres.as_ref()
    }

    /// The weight block (`N_b x F`): pseudo-targets `Y` or weights, by
    /// [`weights`](Self::weights).
    pub fn targets(&self) -> MatRef<'_, f64> {
        self.targets.as_ref()
    }

    /// The lengthscales `l` (`F x D`).
    pub fn lengthscales(&self) -> MatRef<'_, f64> {
        self.lengthscales.as_ref()
    }

    /// `1 / l^2` (`F x D`), as the tape computes it.
    pub fn inv_lengthscales_sq(&self) -> MatRef<'_, f64> {
        self.inv_lengthscales_sq.as_ref()
    }

    /// The unconstrained lengthscale parameters `p` (`F x D`).
    pub fn lengthscale_params(&self) -> MatRef<'_, f64> {
        self.lengthscale_params.as_ref()
    }

    /// The effective weights `beta` (`N_b x F`): `(K_a + sn2 I)^-1 y_a` per
    /// column for pseudo-targets, the weight block itself otherwise.
    pub fn beta(&self) -> MatRef<'_, f64> {
        self.beta.as_ref()
    }

    /// The non-parameter settings.
    pub fn options(&self) -> RbfOptions {
        self.options
    }

    /// Meaning of the weight block.
    pub fn weights(&self) -> RbfWeights {
        self.options.weights
    }

    /// Pseudo-target noise `sn2`.
    pub fn target_noise(&self) -> f64 {
        self.options.target_noise
    }

    /// The same policy with another squashing.
    pub fn with_squash(mut self, squash: Squash) -> Self {
        self.options.squash = squash;
        self
    }

    /// The policy's quantities on the tape (with gradients when `vars` were
    /// made with [`Leaf::Param`]).
    pub fn tape_parts(&self, vars: &PolicyVars) -> Result<RbfTapeParts> {
        let f = self.action_dim();
        vars.check(&self.param_shapes(), 1 + 3 * f)?;
        Ok(RbfTapeParts {
            centres: vars.params[0],
            lengthscales: vars.derived[0],
            inv_lengthscales_sq: vars.derived[1..1 + f].to_vec(),
            beta: vars.derived[1 + f..1 + 2 * f].to_vec(),
        })
    }

    /// Recomputes the derived values with the tape code, so that the fast
    /// path uses exactly what a tape pass would.
    fn refresh(&mut self) -> Result<()> {
        let (nb, d, f) = (self.num_basis(), self.state_dim(), self.action_dim());
        let mut tape = Tape::new();
        let theta = self.params();
        let vars = self.vars(&mut tape, &theta, Leaf::Constant)?;
        let parts = self.tape_parts(&vars)?;
        let mut lengthscales = Mat::zeros(f, d);
        lengthscales.copy_from(tape.value(parts.lengthscales)?);
        let mut inv = Mat::zeros(f, d);
        let mut beta = Mat::zeros(nb, f);
        for a in 0..f {
            let row = tape.value(parts.inv_lengthscales_sq[a])?;
            let col = tape.value(parts.beta[a])?;
            for k in 0..d {
                inv[(a, k)] = row[(0, k)];
            }
            for j in 0..nb {
                beta[(j, a)] = col[(j, 0)];
            }
        }
        self.lengthscales = lengthscales;
        self.inv_lengthscales_sq = inv;
        self.beta = beta;
        Ok(())
    }
}

impl Policy for RbfPolicy {
    fn state_dim(&self) -> usize {
        self.centres.ncols()
    }

    fn action_dim(&self) -> usize {
        self.action_max.len()
    }

    fn action_max(&self) -> &[f64] {
        &self.action_max
    }

    fn squash(&self) -> Squash {
        self.options.squash
    }

    fn param_shapes(&self) -> Vec<(usize, usize)> {
        let (nb, d, f) = (self.num_basis(), self.state_dim(), self.action_dim());
        vec![(nb, d), (nb, f), (f, d)]
    }

    fn params_into(&self, out: &mut [f64]) -> Result<()> {
        let n = self.num_params();
        if out.len() != n {
            return Err(PolicyError::ParamLength {
                what: "parameter buffer",
                expected: n,
                got: out.len(),
            });
        }
        let o = write_block(out, 0, self.centres.as_ref());
        let o = write_block(out, o, self.targets.as_ref());
        write_block(out, o, self.lengthscale_params.as_ref());
        Ok(())
    }

    fn set_params(&mut self, theta: &[f64]) -> Result<()> {
        check_theta(theta, self.num_params())?;
        let (nb, d, f) = (self.num_basis(), self.state_dim(), self.action_dim());
        let mut next = Self {
            centres: read_block(theta, 0, nb, d),
            targets: read_block(theta, nb * d, nb, f),
            lengthscale_params: read_block(theta, nb * (d + f), f, d),
            action_max: self.action_max.clone(),
            options: self.options,
            lengthscales: Mat::zeros(f, d),
            inv_lengthscales_sq: Mat::zeros(f, d),
            beta: Mat::zeros(nb, f),
        };
        next.refresh()?;
        *self = next;
        Ok(())
    }

    /// Parameters, then the derived values shared by every forward pass:
    /// `l = 1e-3 + softplus(p)`, the rows `1 / l_a^2`, the weights `beta_a`
    /// (one SPD solve per control for pseudo-targets) and their transposes.
    fn vars_from_blocks(&self, tape: &mut Tape, params: Vec<Var>) -> Result<PolicyVars> {
        let f = self.action_dim();
        let nb = self.num_basis();
        let mut vars = PolicyVars::from_blocks(tape, params, self.param_shapes(), &self.action_max)?;
        let (c, y, p) = (vars.params[0], vars.params[1], vars.params[2]);
        let sp = tape.softplus(p)?;
        let l = tape.shift(sp, LENGTHSCALE_MIN)?;
        let inv_l2 = tape.powi(l, -2)?;
        let mut derived = Vec::with_capacity(1 + 3 * f);
        derived.push(l);
        for a in 0..f {
            derived.push(tape.rows(inv_l2, a, 1)?);
        }
        let noise = match self.options.weights {
            RbfWeights::PseudoTargets => Some(tape.constant(Mat::from_fn(nb, nb, |i, j| {
                if i == j { self.options.target_noise } else { 0.0 }
            }))),
            RbfWeights::Direct => None,
        };
        for a in 0..f {
            let y_a = tape.cols(y, a, 1)?;
            let beta_a = match noise {
                Some(noise) => {
                    let d2 = tape.sqdist(c, c, Some(derived[1 + a]))?;
                    let e = tape.scale(d2, -0.5)?;
                    let k = tape.exp(e)?;
                    let ky = tape.add(k, noise)?;
                    tape.spd_solve(ky, y_a)?
                }
                None => y_a,
            };
            derived.push(beta_a);
        }
        for a in 0..f {
            let row = tape.transpose(derived[1 + f + a])?;
            derived.push(row);
        }
        vars.derived = derived;
        Ok(vars)
    }

    /// `u~_a = sum_cols(exp(-1/2 sqdist(x, c; 1/l_a^2)) * beta_a^T)` per
    /// control, side by side.
    fn forward_unsquashed(&self, tape: &mut Tape, vars: &PolicyVars, x: Var) -> Result<Var> {
        let (d, f) = (self.state_dim(), self.action_dim());
        vars.check(&self.param_shapes(), 1 + 3 * f)?;
        check_batch(tape, x, d)?;
        let c = vars.params[0];
        let mut outs = Vec::with_capacity(f);
        for a in 0..f {
            let d2 = tape.sqdist(x, c, Some(vars.derived[1 + a]))?;
            let e = tape.scale(d2, -0.5)?;
            let k = tape.exp(e)?;
            let weighted = tape.mul(k, vars.derived[1 + 2 * f + a])?;
            outs.push(tape.sum_cols(weighted)?);
        }
        Ok(if f == 1 { outs[0] } else { tape.hcat(&outs)? })
    }

    /// The tape's operations in the tape's order, for one state.
    fn act(&self, x: &[f64], u: &mut [f64]) -> Result<()> {
        let (d, f) = (self.state_dim(), self.action_dim());
        check_act(x, u, d, f)?;
        let c = &self.centres;
        for a in 0..f {
            let mut s = 0.0;
            for j in 0..self.num_basis() {
                let mut d2 = 0.0;
                for k in 0..d {
                    let diff = x[k] - c[(j, k)];
                    d2 += self.inv_lengthscales_sq[(a, k)] * diff * diff;
                }
                s += (-0.5 * d2).exp() * self.beta[(j, a)];
            }
            u[a] = self.options.squash.apply(s, self.action_max[a]);
        }
        Ok(())
    }
}
