//! `pilco predict`: the multi-step prediction of a run's model and policy
//! beside fresh real rollouts of the same policy, as CSV and a figure.

use std::fmt::Write as _;

use crate::error::Result;
use crate::learner::{Learner, run_policy_on};
use crate::planner::PredictedTrajectory;

/// Stream of the seeds of the real rollouts (apart from the run's own).
const PREDICT_STREAM: u64 = 800_000;

/// A predicted trajectory and real rollouts from the initial distribution.
#[derive(Debug, Clone)]
pub struct PredictionComparison {
    /// The belief `x_0..x_T` under the learned model.
    pub predicted: PredictedTrajectory,
    /// Real rollouts of `T` steps (shorter if an episode ended).
    pub real: Vec<envs::Trajectory>,
    /// Seconds per (outer) step.
    pub dt: f64,
}

impl PredictionComparison {
    /// Observations of every real rollout, `[episode][t][dim]`.
    pub fn real_observations(&self) -> Vec<Vec<Vec<f64>>> {
        self.real.iter().map(|t| t.observations.clone()).collect()
    }

    /// The CSV: `t, time`, then `mean_k, sd_k` for every dimension `k`,
    /// then `real<e>_k` for every rollout `e` (empty after it ended).
    pub fn to_csv(&self) -> String {
        let d = self.predicted.means.first().map_or(0, Vec::len);
        let mut s = String::from("t,time");
        for k in 0..d {
            let _ = write!(s, ",mean_{k},sd_{k}");
        }
        for e in 0..self.real.len() {
            for k in 0..d {
                let _ = write!(s, ",real{e}_{k}");
            }
        }
        s.push('\n');
        for (t, (m, c)) in self.predicted.means.iter().zip(&self.predicted.covs).enumerate() {
            let _ = write!(s, "{t},{}", t as f64 * self.dt);
            for k in 0..d {
                let _ = write!(s, ",{},{}", m[k], c[(k, k)].max(0.0).sqrt());
            }
            for r in &self.real {
                for k in 0..d {
                    match r.observations.get(t) {
                        Some(o) => {
                            let _ = write!(s, ",{}", o[k]);
                        }
                        None => s.push(','),
                    }
                }
            }
            s.push('\n');
        }
        s
    }

    /// The fraction of real observations, over all rollouts, steps `t >= 1`
    /// and dimensions, inside the predicted 95% interval.
    pub fn coverage(&self) -> f64 {
        let (mut inside, mut all) = (0usize, 0usize);
        for r in &self.real {
            for (t, o) in r.observations.iter().enumerate().skip(1) {
                let (Some(m), Some(c)) = (self.predicted.means.get(t), self.predicted.covs.get(t)) else {
                    continue;
                };
                for (k, &v) in o.iter().enumerate() {
                    let h = 1.96 * c[(k, k)].max(0.0).sqrt();
                    inside += usize::from((v - m[k]).abs() <= h);
                    all += 1;
                }
            }
        }
        if all == 0 { f64::NAN } else { inside as f64 / all as f64 }
    }
}

impl Learner {
    /// The prediction of the current policy under the last model, beside
    /// `episodes` real rollouts of `T` steps (seeds derived from `seed`).
    pub fn compare_prediction(&mut self, episodes: usize, seed: u64) -> Result<PredictionComparison> {
        let model = self.trained_model()?.clone();
        let predicted = self.predict(&model)?;
        let horizon = self.config().horizon();
        let mut env = self.config().env.build()?;
        let dt = env.dt();
        let mut real = Vec::with_capacity(episodes);
        for e in 0..episodes {
            let s = envs::derive_seed(seed, PREDICT_STREAM + e as u64);
            real.push(run_policy_on(env.as_mut(), self.policy(), self.features(), s, horizon)?);
        }
        Ok(PredictionComparison { predicted, real, dt })
    }
}
