//! A travelling-wave swimming gait and its clone into an RBF policy, the
//! fixed policy of `swimmer-prediction` (the thesis cloned a SAC policy into
//! a 150-basis RBF network; we have no SAC policy, so the policy cloned is
//! the classic undulation: both joints driven by sinusoids with a phase lag).
//!
//! - [`Gait`]: `a_1 = A sin(2 pi t / P)`, `a_2 = A sin(2 pi t / P - phi)`,
//!   open loop in the step `t`.
//! - [`Gait::fastest`]: the period and lag of a small grid that swim
//!   farthest (Gymnasium's return: forward progress minus the tiny control
//!   cost) from the reset distribution.
//! - [`clone_rbf`]: a state-feedback RBF policy (sine squashing) that
//!   imitates the gait, fitted the way PILCO's RBF policy is parametrised:
//!   its pseudo-inputs are states visited by the gait, its pseudo-targets the
//!   gait's actions there (through `asin`, the inverse of the squashing), its
//!   lengthscales the spread of those states. The clone is what the models
//!   predict and what the system runs, so prediction and system see the same
//!   policy.

use anyhow::{Context, Result};
use envs::{Env, Trajectory, derive_seed};
use faer::Mat;
use policies::{AnyPolicy, RbfOptions, RbfPolicy, RbfWeights, Squash};

/// The travelling wave (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gait {
    /// Torque amplitude `A` (the limit is 1).
    pub amplitude: f64,
    /// Period `P` in control steps.
    pub period: f64,
    /// Lag `phi` of the second joint, radians.
    pub lag: f64,
}

impl Gait {
    /// The actions at step `t`.
    pub fn actions(&self, t: usize, out: &mut [f64]) {
        let w = 2.0 * std::f64::consts::PI * t as f64 / self.period;
        out[0] = self.amplitude * w.sin();
        out[1] = self.amplitude * (w - self.lag).sin();
    }

    /// One rollout of `steps` steps from the reset drawn with `seed`.
    pub fn rollout(&self, env: &mut dyn Env, steps: usize, seed: u64) -> Result<Trajectory> {
        let mut t = 0usize;
        let mut policy = |_: &[f64], out: &mut [f64]| {
            self.actions(t, out);
            t += 1;
        };
        envs::rollout(env, &mut policy, steps, seed).context("a gait rollout")
    }

    /// The mean return of `rollouts` rollouts.
    fn mean_return(&self, env: &mut dyn Env, steps: usize, rollouts: usize) -> Result<f64> {
        let mut total = 0.0;
        for k in 0..rollouts {
            total += self.rollout(env, steps, derive_seed(4242, k as u64))?.total_reward();
        }
        Ok(total / rollouts as f64)
    }

    /// The fastest gait of the grid: periods 10 to 60 steps (0.4 to 2.4 s),
    /// lags pi/4 to pi, amplitude 0.9 (kept below the limit so the clone's
    /// `asin` stays finite). Returns it and its mean return.
    pub fn fastest(env: &mut dyn Env, steps: usize) -> Result<(Self, f64)> {
        let mut best: Option<(Self, f64)> = None;
        for period in [10.0, 15.0, 20.0, 30.0, 40.0, 60.0] {
            for k in 1..=4 {
                let gait = Self {
                    amplitude: 0.9,
                    period,
                    lag: k as f64 * std::f64::consts::FRAC_PI_4,
                };
                let r = gait.mean_return(env, steps, 3)?;
                if best.is_none_or(|(_, b)| r > b) {
                    best = Some((gait, r));
                }
            }
        }
        best.context("an empty grid")
    }
}

/// An RBF policy with `num_basis` basis functions imitating the actions of
/// `rollouts` (module docs). The pseudo-inputs are observations spread
/// over the rollouts; `action_max` is the system's limit;
/// `relevant` are the observation coordinates the policy reads the gait's
/// phase from, with lengthscales `width` times their spread.
pub fn clone_rbf(
    rollouts: &[Trajectory],
    num_basis: usize,
    action_max: &[f64],
    relevant: &[usize],
    width: f64,
) -> Result<AnyPolicy> {
    let pairs: Vec<(&[f64], &[f64])> = rollouts
        .iter()
        .flat_map(|r| {
            r.observations
                .iter()
                .zip(&r.actions)
                .map(|(o, a)| (o.as_slice(), a.as_slice()))
        })
        .collect();
    anyhow::ensure!(
        pairs.len() >= num_basis,
        "{} gait steps for {num_basis} basis functions",
        pairs.len()
    );
    let d = pairs[0].0.len();
    let f = action_max.len();
    // Spread by the golden ratio, not a fixed stride: a stride can alias
    // with the gait's period (every 20th step of a 40-step wave picks the
    // same two phases).
    let golden = (5f64.sqrt() - 1.0) / 2.0;
    let picked: Vec<(&[f64], &[f64])> = (0..num_basis)
        .map(|k| pairs[((k as f64 * golden).fract() * pairs.len() as f64) as usize])
        .collect();
    let centres = Mat::from_fn(num_basis, d, |i, j| picked[i].0[j]);
    let targets = Mat::from_fn(num_basis, f, |i, a| {
        (picked[i].1[a] / action_max[a]).clamp(-0.99, 0.99).asin()
    });
    // Lengthscales: the spread of the gait's states per dimension.
    let n = pairs.len() as f64;
    let sd: Vec<f64> = (0..d)
        .map(|j| {
            let m = pairs.iter().map(|(o, _)| o[j]).sum::<f64>() / n;
            let v = pairs.iter().map(|(o, _)| (o[j] - m).powi(2)).sum::<f64>() / n;
            v.sqrt().max(1e-2)
        })
        .collect();
    // The coordinates the gait's phase is read from get `width` times their
    // spread; the others 100 times (they barely matter).
    let lengthscales = Mat::from_fn(f, d, |_, j| sd[j] * if relevant.contains(&j) { width } else { 100.0 });
    let options = RbfOptions {
        squash: Squash::Sin,
        weights: RbfWeights::PseudoTargets,
        ..RbfOptions::default()
    };
    let policy = RbfPolicy::new(centres, targets, lengthscales.as_ref(), action_max.to_vec(), options)
        .context("the cloned RBF policy")?;
    Ok(AnyPolicy::Rbf(policy))
}

/// Root-mean-square difference between the clone's and the gait's actions
/// along the gait's own rollouts.
pub fn clone_error(policy: &AnyPolicy, rollouts: &[Trajectory]) -> Result<f64> {
    let mut sum = 0.0;
    let mut count = 0usize;
    let mut u = vec![0.0; policies::Policy::action_dim(policy)];
    for r in rollouts {
        for (o, a) in r.observations.iter().zip(&r.actions) {
            policies::Policy::act(policy, o, &mut u).context("the clone's action")?;
            for (x, y) in u.iter().zip(a) {
                sum += (x - y).powi(2);
                count += 1;
            }
        }
    }
    Ok((sum / count.max(1) as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn swimmer() -> Box<dyn Env> {
        envs::EnvConfig {
            system: envs::SystemConfig::Swimmer(envs::SwimmerConfig::default()),
            disturbances: envs::Disturbances::default(),
        }
        .build()
        .expect("swimmer")
    }

    /// The clone reproduces the wave's actions along its rollouts, and the
    /// wave swims.
    #[test]
    fn the_clone_imitates_the_wave() {
        let mut env = swimmer();
        let wave = Gait {
            amplitude: 0.9,
            period: 40.0,
            lag: std::f64::consts::FRAC_PI_4,
        };
        let runs: Vec<Trajectory> = (0..10)
            .map(|k| wave.rollout(env.as_mut(), 100, derive_seed(55, k)).expect("rollout"))
            .collect();
        let clone = clone_rbf(&runs, 50, &[1.0, 1.0], &[1, 2, 6, 7], 1.0).expect("clone");
        let rms = clone_error(&clone, &runs).expect("error");
        assert!(rms < 0.05, "RMS {rms}");
        // The wave swims forward (Gymnasium's reward is the forward
        // velocity), well ahead of a swimmer that does not move its joints.
        let still = Gait { amplitude: 0.0, ..wave };
        for (k, r) in runs.iter().enumerate() {
            let idle = still
                .rollout(env.as_mut(), 100, derive_seed(55, k as u64))
                .expect("rollout");
            assert!(
                r.total_reward() > idle.total_reward() + 10.0,
                "{} against {}",
                r.total_reward(),
                idle.total_reward()
            );
        }
    }
}
