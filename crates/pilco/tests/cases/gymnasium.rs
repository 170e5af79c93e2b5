//! `pilco`'s loop on a Python Gymnasium environment through the bridge
//! (`configs/swimmer_gymnasium_dkl.toml` with a small budget). Needs
//! `PILCO_PYTHON` naming an interpreter with gymnasium and mujoco, so it is
//! ignored by a plain `cargo test`; `.ci/run` makes that interpreter and runs
//! it with `-- --ignored`. Run so, a missing `PILCO_PYTHON` (or module) fails.

use ad_core::optim::Control;
use pilco::{Learner, OptimizerConfig, RunConfig};

#[test]
#[ignore = "needs PILCO_PYTHON with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn the_loop_runs_on_gymnasium_swimmer() {
    let hint = "run `bash .ci/python-env` and set PILCO_PYTHON to the interpreter it prints";
    assert!(
        std::env::var_os("PILCO_PYTHON").is_some(),
        "PILCO_PYTHON is not set: {hint}"
    );
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/swimmer_gymnasium_dkl.toml");
    // Reading the config validates it, which starts the Python environment.
    let mut config = RunConfig::from_file(&path).unwrap_or_else(|e| panic!("shipped config: {e} ({hint})"));
    config.task.iterations = 1;
    config.task.random_rollout_steps = 20;
    config.task.episode_steps = 20;
    config.planning.horizon = Some(5);
    if let OptimizerConfig::Adam(a) = &mut config.planning.optimiser {
        a.max_iters = 5;
    }
    if let pilco::ModelConfig::Dkl(d) = &mut config.model {
        d.dkl.training.epochs = 20;
    }
    let mut learner = Learner::new(config, None).unwrap_or_else(|e| panic!("learner: {e} ({hint})"));
    learner.run(None, &mut |_| Control::Continue).expect("run");
    let m = learner.metrics();
    assert_eq!(m.len(), 2);
    assert_eq!(m[1].data_size, 40);
    assert!(m[1].real_return.is_finite());
    assert!(m[1].predicted_return.is_some_and(f64::is_finite));
}
