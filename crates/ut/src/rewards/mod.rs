//! Rewards of a Gaussian belief (maths.md section 7), as tape functions, shared
//! by both propagators and by `pilco`.
//!
//! - [`ExponentialReward`]: `r(x) = exp(-1/2 (x - t)^T W (x - t))`, with
//!   `E[r] = |I + S W|^-1/2 exp(-1/2 (m - t)^T W (I + S W)^-1 (m - t))` and
//!   `E[r^2] = |I + 2 S W|^-1/2 exp(-(m - t)^T W (I + 2 S W)^-1 (m - t))`,
//!   each one fused node (value and gradient together, see the
//!   `gauss_exp` module). The saturating cost is `1 - r`.
//! - [`LinearReward`]: `r(x) = w . x`, `E[r] = m w`, `var[r] = w^T S w`.
//! - [`Reward::Sum`]: `sum_k c_k r_k`; its variance includes every
//!   cross-covariance (`E[r_j r_k]` is again an exponential expectation,
//!   and `E[(a . x) r(x)] = E[r] a . (m + S v)` with the tilted mean).

mod gauss_exp;

use ad_core::{Mat, Tape, Var};
use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::belief::Belief;
use crate::error::{Result, UtError};
use gauss_exp::{Component, gauss_exp};

/// The expected value and the variance of a reward under a belief, `1 x 1`
/// tape variables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RewardMoments {
    /// `E[r(x)]`.
    pub mean: Var,
    /// `var[r(x)]`.
    pub variance: Var,
}

/// The saturating exponential reward `exp(-1/2 (x - t)^T W (x - t))`.
#[derive(Debug, Clone, PartialEq)]
pub struct ExponentialReward {
    target: Vec<f64>,
    weight: Mat<f64>,
}

impl ExponentialReward {
    /// From the target `t` (`D` values) and a symmetric positive
    /// semi-definite weight `W` (`D x D`). Symmetry is checked to `1e-12`
    /// relative; definiteness is the caller's promise.
    pub fn new(target: &[f64], weight: MatRef<'_, f64>) -> Result<Self> {
        let d = target.len();
        if weight.nrows() != d || weight.ncols() != d {
            return Err(UtError::Shape {
                what: "reward weight matrix",
                expected: format!("{d} x {d} (the target has {d} entries)"),
                got: (weight.nrows(), weight.ncols()),
            });
        }
        let scale = (0..d)
            .flat_map(|i| (0..d).map(move |j| (i, j)))
            .fold(0.0f64, |s, (i, j)| s.max(weight[(i, j)].abs()));
        for i in 0..d {
            for j in 0..d {
                if !weight[(i, j)].is_finite() || (weight[(i, j)] - weight[(j, i)]).abs() > 1e-12 * scale {
                    return Err(UtError::InvalidConfig {
                        name: "reward weight",
                        reason: format!(
                            "W must be finite and symmetric; W[{i},{j}] = {}, W[{j},{i}] = {}",
                            weight[(i, j)],
                            weight[(j, i)]
                        ),
                    });
                }
            }
        }
        if target.iter().any(|x| !x.is_finite()) {
            return Err(UtError::InvalidConfig {
                name: "reward target",
                reason: format!("must be finite, got {target:?}"),
            });
        }
        Ok(Self {
            target: target.to_vec(),
            weight: weight.to_owned(),
        })
    }

    /// `W = diag(1 / a_i^2)` from the thesis's widths ("decay rates") `a`;
    /// an infinite width leaves that dimension out (`W_ii = 0`).
    pub fn with_widths(target: &[f64], widths: &[f64]) -> Result<Self> {
        if widths.len() != target.len() || widths.iter().any(|a| !(*a > 0.0)) {
            return Err(UtError::InvalidConfig {
                name: "reward widths",
                reason: format!("need {} positive widths, got {widths:?}", target.len()),
            });
        }
        let w = Mat::from_fn(target.len(), target.len(), |i, j| {
            if i == j { 1.0 / (widths[i] * widths[i]) } else { 0.0 }
        });
        Self::new(target, w.as_ref())
    }

    /// The target `t`.
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    /// The weight `W`.
    pub fn weight(&self) -> MatRef<'_, f64> {
        self.weight.as_ref()
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.target.len()
    }

    fn component(&self) -> Component<'_> {
        Component {
            weight: self.weight.as_ref(),
            target: &self.target,
        }
    }

    /// `r(x)` at a deterministic state.
    pub fn value(&self, x: &[f64]) -> f64 {
        let d = self.dim();
        let mut q = 0.0;
        for i in 0..d {
            for j in 0..d {
                q += (x[i] - self.target[i]) * self.weight[(i, j)] * (x[j] - self.target[j]);
            }
        }
        (-0.5 * q).exp()
    }

    /// `E[r(x)]` under `belief`, one fused node.
    pub fn expected(&self, tape: &mut Tape, belief: &Belief) -> Result<Var> {
        check_dim(tape, belief, self.dim())?;
        gauss_exp(tape, belief.mean, belief.cov, &[self.component()], None)
    }

    /// `E[r]` and `var[r] = E[r^2] - E[r]^2` under `belief`.
    pub fn moments(&self, tape: &mut Tape, belief: &Belief) -> Result<RewardMoments> {
        let mean = self.expected(tape, belief)?;
        let e2 = gauss_exp(
            tape,
            belief.mean,
            belief.cov,
            &[self.component(), self.component()],
            None,
        )?;
        let sq = tape.square(mean)?;
        let variance = tape.sub(e2, sq)?;
        Ok(RewardMoments { mean, variance })
    }
}

/// The linear reward `r(x) = w . x`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearReward {
    weights: Vec<f64>,
}

impl LinearReward {
    /// From the weights `w` (`D` values).
    pub fn new(weights: &[f64]) -> Result<Self> {
        if weights.iter().any(|x| !x.is_finite()) {
            return Err(UtError::InvalidConfig {
                name: "linear reward weights",
                reason: format!("must be finite, got {weights:?}"),
            });
        }
        Ok(Self {
            weights: weights.to_vec(),
        })
    }

    /// The weights `w`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.weights.len()
    }

    /// `r(x)` at a deterministic state.
    pub fn value(&self, x: &[f64]) -> f64 {
        x.iter().zip(&self.weights).map(|(a, b)| a * b).sum()
    }

    fn column(&self, tape: &mut Tape) -> Result<Var> {
        Ok(tape.constant_slice(self.dim(), 1, &self.weights)?)
    }

    /// `E[r] = m w` under `belief`.
    pub fn expected(&self, tape: &mut Tape, belief: &Belief) -> Result<Var> {
        check_dim(tape, belief, self.dim())?;
        let w = self.column(tape)?;
        Ok(tape.matmul(belief.mean, w)?)
    }

    /// `E[r] = m w` and `var[r] = w^T S w` under `belief`.
    pub fn moments(&self, tape: &mut Tape, belief: &Belief) -> Result<RewardMoments> {
        check_dim(tape, belief, self.dim())?;
        let w = self.column(tape)?;
        let mean = tape.matmul(belief.mean, w)?;
        let sw = tape.matmul(belief.cov, w)?;
        let variance = tape.matmul_tn(w, sw)?;
        Ok(RewardMoments { mean, variance })
    }
}

fn check_dim(tape: &Tape, belief: &Belief, d: usize) -> Result<()> {
    let bd = belief.dim(tape)?;
    if bd != d {
        return Err(UtError::Shape {
            what: "belief given to a reward",
            expected: format!("state dimension {d}"),
            got: (1, bd),
        });
    }
    Ok(())
}

/// A reward of the state: exponential, linear, or a weighted sum of rewards.
#[derive(Debug, Clone, PartialEq)]
pub enum Reward {
    /// `exp(-1/2 (x - t)^T W (x - t))`.
    Exponential(ExponentialReward),
    /// `w . x`.
    Linear(LinearReward),
    /// `sum_k c_k r_k`.
    Sum(Vec<(f64, Reward)>),
}

/// A term of a flattened sum.
enum Leaf<'a> {
    Exp(&'a ExponentialReward),
    Lin(&'a LinearReward),
}

impl Reward {
    fn flatten<'a>(&'a self, c: f64, out: &mut Vec<(f64, Leaf<'a>)>) {
        match self {
            Reward::Exponential(r) => out.push((c, Leaf::Exp(r))),
            Reward::Linear(r) => out.push((c, Leaf::Lin(r))),
            Reward::Sum(terms) => {
                for (ck, r) in terms {
                    r.flatten(c * ck, out);
                }
            }
        }
    }

    /// `r(x)` at a deterministic state.
    pub fn value(&self, x: &[f64]) -> f64 {
        match self {
            Reward::Exponential(r) => r.value(x),
            Reward::Linear(r) => r.value(x),
            Reward::Sum(terms) => terms.iter().map(|(c, r)| c * r.value(x)).sum(),
        }
    }

    /// `E[r(x)]` under `belief`.
    pub fn expected(&self, tape: &mut Tape, belief: &Belief) -> Result<Var> {
        match self {
            Reward::Exponential(r) => r.expected(tape, belief),
            Reward::Linear(r) => r.expected(tape, belief),
            Reward::Sum(_) => {
                let mut leaves = Vec::new();
                self.flatten(1.0, &mut leaves);
                let mut total: Option<Var> = None;
                for (c, leaf) in &leaves {
                    let e = match leaf {
                        Leaf::Exp(r) => r.expected(tape, belief)?,
                        Leaf::Lin(r) => r.expected(tape, belief)?,
                    };
                    let term = tape.scale(e, *c)?;
                    total = Some(match total {
                        Some(t) => tape.add(t, term)?,
                        None => term,
                    });
                }
                match total {
                    Some(t) => Ok(t),
                    None => Ok(tape.scalar(0.0)),
                }
            }
        }
    }

    /// `E[r(x)]` and `var[r(x)]` under `belief`; for a sum the variance is
    /// `sum_jk c_j c_k cov(r_j, r_k)` with every cross term exact.
    pub fn moments(&self, tape: &mut Tape, belief: &Belief) -> Result<RewardMoments> {
        match self {
            Reward::Exponential(r) => r.moments(tape, belief),
            Reward::Linear(r) => r.moments(tape, belief),
            Reward::Sum(_) => self.sum_moments(tape, belief),
        }
    }

    fn sum_moments(&self, tape: &mut Tape, belief: &Belief) -> Result<RewardMoments> {
        let mut leaves = Vec::new();
        self.flatten(1.0, &mut leaves);
        if leaves.is_empty() {
            let mean = tape.scalar(0.0);
            let variance = tape.scalar(0.0);
            return Ok(RewardMoments { mean, variance });
        }
        let parts: Vec<RewardMoments> = leaves
            .iter()
            .map(|(_, leaf)| match leaf {
                Leaf::Exp(r) => r.moments(tape, belief),
                Leaf::Lin(r) => r.moments(tape, belief),
            })
            .collect::<Result<_>>()?;
        let mut terms_mean = Vec::with_capacity(leaves.len());
        let mut terms_var = Vec::new();
        for (k, (c, _)) in leaves.iter().enumerate() {
            terms_mean.push(tape.scale(parts[k].mean, *c)?);
            terms_var.push(tape.scale(parts[k].variance, c * c)?);
        }
        for j in 0..leaves.len() {
            for k in (j + 1)..leaves.len() {
                let cov = cross_cov(tape, belief, &leaves[j].1, parts[j].mean, &leaves[k].1, parts[k].mean)?;
                terms_var.push(tape.scale(cov, 2.0 * leaves[j].0 * leaves[k].0)?);
            }
        }
        let mean = sum_scalars(tape, &terms_mean)?;
        let variance = sum_scalars(tape, &terms_var)?;
        Ok(RewardMoments { mean, variance })
    }
}

/// `cov(r_j, r_k)` under the belief, given their means.
fn cross_cov(tape: &mut Tape, belief: &Belief, a: &Leaf<'_>, ea: Var, b: &Leaf<'_>, eb: Var) -> Result<Var> {
    let prod = match (a, b) {
        (Leaf::Exp(x), Leaf::Exp(y)) => {
            gauss_exp(tape, belief.mean, belief.cov, &[x.component(), y.component()], None)?
        }
        (Leaf::Lin(l), Leaf::Exp(e)) | (Leaf::Exp(e), Leaf::Lin(l)) => gauss_exp(
            tape,
            belief.mean,
            belief.cov,
            &[e.component()],
            Some((l.weights(), 0.0)),
        )?,
        (Leaf::Lin(x), Leaf::Lin(y)) => {
            // cov = x^T S y directly.
            let xw = x.column(tape)?;
            let yw = y.column(tape)?;
            let sy = tape.matmul(belief.cov, yw)?;
            return Ok(tape.matmul_tn(xw, sy)?);
        }
    };
    let ee = tape.mul(ea, eb)?;
    Ok(tape.sub(prod, ee)?)
}

fn sum_scalars(tape: &mut Tape, terms: &[Var]) -> Result<Var> {
    if terms.len() == 1 {
        return Ok(terms[0]);
    }
    let row = tape.hcat(terms)?;
    Ok(tape.sum(row)?)
}

/// The file form of a [`Reward`] (nested lists, as the reference files).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RewardConfig {
    /// [`ExponentialReward`]: `target` (`D`) and `weight` (`D x D`, row by row).
    Exponential {
        /// The target `t`.
        target: Vec<f64>,
        /// The weight `W`, rows.
        weight: Vec<Vec<f64>>,
    },
    /// [`LinearReward`]: the weights `w`.
    Linear {
        /// The weights.
        weights: Vec<f64>,
    },
    /// [`Reward::Sum`]: weighted terms.
    Sum {
        /// `(c_k, r_k)` pairs.
        terms: Vec<WeightedRewardConfig>,
    },
}

/// One term `c r` of a [`RewardConfig::Sum`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightedRewardConfig {
    /// The coefficient `c`.
    pub coefficient: f64,
    /// The reward.
    pub reward: RewardConfig,
}

impl RewardConfig {
    /// Builds and validates the reward.
    pub fn build(&self) -> Result<Reward> {
        Ok(match self {
            RewardConfig::Exponential { target, weight } => {
                let d = target.len();
                if weight.len() != d || weight.iter().any(|r| r.len() != d) {
                    return Err(UtError::InvalidConfig {
                        name: "reward weight",
                        reason: format!("need {d} rows of {d} values"),
                    });
                }
                let w = Mat::from_fn(d, d, |i, j| weight[i][j]);
                Reward::Exponential(ExponentialReward::new(target, w.as_ref())?)
            }
            RewardConfig::Linear { weights } => Reward::Linear(LinearReward::new(weights)?),
            RewardConfig::Sum { terms } => Reward::Sum(
                terms
                    .iter()
                    .map(|t| Ok((t.coefficient, t.reward.build()?)))
                    .collect::<Result<_>>()?,
            ),
        })
    }
}
