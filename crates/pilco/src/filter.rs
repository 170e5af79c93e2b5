//! A state estimator for acting on noisy observations: the learned dynamics
//! model's prediction and the observation combined by a Kalman update, the
//! policy acting on the filtered mean.
//!
//! PILCO plans on the belief it predicts but, run as the thesis runs it,
//! acts on whatever it observes, so observation noise reaches the actions
//! unfiltered (thesis section 4-2-1, (4-3)). The filter keeps a Gaussian
//! belief `N(m, P)` over the state:
//!
//! ```text
//! predict:  x_{t+1} = x_t + Delta(z(x_t), u_t)    by the unscented transform of N(m, P)
//!           through the model's mean, plus the expected predictive variance
//!           with the likelihood noise (the process noise)
//! update:   S = P + R,   K = P S^-1,   m += K (y - m),   P -= K P    (symmetrised)
//! ```
//!
//! with `R` the observation-noise covariance the user states (diagonal:
//! uniform noise `U[-s, s]` has variance `s^2 / 3`, [`uniform_noise_variance`]).
//! Every factorisation of `S` goes through the jitter policy of maths.md section
//! 2; the innovation of an angle coordinate is wrapped into `[-pi, pi]`.
//! The update is the best linear one for any noise with that covariance;
//! for uniform noise it is not the exact posterior.

use ad_core::linalg::{Scratch, cholesky_into, cholesky_solve_in_place};
use ad_core::{JitterPolicy, Mat, Tape};
use faer::Par;
use gp::VarianceKind;
use policies::{AnyPolicy, Policy};

use crate::config::RunConfig;
use crate::error::{PilcoError, Result};
use crate::features::Features;
use crate::model::DynamicsModel;

/// The variance of uniform noise `U[-half_width, half_width]`.
pub fn uniform_noise_variance(half_width: f64) -> f64 {
    half_width * half_width / 3.0
}

/// A Gaussian belief over the state, predicted by a learned model and
/// corrected by observations.
///
/// The tape of the prediction and the matrices of the update are kept
/// between decisions, so a step allocates nothing once the first has run.
#[derive(Debug)]
pub struct BeliefFilter<'a> {
    model: &'a DynamicsModel,
    features: &'a Features,
    observation_variance: Vec<f64>,
    initial_mean: Vec<f64>,
    initial_cov: Mat<f64>,
    mean: Vec<f64>,
    cov: Mat<f64>,
    params: ut::UtParams,
    jitter: JitterPolicy,
    work: Workspace,
}

/// Buffers reused from step to step.
#[derive(Debug)]
struct Workspace {
    tape: Tape,
    /// The action repeated once per sigma point, row-major.
    actions: Vec<f64>,
    /// `y - m`.
    innovation: Vec<f64>,
    /// `S = P + R`, then `K P`.
    s: Mat<f64>,
    /// The Cholesky factor of `S`.
    l: Mat<f64>,
    /// `K^T = S^-1 P`.
    kt: Mat<f64>,
    scratch: Scratch,
}

impl<'a> BeliefFilter<'a> {
    /// A filter starting from `N(initial_mean, initial_cov)` (raw state
    /// coordinates, as the planner's initial belief), with independent
    /// observation noise of variance `observation_variance[k]` on state
    /// coordinate `k`.
    ///
    /// Errors ([`PilcoError::Filter`]) name the offending input: lengths
    /// that differ from the state dimension, a non-square or asymmetric
    /// covariance, non-finite values, negative variances.
    pub fn new(
        model: &'a DynamicsModel,
        features: &'a Features,
        initial_mean: &[f64],
        initial_cov: &[Vec<f64>],
        observation_variance: &[f64],
    ) -> Result<Self> {
        let d = features.state_dim();
        let fail = |message: String| Err(PilcoError::Filter { message });
        if initial_mean.len() != d {
            return fail(format!(
                "the initial mean has {} entries; the state has {d}",
                initial_mean.len()
            ));
        }
        if let Some(k) = initial_mean.iter().position(|v| !v.is_finite()) {
            return fail(format!("initial mean entry {k} is {}", initial_mean[k]));
        }
        if initial_cov.len() != d || initial_cov.iter().any(|r| r.len() != d) {
            return fail(format!("the initial covariance must be {d} x {d}"));
        }
        for i in 0..d {
            for j in 0..d {
                let v = initial_cov[i][j];
                if !v.is_finite() {
                    return fail(format!("initial covariance entry ({i}, {j}) is {v}"));
                }
                if (v - initial_cov[j][i]).abs() > 1e-12 * (1.0 + v.abs()) {
                    return fail(format!("the initial covariance is not symmetric at ({i}, {j})"));
                }
            }
            if initial_cov[i][i] < 0.0 {
                return fail(format!("initial covariance entry ({i}, {i}) is negative"));
            }
        }
        if observation_variance.len() != d {
            return fail(format!(
                "{} observation-noise variances for a state of dimension {d}",
                observation_variance.len()
            ));
        }
        if let Some(k) = observation_variance.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return fail(format!(
                "observation-noise variance {k} is {}; it must be finite and non-negative",
                observation_variance[k]
            ));
        }
        let initial_cov = Mat::from_fn(d, d, |i, j| initial_cov[i][j]);
        Ok(Self {
            model,
            features,
            observation_variance: observation_variance.to_vec(),
            mean: initial_mean.to_vec(),
            cov: initial_cov.clone(),
            initial_mean: initial_mean.to_vec(),
            initial_cov,
            params: ut::UtParams::default(),
            jitter: JitterPolicy::default(),
            work: Workspace {
                tape: Tape::new(),
                actions: Vec::new(),
                innovation: Vec::with_capacity(d),
                s: Mat::zeros(d, d),
                l: Mat::zeros(d, d),
                kt: Mat::zeros(d, d),
                scratch: Scratch::default(),
            },
        })
    }

    /// The filter for running a policy under `config`: the initial belief is
    /// the planner's, except that a coordinate the environment's
    /// `initial_state` range draws (low < high, or a point other than the
    /// planner's mean) gets that uniform range's mean and variance
    /// (uncorrelated with the others); the observation-noise variance on
    /// coordinate `k` is that of the environment's `observation_noise`
    /// times its weight `observation_noise_weights[k]` (1 when not given;
    /// uniform, [`uniform_noise_variance`]).
    pub fn for_config(model: &'a DynamicsModel, features: &'a Features, config: &RunConfig) -> Result<Self> {
        let mut mean = config.planning.initial_mean.clone();
        let mut cov = config.planning.initial_cov.clone();
        if let Some(r) = &config.env.disturbances.initial_state {
            for k in 0..mean.len().min(r.low.len()).min(r.high.len()) {
                if r.low[k] != r.high[k] || r.low[k] != mean[k] {
                    mean[k] = 0.5 * (r.low[k] + r.high[k]);
                    for row in cov.iter_mut() {
                        if let Some(c) = row.get_mut(k) {
                            *c = 0.0;
                        }
                    }
                    if let Some(row) = cov.get_mut(k) {
                        row.fill(0.0);
                        if let Some(c) = row.get_mut(k) {
                            *c = (r.high[k] - r.low[k]).powi(2) / 12.0;
                        }
                    }
                }
            }
        }
        let d = &config.env.disturbances;
        let noise: Vec<f64> = (0..mean.len())
            .map(|k| {
                let weight = d.observation_noise_weights.as_ref().and_then(|w| w.get(k)).copied();
                uniform_noise_variance(weight.unwrap_or(1.0) * d.observation_noise)
            })
            .collect();
        Self::new(model, features, &mean, &cov, &noise)
    }

    /// Back to the initial belief (a new episode).
    pub fn reset(&mut self) {
        self.mean.clone_from(&self.initial_mean);
        self.cov.clone_from(&self.initial_cov);
    }

    /// The current mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The current covariance.
    pub fn cov(&self) -> &Mat<f64> {
        &self.cov
    }

    /// Moves the belief one decision on under `action`: the unscented
    /// transform of the belief through `x -> x + Delta([z(x), u])` (the
    /// model's mean) plus the sigma-point average of the model's predictive
    /// variance with its likelihood noise (the process noise) on the
    /// diagonal.
    pub fn predict(&mut self, action: &[f64]) -> Result<()> {
        let d = self.features.state_dim();
        if let Some(k) = action.iter().position(|a| !a.is_finite()) {
            return Err(PilcoError::Filter {
                message: format!("action entry {k} is {}", action[k]),
            });
        }
        if (0..d).all(|k| self.cov[(k, k)] == 0.0) {
            // A point belief (an exact observation): its sigma points would
            // all coincide, so the model is evaluated at the mean alone.
            return self.predict_point(action);
        }
        let mut tape = std::mem::take(&mut self.work.tape);
        tape.clear();
        let result = self.predict_with(&mut tape, action);
        self.work.tape = tape;
        result?;
        self.check("prediction")
    }

    /// The unscented prediction on `tape` (cleared by the caller).
    fn predict_with(&mut self, tape: &mut Tape, action: &[f64]) -> Result<()> {
        let d = self.features.state_dim();
        let n = 2 * d + 1;
        let actions = &mut self.work.actions;
        actions.clear();
        for _ in 0..n {
            actions.extend_from_slice(action);
        }
        let m = tape.constant_slice(1, d, &self.mean)?;
        let p = tape.constant_ref(self.cov.as_ref());
        let u = tape.constant_slice(n, action.len(), actions)?;
        let (model, features) = (self.model, self.features);
        let tr = ut::unscented_transform(tape, m, p, &self.params, |t, x| {
            let z = features.on_tape(t, x)?;
            let input = t.hcat(&[z, u])?;
            let delta = model.predict_variance_on_tape(t, input, VarianceKind::Noisy)?;
            let next = t.add(x, delta.mean)?;
            let variance = delta.variance.ok_or_else(|| {
                ut::UtError::external(
                    "filter",
                    PilcoError::Filter {
                        message: "the model gave no variance".into(),
                    },
                )
            })?;
            Ok(t.hcat(&[next, variance])?)
        })?;
        let mean = tape.value(tr.mean)?;
        let cov = tape.value(tr.cov)?;
        for j in 0..d {
            self.mean[j] = mean[(0, j)];
        }
        for j in 0..d {
            for i in 0..d {
                let noise = if i == j { mean[(0, d + i)].max(0.0) } else { 0.0 };
                self.cov[(i, j)] = 0.5 * (cov[(i, j)] + cov[(j, i)]) + noise;
            }
        }
        Ok(())
    }

    /// [`predict`](Self::predict) from a point belief: the next state's
    /// mean and the model's predictive variance there.
    fn predict_point(&mut self, action: &[f64]) -> Result<()> {
        let d = self.features.state_dim();
        let mut z = Vec::with_capacity(self.features.dim() + action.len());
        self.features.apply(&self.mean, &mut z);
        z.extend_from_slice(action);
        let tape = &mut self.work.tape;
        tape.clear();
        let input = tape.constant_slice(1, z.len(), &z)?;
        let delta = self.model.predict_variance_on_tape(tape, input, VarianceKind::Noisy)?;
        let step = tape.value(delta.mean)?;
        for j in 0..d {
            self.mean[j] += step[(0, j)];
        }
        let variance = match delta.variance {
            Some(v) => Some(tape.value(v)?),
            None => None,
        };
        for j in 0..d {
            for i in 0..d {
                self.cov[(i, j)] = match (&variance, i == j) {
                    (Some(v), true) => v[(0, i)].max(0.0),
                    _ => 0.0,
                };
            }
        }
        self.check("prediction")
    }

    /// Corrects the belief by an observation `y = x + e`, `e` of the
    /// configured variances.
    pub fn update(&mut self, observation: &[f64]) -> Result<()> {
        let d = self.features.state_dim();
        if observation.len() != d {
            return Err(PilcoError::Filter {
                message: format!("the observation has {} entries; the state has {d}", observation.len()),
            });
        }
        if let Some(k) = observation.iter().position(|v| !v.is_finite()) {
            return Err(PilcoError::Filter {
                message: format!("observation entry {k} is {}", observation[k]),
            });
        }
        let w = &mut self.work;
        w.innovation.clear();
        w.innovation
            .extend(observation.iter().zip(&self.mean).map(|(y, m)| y - m));
        for &a in self.features.angles() {
            w.innovation[a] = wrap_angle(w.innovation[a]);
        }
        // S = P + R; K = P S^-1 by a solve against S (S and P symmetric):
        // K^T = S^-1 P.
        for j in 0..d {
            for i in 0..d {
                w.s[(i, j)] = self.cov[(i, j)] + if i == j { self.observation_variance[i] } else { 0.0 };
            }
        }
        cholesky_into(
            &mut w.l,
            w.s.as_ref(),
            &self.jitter,
            &mut w.scratch,
            Par::Seq,
            "filter update",
        )?;
        w.kt.copy_from(&self.cov);
        cholesky_solve_in_place(w.l.as_ref(), w.kt.as_mut(), Par::Seq);
        for i in 0..d {
            self.mean[i] += (0..d).map(|j| w.kt[(j, i)] * w.innovation[j]).sum::<f64>();
        }
        // P - K P = P - P S^-1 P, symmetrised (S's buffer holds K P).
        for j in 0..d {
            for i in 0..d {
                w.s[(i, j)] = (0..d).map(|k| w.kt[(k, i)] * self.cov[(k, j)]).sum::<f64>();
            }
        }
        for j in 0..d {
            for i in 0..d {
                let v = self.cov[(i, j)] - 0.5 * (w.s[(i, j)] + w.s[(j, i)]);
                self.cov[(i, j)] = if i == j { v.max(0.0) } else { v };
            }
        }
        self.check("update")
    }

    fn check(&self, stage: &str) -> Result<()> {
        if self
            .mean
            .iter()
            .chain(self.cov.col_iter().flat_map(|c| c.iter()))
            .any(|v| !v.is_finite())
        {
            return Err(PilcoError::Filter {
                message: format!("the belief became non-finite in the {stage}"),
            });
        }
        Ok(())
    }
}

/// `a` wrapped into `[-pi, pi]`.
fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    a - two_pi * ((a + std::f64::consts::PI) / two_pi).floor()
}

/// [`run_policy_on`](crate::run_policy_on) with the policy acting on the
/// filtered mean instead of the observation: before each decision the
/// filter predicts under the previous action (from the initial belief at
/// the reset) and is corrected by the observation. The trajectory records
/// the observations as they were seen.
pub fn run_filtered_policy_on(
    env: &mut dyn envs::Env,
    policy: &AnyPolicy,
    filter: &mut BeliefFilter<'_>,
    seed: u64,
    steps: usize,
) -> Result<envs::Trajectory> {
    filter.reset();
    let features = filter.features;
    let mut z = Vec::with_capacity(features.dim());
    let mut previous: Option<Vec<f64>> = None;
    let mut failure: Option<PilcoError> = None;
    let mut act = |obs: &[f64], u: &mut [f64]| {
        if failure.is_some() {
            u.fill(0.0);
            return;
        }
        let step = previous
            .as_deref()
            .map_or(Ok(()), |a| filter.predict(a))
            .and_then(|()| filter.update(obs));
        if let Err(e) = step {
            failure = Some(e);
            u.fill(0.0);
            return;
        }
        features.apply(filter.mean(), &mut z);
        if let Err(e) = policy.act(&z, u) {
            failure = Some(PilcoError::Policy(e));
            u.fill(0.0);
            return;
        }
        match &mut previous {
            Some(p) => p.copy_from_slice(u),
            None => previous = Some(u.to_vec()),
        }
    };
    let trial = envs::rollout(env, &mut act, steps, seed)?;
    match failure {
        Some(e) => Err(e),
        None => Ok(trial),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_into_the_half_turn() {
        use std::f64::consts::PI;
        assert!((wrap_angle(0.3) - 0.3).abs() < 1e-15);
        assert!((wrap_angle(2.0 * PI - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_angle(-2.0 * PI + 0.1) - 0.1).abs() < 1e-12);
        assert!((wrap_angle(7.0 * PI) - PI).abs() < 1e-12 || (wrap_angle(7.0 * PI) + PI).abs() < 1e-12);
    }

    #[test]
    fn uniform_noise_has_a_third_of_the_squared_half_width() {
        assert!((uniform_noise_variance(0.6) - 0.12).abs() < 1e-15);
    }
}
