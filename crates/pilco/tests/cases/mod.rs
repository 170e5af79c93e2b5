//! The test modules, and the set-ups they share.

mod accuracy;
mod bad_input;
// Runs the `pilco` program, which only the `cli` feature builds.
#[cfg(feature = "cli")]
mod cli_eval;
mod configuration_doc;
mod filter;
mod gymnasium;
mod moment_matching;
mod numerics;
mod reading_clip;
mod reading_noise;
mod resume;
mod rotated_points;
// Runs the `pilco` program, which only the `cli` feature builds.
#[cfg(feature = "cli")]
mod sweep;
mod tensorboard;

use ad_core::optim::Control;
use pilco::{DynamicsModel, Learner, OptimizerConfig, RunConfig};

/// A config of `configs/`.
fn shipped(name: &str) -> RunConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(name);
    RunConfig::from_file(&path).expect("shipped config")
}

/// The learner after its random trial and the model trained on that trial.
fn model_after_a_random_trial(config: &RunConfig) -> (Learner, DynamicsModel) {
    let mut learner = Learner::new(config.clone(), None).expect("learner");
    learner.run(Some(1), &mut |_| Control::Continue).expect("random trial");
    let (x, y) = learner.training_data().expect("data");
    let (model, _) = DynamicsModel::train(&config.model, &x, &y, 1).expect("model");
    (learner, model)
}

/// A small mountain-car run (seed 7): three learned trials of 20 decisions
/// after a random one of 20, horizon 8, 10 Adam steps.
fn small_mountain_car() -> RunConfig {
    let mut c = RunConfig {
        seed: 7,
        ..RunConfig::mountain_car_dkl()
    };
    c.task.iterations = 3;
    c.task.random_rollout_steps = 20;
    c.task.episode_steps = 20;
    c.planning.horizon = Some(8);
    if let OptimizerConfig::Adam(a) = &mut c.planning.optimiser {
        a.max_iters = 10;
    }
    c
}

/// [`small_mountain_car`] with `iterations` learned iterations, run to the
/// end into a run directory at `path`.
fn small_run_in(path: &std::path::Path, iterations: usize) -> Learner {
    let mut c = small_mountain_car();
    c.task.iterations = iterations;
    let mut learner = Learner::new(c, Some(pilco::RunDir::create(path).expect("run dir"))).expect("learner");
    learner.run(None, &mut |_| Control::Continue).expect("run");
    learner
}

/// A pendulum config of the system, the reward and a small budget
/// (`iterations` learned trials of 10 steps, `adam_steps` policy steps, 5
/// epochs; the horizon the trial's unless given).
fn short_pendulum(iterations: usize, adam_steps: usize, horizon: Option<usize>) -> String {
    let horizon = horizon.map_or(String::new(), |h| format!("[planning]\nhorizon = {h}\n"));
    format!(
        r#"
[env.system]
kind = "pendulum"

[reward]
kind = "exponential"
target = [1.0, 0.0, 0.0]
weight = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]

# The budget, small for a test.
[task]
iterations = {iterations}
random_rollout_steps = 10
episode_steps = 10
{horizon}[planning.optimiser]
kind = "adam"
max_iters = {adam_steps}
[model]
kind = "dkl"
[model.dkl.training]
epochs = 5
"#
    )
}
