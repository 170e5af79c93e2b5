//! `pilco`'s loop on a Python Gymnasium environment through the bridge
//! (`configs/swimmer_gymnasium_dkl.toml` with a small budget). Needs
//! `PILCO_PYTHON` naming an interpreter with gymnasium and mujoco
//! (`.ci/run` makes one); without it the test says so and passes.

use ad_core::optim::Control;
use pilco::{Learner, OptimiserConfig, RunConfig};

#[test]
fn the_loop_runs_on_gymnasium_swimmer() {
    if std::env::var_os("PILCO_PYTHON").is_none() {
        eprintln!("SKIP: PILCO_PYTHON is not set (run .ci/python-env to make an interpreter with gymnasium)");
        return;
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/swimmer_gymnasium_dkl.toml");
    let mut config = RunConfig::from_file(&path).expect("shipped config");
    config.task.iterations = 1;
    config.task.random_rollout_steps = 20;
    config.task.episode_steps = 20;
    config.planning.horizon = 5;
    if let OptimiserConfig::Adam(a) = &mut config.planning.optimiser {
        a.max_iters = 5;
    }
    if let pilco::ModelConfig::Dkl(d) = &mut config.model {
        d.dkl.training.epochs = 20;
    }
    let mut learner = Learner::new(config, None).expect("learner (is gymnasium installed for PILCO_PYTHON?)");
    learner.run(None, &mut |_| Control::Continue).expect("run");
    let m = learner.metrics();
    assert_eq!(m.len(), 2);
    assert_eq!(m[1].data_size, 40);
    assert!(m[1].real_return.is_finite());
    assert!(m[1].predicted_return.is_some_and(f64::is_finite));
}
