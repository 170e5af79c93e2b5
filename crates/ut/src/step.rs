//! The one-step DKL-PILCO propagation of maths.md section 4.1: the belief over
//! the state goes through the policy and the learned dynamics by unscented
//! transforms.
//!
//! # Schemes
//!
//! [`Scheme::TwoStage`] (the default, corrected thesis Algorithm 3):
//!
//! ```text
//! 1. sigma points of N(m, S) (2D + 1), u_i = pi(chi_i):   m_u, S_u, C_xu = cov(x, u)
//! 2. m~ = [m, m_u],   S~ = [[S, C_xu], [C_xu^T, S_u]]
//! 3. sigma points of N(m~, S~) (2E + 1), mu_i = m(chi~_i), v_i = v(chi~_i):
//!    m_D  = sum Wm_i mu_i
//!    S_D  = sum Wc_i (mu_i - m_D)(mu_i - m_D)^T + diag(sum Wm_i v_i)   (if model_variance)
//!    C_xD = sum Wc_i (chi~_i - m~)(mu_i - m_D)^T                        (E x D)
//! 4. m' = m + m_D,   S' = sym(S + S_D + C + C^T),   C = rows 1..D of C_xD
//! ```
//!
//! [`Scheme::SingleStage`]: one transform of `N(m, S)` through
//! `g(x) = x + mu([x, pi(x)])`, plus `diag(sum Wm_i v_i)`; it avoids the
//! intermediate Gaussian approximation of `(x, u)`. It uses the model-stage
//! parameters.
//!
//! [`Scheme::ThesisAlgorithm3`]: the thesis's equations (3-24) to (3-26)
//! exactly as printed, for the reproduction study only: the off-diagonal
//! block of `S~` is `S C_xu`, the update is
//! `S' = S + S_D + [S, S C_xu] C_xD + ([S, S C_xu] C_xD)^T`, and there is no
//! model-variance term. With `C_xu` and `C_xD` computed as covariances (as
//! the thesis's own (3-22) and (3-25) do) this double-counts `S`; maths.md 4.1
//! explains why. It must be chosen explicitly and requires
//! `model_variance = false`.
//!
//! # The closures
//!
//! The step knows nothing of policies or models. The policy is a
//! [`PolicyFn`]: sigma points of states (`n x D`, one a row) to actions
//! (`n x F`); squashing (`u = a_max tanh(u~ / a_max)`, maths.md (3-21)) is the
//! policy's job. The model is a [`ModelFn`]: inputs `[x, u]` (`n x E`) to a
//! [`Prediction`] of the state difference, means `n x D` and variances
//! `n x D` (the latent-function variance of each output, one independent
//! model per output). Both record their work on the tape, so gradients flow
//! to every parameter they hold as tape variables.
//!
//! # Singular joint covariances
//!
//! The joint `S~` of the two-stage schemes is the weighted covariance of the
//! `2D + 1` points `[chi_i, pi(chi_i)]`, whose weighted deviations sum to
//! zero: its rank is at most `2D` (at most `2D - 1` with the default
//! `alpha = 1, kappa = 0`, whose centre weight is 0). When `F >= D`
//! (`F > D` with `kappa > 0`) `S~` is therefore singular and its Cholesky
//! factor comes from the jitter ladder of maths.md section 2 (about `1e-8`
//! relative); the step still works, but that point is where the jitter, a
//! constant shift, makes the gradient approximate. Mountain car (`D = 2,
//! F = 1`), cart-pole and the swimmer are not affected; for `F >= D` the
//! single-stage scheme avoids the joint Gaussian altogether.
//!
//! # Parameters of the two stages
//!
//! `policy_ut` and `model_ut` are the thesis's `[alpha2, beta2, kappa2]`
//! (policy) and `[alpha1, beta1, kappa1]` (DKL model) of Algorithm 3, line 1.

use ad_core::{Tape, Var};
use serde::{Deserialize, Serialize};

use crate::belief::{Belief, Propagate, Step};
use crate::error::{Result, UtError};
use crate::ops::sym_sum;
use crate::sigma::{PointDraw, PointSet, SigmaPoints, UtParams};
use crate::transform::check_outputs;

/// Which form of the propagation step (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// Policy stage, then model stage on the joint Gaussian (maths.md 4.1).
    #[default]
    TwoStage,
    /// One transform through `x + mu([x, pi(x)])`.
    SingleStage,
    /// The thesis's uncorrected equations (3-24) to (3-26), for the
    /// reproduction study only.
    ThesisAlgorithm3,
}

/// Settings of one UT propagation step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StepConfig {
    /// The form of the step (default [`Scheme::TwoStage`]).
    pub scheme: Scheme,
    /// UT parameters of the policy stage (thesis `[alpha2, beta2, kappa2]`),
    /// default `(1, 0, 0)`.
    pub policy_ut: UtParams,
    /// UT parameters of the model stage (thesis `[alpha1, beta1, kappa1]`),
    /// default `(1, 0, 0)`. The single-stage scheme uses these.
    pub model_ut: UtParams,
    /// The points of the model stage (and of the single-stage scheme):
    /// default [`PointSet::Unscented`] with `model_ut`;
    /// [`PointSet::GaussHermite`] replaces them by a denser rule.
    pub model_points: PointSet,
    /// Add `diag(sum_i Wm_i v_i)`, the expected model variance (law of total
    /// variance), to the predicted covariance. Default `true`; `false`
    /// reproduces the thesis (3-25).
    pub model_variance: bool,
}

impl Default for StepConfig {
    fn default() -> Self {
        Self {
            scheme: Scheme::TwoStage,
            policy_ut: UtParams::default(),
            model_ut: UtParams::default(),
            model_points: PointSet::Unscented,
            model_variance: true,
        }
    }
}

impl StepConfig {
    /// The thesis's Algorithm 3 as printed (uncorrected, no model variance),
    /// for the reproduction study.
    pub fn thesis_algorithm3() -> Self {
        Self {
            scheme: Scheme::ThesisAlgorithm3,
            model_variance: false,
            ..Self::default()
        }
    }

    /// Checks the parameters (the dimension-dependent checks happen when the
    /// sigma points are drawn).
    pub fn validate(&self) -> Result<()> {
        self.policy_ut.validate("policy")?;
        self.model_ut.validate("model")?;
        self.model_points.validate("model")?;
        if self.scheme == Scheme::ThesisAlgorithm3 && self.model_points != PointSet::Unscented {
            return Err(UtError::InvalidConfig {
                name: "model_points",
                reason:
                    "the thesis_algorithm3 scheme is the unscented transform as printed: keep model_points unscented"
                        .into(),
            });
        }
        if self.scheme == Scheme::ThesisAlgorithm3 && self.model_variance {
            return Err(UtError::InvalidConfig {
                name: "model_variance",
                reason: "the thesis_algorithm3 scheme has no model-variance term: set model_variance = false".into(),
            });
        }
        Ok(())
    }
}

/// What a model returns for a batch of inputs (one a row).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Prediction {
    /// Predictive means of the state difference, `n x D`.
    pub mean: Var,
    /// Predictive (latent) variances, `n x D`; may be `None` when the step
    /// did not ask for them.
    pub variance: Option<Var>,
}

/// A policy on the tape: states `n x D` (one a row) to actions `n x F`.
///
/// Implemented by every `Fn(&mut Tape, Var) -> Result<Var>`.
pub trait PolicyFn {
    /// The actions for the states in the rows of `states`.
    fn actions(&self, tape: &mut Tape, states: Var) -> Result<Var>;
}

impl<F> PolicyFn for F
where
    F: Fn(&mut Tape, Var) -> Result<Var>,
{
    fn actions(&self, tape: &mut Tape, states: Var) -> Result<Var> {
        self(tape, states)
    }
}

/// A dynamics model on the tape: inputs `[x, u]` (`n x E`, one a row) to the
/// predicted state difference.
///
/// Implemented by every `Fn(&mut Tape, Var, bool) -> Result<Prediction>`;
/// the flag says whether the step will use the variance (a model may skip
/// computing it when it is `false`).
pub trait ModelFn {
    /// Predictions for the inputs in the rows of `inputs`.
    fn predict(&self, tape: &mut Tape, inputs: Var, want_variance: bool) -> Result<Prediction>;
}

impl<F> ModelFn for F
where
    F: Fn(&mut Tape, Var, bool) -> Result<Prediction>,
{
    fn predict(&self, tape: &mut Tape, inputs: Var, want_variance: bool) -> Result<Prediction> {
        self(tape, inputs, want_variance)
    }
}

/// Everything one step computed, for diagnostics and tests.
#[derive(Debug, Clone)]
pub struct StepDetail {
    /// The successor belief `N(m', S')`.
    pub next: Belief,
    /// Policy stage: `m_u` (`1 x F`); for the single stage, the weighted
    /// mean of the actions at its points.
    pub action_mean: Option<Var>,
    /// Policy stage: `S_u` (`F x F`); for the single stage, from its points.
    pub action_cov: Option<Var>,
    /// Policy stage: `C_xu = cov(x, u)` (`D x F`).
    pub c_xu: Option<Var>,
    /// The joint input belief `N(m~, S~)` (two-stage schemes).
    pub joint: Option<Belief>,
    /// `m_D` (`1 x D`); for the single stage, `m' - m`.
    pub delta_mean: Var,
    /// `S_D` (`D x D`), including the model variance when on; for the single
    /// stage, absent.
    pub delta_cov: Option<Var>,
    /// `C_xD = cov(x~, Delta)` (`E x D`, two-stage schemes).
    pub c_xdelta: Option<Var>,
}

impl StepDetail {
    /// The successor and the action's moments (when the scheme formed
    /// them) as a [`Step`].
    pub fn into_step(self) -> Step {
        let action = self
            .action_mean
            .zip(self.action_cov)
            .map(|(mean, cov)| Belief { mean, cov });
        Step {
            next: self.next,
            action,
        }
    }
}

fn prediction_parts(
    tape: &Tape,
    pred: Prediction,
    count: usize,
    dim: usize,
    want_variance: bool,
) -> Result<(Var, Option<Var>)> {
    let c = check_outputs(tape, pred.mean, count, "model mean")?;
    if c != dim {
        return Err(UtError::Shape {
            what: "model mean",
            expected: format!("{dim} columns (one per state dimension)"),
            got: (count, c),
        });
    }
    if !want_variance {
        return Ok((pred.mean, None));
    }
    let v = pred.variance.ok_or(UtError::MissingVariance)?;
    let s = tape.shape(v)?;
    if s != (count, dim) {
        return Err(UtError::Shape {
            what: "model variance",
            expected: format!("{count} x {dim}"),
            got: s,
        });
    }
    Ok((pred.mean, Some(v)))
}

/// One UT propagation step of `belief` (module docs for the schemes).
pub fn ut_step<P, M>(tape: &mut Tape, belief: &Belief, config: &StepConfig, policy: &P, model: &M) -> Result<StepDetail>
where
    P: PolicyFn + ?Sized,
    M: ModelFn + ?Sized,
{
    ut_step_turned(tape, belief, config, policy, model, None)
}

/// [`ut_step`] with the model stage's points (the single stage's, which
/// are the model's) drawn by `draw` ([`SigmaPoints::of_set`]: a rotation
/// `N x N`, or for [`PointSet::RandomSymmetric`] the `pairs x N` draws of
/// `N(0, I)`, for the stage's `N` dimensions, `E = D + F` for the
/// two-stage model stage, `D` for the single stage); the policy stage's
/// points are fixed.
pub fn ut_step_turned<P, M>(
    tape: &mut Tape,
    belief: &Belief,
    config: &StepConfig,
    policy: &P,
    model: &M,
    draw: Option<PointDraw<'_>>,
) -> Result<StepDetail>
where
    P: PolicyFn + ?Sized,
    M: ModelFn + ?Sized,
{
    config.validate()?;
    let d = belief.dim(tape)?;
    let want_variance = config.model_variance;
    if config.scheme == Scheme::SingleStage {
        let sp = SigmaPoints::of_set(
            tape,
            belief.mean,
            belief.cov,
            &config.model_points,
            &config.model_ut,
            draw,
            "model",
        )?;
        let u = policy.actions(tape, sp.points)?;
        check_outputs(tape, u, sp.count(), "policy actions")?;
        // The action belief from the same points (the objective's action
        // cost): no second set of points the policy could be fitted to.
        let m_u = sp.weighted_mean(tape, u)?;
        let s_u = sp.covariance(tape, u, m_u)?;
        let xu = tape.hcat(&[sp.points, u])?;
        let pred = model.predict(tape, xu, want_variance)?;
        let (mu, v) = prediction_parts(tape, pred, sp.count(), d, want_variance)?;
        let y = tape.add(sp.points, mu)?;
        let m_next = sp.weighted_mean(tape, y)?;
        let s_y = sp.covariance(tape, y, m_next)?;
        let s_next = match v {
            Some(v) => {
                let vbar = sp.weighted_mean(tape, v)?;
                let dv = tape.diag_mat(vbar)?;
                sym_sum(tape, &[(s_y, 1.0), (dv, 1.0)])?
            }
            None => s_y,
        };
        let delta_mean = tape.sub(m_next, belief.mean)?;
        return Ok(StepDetail {
            next: Belief {
                mean: m_next,
                cov: s_next,
            },
            action_mean: Some(m_u),
            action_cov: Some(s_u),
            c_xu: None,
            joint: None,
            delta_mean,
            delta_cov: None,
            c_xdelta: None,
        });
    }

    let thesis = config.scheme == Scheme::ThesisAlgorithm3;
    // 1. Policy stage.
    let sp1 = SigmaPoints::new(tape, belief.mean, belief.cov, &config.policy_ut, "policy")?;
    let u = policy.actions(tape, sp1.points)?;
    check_outputs(tape, u, sp1.count(), "policy actions")?;
    let m_u = sp1.weighted_mean(tape, u)?;
    let s_u = sp1.covariance(tape, u, m_u)?;
    let c_xu = sp1.cross_covariance(tape, u, m_u)?;
    // 2. Joint Gaussian of (x, u).
    let off = if thesis { tape.matmul(belief.cov, c_xu)? } else { c_xu };
    let off_t = tape.transpose(off)?;
    let top = tape.hcat(&[belief.cov, off])?;
    let bottom = tape.hcat(&[off_t, s_u])?;
    let s_joint = tape.vcat(&[top, bottom])?;
    let m_joint = tape.hcat(&[belief.mean, m_u])?;
    let joint = Belief {
        mean: m_joint,
        cov: s_joint,
    };
    let mut detail = model_stage_inner(tape, belief, &joint, config, model, draw, thesis.then_some(top))?;
    detail.action_mean = Some(m_u);
    detail.action_cov = Some(s_u);
    detail.c_xu = Some(c_xu);
    Ok(detail)
}

/// The model stage of the corrected two-stage step (maths.md 4.1, items 3 and
/// 4) from a joint belief `N(m~, S~)` over `(x, u)` (`E = D + F`
/// dimensions, `x` first) however its policy stage was computed, e.g. by
/// exact moments of the policy: sigma points of the joint through the
/// model, then `m' = m + m_D`, `S' = sym(S + S_D + C + C^T)` with `C` the
/// top `D` rows of `C_xD`. `belief` is the state belief the joint extends.
/// `draw` turns or draws the sigma points ([`SigmaPoints::of_set`]). The action
/// fields of the returned detail are `None`.
pub fn model_stage<M>(
    tape: &mut Tape,
    belief: &Belief,
    joint: &Belief,
    config: &StepConfig,
    model: &M,
    draw: Option<PointDraw<'_>>,
) -> Result<StepDetail>
where
    M: ModelFn + ?Sized,
{
    config.validate()?;
    let d = belief.dim(tape)?;
    let e = joint.dim(tape)?;
    if e <= d {
        return Err(UtError::Shape {
            what: "joint state-action belief",
            expected: format!("more than {d} dimensions (the state's, then the actions)"),
            got: (1, e),
        });
    }
    model_stage_inner(tape, belief, joint, config, model, draw, None)
}

/// The moments of the model's output `Delta` (`dim` columns) at a Gaussian
/// input `N(m~, S~)` by the unscented transform with the model-stage
/// parameters (maths.md 4.1 item 3).
#[derive(Debug, Clone, Copy)]
pub struct ModelMoments {
    /// `m_D` (`1 x dim`).
    pub mean: Var,
    /// `S_D` (`dim x dim`), with the model variance `diag(sum Wm v)` when
    /// [`StepConfig::model_variance`] is on.
    pub cov: Var,
    /// `cov(x~, Delta)` (`E x dim`).
    pub cross: Var,
}

/// [`ModelMoments`] of `model` at `input`: sigma points of `input` (turned
/// or drawn by `draw` when given, [`SigmaPoints::of_set`]), the model's means
/// (and variances) at them, their weighted moments.
pub fn model_moments<M>(
    tape: &mut Tape,
    input: &Belief,
    dim: usize,
    config: &StepConfig,
    model: &M,
    draw: Option<PointDraw<'_>>,
) -> Result<ModelMoments>
where
    M: ModelFn + ?Sized,
{
    let want_variance = config.model_variance;
    let sp = SigmaPoints::of_set(
        tape,
        input.mean,
        input.cov,
        &config.model_points,
        &config.model_ut,
        draw,
        "model",
    )?;
    let pred = model.predict(tape, sp.points, want_variance)?;
    let (mu, v) = prediction_parts(tape, pred, sp.count(), dim, want_variance)?;
    let mean = sp.weighted_mean(tape, mu)?;
    let s_mu = sp.covariance(tape, mu, mean)?;
    let cov = match v {
        Some(v) => {
            let vbar = sp.weighted_mean(tape, v)?;
            let dv = tape.diag_mat(vbar)?;
            sym_sum(tape, &[(s_mu, 1.0), (dv, 1.0)])?
        }
        None => s_mu,
    };
    let cross = sp.cross_covariance(tape, mu, mean)?;
    Ok(ModelMoments { mean, cov, cross })
}

/// Items 3 and 4 of the two-stage step; `thesis_top = Some([S, S C_xu])`
/// multiplies the cross term as the uncorrected Algorithm 3 does.
fn model_stage_inner<M>(
    tape: &mut Tape,
    belief: &Belief,
    joint: &Belief,
    config: &StepConfig,
    model: &M,
    draw: Option<PointDraw<'_>>,
    thesis_top: Option<Var>,
) -> Result<StepDetail>
where
    M: ModelFn + ?Sized,
{
    let d = belief.dim(tape)?;
    let ModelMoments {
        mean: m_d,
        cov: s_d,
        cross: c_xd,
    } = model_moments(tape, joint, d, config, model, draw)?;
    // 4. Successor state.
    let m_next = tape.add(belief.mean, m_d)?;
    let c = match thesis_top {
        Some(top) => tape.matmul(top, c_xd)?,
        None => tape.rows(c_xd, 0, d)?,
    };
    let s_next = sym_sum(tape, &[(belief.cov, 1.0), (s_d, 1.0), (c, 2.0)])?;
    Ok(StepDetail {
        next: Belief {
            mean: m_next,
            cov: s_next,
        },
        action_mean: None,
        action_cov: None,
        c_xu: None,
        joint: Some(*joint),
        delta_mean: m_d,
        delta_cov: Some(s_d),
        c_xdelta: Some(c_xd),
    })
}

/// The UT propagator: a [`StepConfig`], a policy closure and a model closure.
///
/// ```
/// use ad_core::Tape;
/// use ut::{Belief, Prediction, Propagate, StepConfig, UtPropagator};
///
/// let mut tape = Tape::new();
/// let gain = tape.param(faer::mat![[-0.5], [0.1]]); // u = x K
/// let step = UtPropagator::new(
///     StepConfig::default(),
///     move |t: &mut Tape, x| Ok(t.matmul(x, gain)?),
///     // Delta = 0.1 * [x, u] B with a small constant variance.
///     |t: &mut Tape, xu, _want_var: bool| {
///         let b = t.constant(faer::mat![[0.0, 0.1], [0.0, 0.0], [0.0, 0.1]]);
///         let mean = t.matmul(xu, b)?;
///         let zero = t.scale(mean, 0.0)?;
///         let variance = Some(t.shift(zero, 1e-4)?);
///         Ok(Prediction { mean, variance })
///     },
/// );
/// let b0 = Belief::constant(&mut tape, faer::mat![[1.0, 0.0]].as_ref(), faer::mat![[0.01, 0.0], [0.0, 0.01]].as_ref())?;
/// let b1 = step.propagate(&mut tape, &b0)?;
/// assert_eq!(tape.shape(b1.cov)?, (2, 2));
/// # Ok::<(), ut::UtError>(())
/// ```
#[derive(Debug, Clone)]
pub struct UtPropagator<P, M> {
    /// The settings.
    pub config: StepConfig,
    /// The policy closure.
    pub policy: P,
    /// The model closure.
    pub model: M,
}

impl<P: PolicyFn, M: ModelFn> UtPropagator<P, M> {
    /// A propagator from its parts.
    pub fn new(config: StepConfig, policy: P, model: M) -> Self {
        Self { config, policy, model }
    }

    /// One step with all intermediate quantities.
    pub fn step_detail(&self, tape: &mut Tape, belief: &Belief) -> Result<StepDetail> {
        ut_step(tape, belief, &self.config, &self.policy, &self.model)
    }
}

impl<P: PolicyFn, M: ModelFn> Propagate for UtPropagator<P, M> {
    type Error = UtError;

    fn step(&self, tape: &mut Tape, belief: &Belief, _t: usize) -> Result<Step> {
        Ok(self.step_detail(tape, belief)?.into_step())
    }
}

/// `u = a_max tanh(u~ / a_max)` per column (maths.md (3-21)), for policy
/// closures: `a_max` is a `1 x F` row of positive limits (a constant).
pub fn tanh_squash(tape: &mut Tape, raw: Var, a_max: Var) -> Result<Var> {
    let z = tape.div(raw, a_max)?;
    let t = tape.tanh(z)?;
    Ok(tape.mul(t, a_max)?)
}
