//! `Swimmer-v5`: one control step from every recorded MuJoCo state, and
//! the open-loop drift over whole trajectories.

use envs::{Env, Swimmer};
use serde_json::Value;

use crate::common::{files, matrix, numbers};

/// A recorded swimmer trajectory.
pub struct SwimmerRecord {
    pub name: String,
    pub seed: u64,
    pub actions: Vec<Vec<f64>>,
    pub observations: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    /// `qpos ++ qvel`, `T + 1` of them.
    pub states: Vec<Vec<f64>>,
}

fn record(name: String, v: &Value) -> SwimmerRecord {
    let qpos = matrix(v, "qpos");
    let qvel = matrix(v, "qvel");
    SwimmerRecord {
        name,
        seed: v["seed"].as_u64().expect("seed"),
        actions: matrix(v, "actions"),
        observations: matrix(v, "observations"),
        rewards: numbers(v, "rewards"),
        states: qpos
            .iter()
            .zip(&qvel)
            .map(|(p, q)| p.iter().chain(q).copied().collect())
            .collect(),
    }
}

/// Every `swimmer_seed*.json`.
pub fn load_swimmer() -> Vec<SwimmerRecord> {
    files("swimmer_seed")
        .into_iter()
        .map(|(name, v)| record(name, &v))
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Worst one-step errors: `(free steps, worst absolute error, limited
/// steps, worst relative error)`.
#[derive(Debug, Default)]
pub struct OneStepErrors {
    pub free: usize,
    pub free_abs: f64,
    pub limited: usize,
    pub limited_abs: f64,
    pub limited_rel: f64,
}

impl OneStepErrors {
    pub fn add(&mut self, limited: bool, got: &[f64], want: &[f64]) {
        let abs = max_abs_diff(got, want);
        if limited {
            self.limited += 1;
            self.limited_abs = self.limited_abs.max(abs);
            self.limited_rel = self.limited_rel.max(abs / max_abs(want));
        } else {
            self.free += 1;
            self.free_abs = self.free_abs.max(abs);
        }
    }
}

#[test]
fn one_step_from_every_recorded_state() {
    let files = load_swimmer();
    let mut env = Swimmer::new();
    let mut errors = OneStepErrors::default();
    let (mut obs_err, mut reward_err) = (0.0f64, 0.0f64);
    for rec in &files {
        let obs = env.reset_to(&rec.states[0]).unwrap();
        assert_eq!(obs, rec.observations[0], "{}: reset observation", rec.name);
        for (t, action) in rec.actions.iter().enumerate() {
            env.reset_to(&rec.states[t]).unwrap();
            let step = env.step(action).unwrap();
            errors.add(env.limit_was_active(), env.state(), &rec.states[t + 1]);
            obs_err = obs_err.max(max_abs_diff(&step.observation, &rec.observations[t + 1]));
            reward_err = reward_err.max((step.reward - rec.rewards[t]).abs());
        }
    }
    eprintln!(
        "swimmer one step vs MuJoCo 4.0.1 ({} files): {} free steps, worst |error| {:.2e}; \
         {} steps with an active joint limit, worst |error| {:.2e} (relative {:.2e}); \
         observations {:.2e}, rewards {:.2e}",
        files.len(),
        errors.free,
        errors.free_abs,
        errors.limited,
        errors.limited_abs,
        errors.limited_rel,
        obs_err,
        reward_err
    );
    assert!(errors.free > 0 && errors.limited > 0, "{errors:?}");
    // The brief asks for 1e-8 (free) and 1e-3 relative (limited); the model
    // is MuJoCo's exactly, so both reach ~1e-14. Guard with a margin.
    assert!(errors.free_abs < 1e-10, "{errors:?}");
    assert!(errors.limited_rel < 1e-10, "{errors:?}");
    assert!(obs_err < 1e-10, "{obs_err}");
    // Gymnasium (numpy 1.26) sums the squared float32 actions in float32.
    assert!(reward_err < 1e-9, "{reward_err}");
}

#[test]
fn open_loop_drift_over_whole_trajectories() {
    let mut env = Swimmer::new();
    let mut worst = 0.0f64;
    for rec in &load_swimmer() {
        env.reset_to(&rec.states[0]).unwrap();
        let mut at = Vec::new();
        let mut max_err = 0.0f64;
        for (t, action) in rec.actions.iter().enumerate() {
            env.step(action).unwrap();
            max_err = max_err.max(max_abs_diff(env.state(), &rec.states[t + 1]));
            if (t + 1) % 100 == 0 {
                at.push(format!("{:.1e} at {}", max_err, t + 1));
            }
        }
        eprintln!(
            "swimmer open loop, {}: max |qpos, qvel error| {}",
            rec.name,
            at.join(", ")
        );
        worst = worst.max(max_err);
    }
    // Not a tight bound (drift can grow): only that it is the same system.
    assert!(worst < 1e-6, "{worst}");
}
