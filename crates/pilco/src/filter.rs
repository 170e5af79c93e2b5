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
//! Every factorisation of `S` goes through the jitter policy of SPEC section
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
#[derive(Debug, Clone)]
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
        })
    }

    /// The filter for running a policy under `config`: the initial belief is
    /// the planner's, except that a coordinate the environment's
    /// `initial_state` range draws (low < high, or a point other than the
    /// planner's mean) gets that uniform range's mean and variance
    /// (uncorrelated with the others); the observation-noise variance on
    /// every coordinate is that of the environment's
    /// `observation_noise` (uniform, [`uniform_noise_variance`]).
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
        let noise = uniform_noise_variance(config.env.disturbances.observation_noise);
        Self::new(model, features, &mean, &cov, &vec![noise; mean.len()])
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
        let mut tape = Tape::new();
        let m = tape.constant(Mat::from_fn(1, d, |_, j| self.mean[j]));
        let p = tape.constant(self.cov.clone());
        let model = self.model;
        let features = self.features;
        let tr = ut::unscented_transform(&mut tape, m, p, &self.params, |t, x| {
            let (n, _) = t.shape(x)?;
            let z = features.on_tape(t, x)?;
            let u = t.constant(Mat::from_fn(n, action.len(), |_, j| action[j]));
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
        self.cov = Mat::from_fn(d, d, |i, j| {
            let noise = if i == j { mean[(0, d + i)].max(0.0) } else { 0.0 };
            0.5 * (cov[(i, j)] + cov[(j, i)]) + noise
        });
        self.check("prediction")
    }

    /// [`predict`](Self::predict) from a point belief: the next state's
    /// mean and the model's predictive variance there.
    fn predict_point(&mut self, action: &[f64]) -> Result<()> {
        let d = self.features.state_dim();
        let mut z = Vec::with_capacity(self.features.dim());
        self.features.apply(&self.mean, &mut z);
        let mut tape = Tape::new();
        let input = tape.constant(Mat::from_fn(1, z.len() + action.len(), |_, j| {
            if j < z.len() { z[j] } else { action[j - z.len()] }
        }));
        let delta = self
            .model
            .predict_variance_on_tape(&mut tape, input, VarianceKind::Noisy)?;
        let step = tape.value(delta.mean)?;
        for j in 0..d {
            self.mean[j] += step[(0, j)];
        }
        let variance = match delta.variance {
            Some(v) => tape.value(v)?.to_owned(),
            None => Mat::zeros(1, d),
        };
        self.cov = Mat::from_fn(d, d, |i, j| if i == j { variance[(0, i)].max(0.0) } else { 0.0 });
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
        let mut innovation: Vec<f64> = observation.iter().zip(&self.mean).map(|(y, m)| y - m).collect();
        for &a in self.features.angles() {
            innovation[a] = wrap_angle(innovation[a]);
        }
        // S = P + R; K = P S^-1 by a solve against S (S and P symmetric):
        // K^T = S^-1 P.
        let s = Mat::from_fn(d, d, |i, j| {
            self.cov[(i, j)] + if i == j { self.observation_variance[i] } else { 0.0 }
        });
        let mut l = Mat::zeros(d, d);
        let mut scratch = Scratch::default();
        cholesky_into(
            &mut l,
            s.as_ref(),
            &self.jitter,
            &mut scratch,
            Par::Seq,
            "filter update",
        )?;
        let mut kt = self.cov.clone();
        cholesky_solve_in_place(l.as_ref(), kt.as_mut(), Par::Seq);
        for i in 0..d {
            self.mean[i] += (0..d).map(|j| kt[(j, i)] * innovation[j]).sum::<f64>();
        }
        // P - K P = P - P S^-1 P, symmetrised.
        let kp = Mat::from_fn(d, d, |i, j| (0..d).map(|k| kt[(k, i)] * self.cov[(k, j)]).sum::<f64>());
        self.cov = Mat::from_fn(d, d, |i, j| {
            let v = self.cov[(i, j)] - 0.5 * (kp[(i, j)] + kp[(j, i)]);
            if i == j { v.max(0.0) } else { v }
        });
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
