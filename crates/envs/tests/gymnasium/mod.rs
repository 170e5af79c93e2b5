//! The Gymnasium bridge against real Python: mountain car bit for bit
//! against the native one, the swimmer against the native swimmer, and the
//! named failures.
//!
//! The interpreter is `PILCO_PYTHON`, else the venv `.ci/python-env` makes
//! (`target/pyenv/bin/python`), else `python3`. The tests are ignored by a
//! plain `cargo test` (they need that Python with `gymnasium` and `mujoco`);
//! `.ci/run` sets Python up and runs them with `-- --ignored`. Run so, a
//! missing interpreter or module is a failure, never a pass.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use envs::{Env, EnvConfig, EnvError, GymnasiumConfig, GymnasiumEnv, MountainCar, StateKind, Swimmer};
use serde_json::Value;

use crate::common::{files, matrix};
use crate::reference::swimmer::{OneStepErrors, load_swimmer};

fn interpreter() -> String {
    if let Ok(p) = std::env::var("PILCO_PYTHON")
        && !p.is_empty()
    {
        return p;
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/pyenv/bin/python");
    if venv.exists() {
        return venv.to_string_lossy().into_owned();
    }
    "python3".to_string()
}

fn here() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/gymnasium")
}

fn config(id: &str) -> GymnasiumConfig {
    GymnasiumConfig {
        python: Some(interpreter()),
        python_path: vec![here()],
        ..GymnasiumConfig::new(id)
    }
}

/// How to get the Python these tests need.
const NEEDS_PYTHON: &str = "run `bash .ci/python-env` and set PILCO_PYTHON to the interpreter it prints";

/// The environment; any failure to start it (Python or a module missing
/// included) fails the test.
fn make(config: GymnasiumConfig, test: &str) -> GymnasiumEnv {
    GymnasiumEnv::with_config(config).unwrap_or_else(|e| panic!("{test}: {e} ({NEEDS_PYTHON})"))
}

fn scripted(kwargs: Value, timeout_secs: f64) -> GymnasiumConfig {
    let Value::Object(kwargs) = kwargs else {
        panic!("kwargs must be an object")
    };
    GymnasiumConfig {
        kwargs: kwargs.into_iter().collect(),
        timeout_secs,
        ..config("pilco_bridge_test_envs:PilcoScripted-v0")
    }
}

fn bits(a: &[f64]) -> Vec<u64> {
    a.iter().map(|x| x.to_bits()).collect()
}

/// Bit for bit under numpy 1.x (the recording's 1.26.4, which
/// `.ci/python-env` pins). Under numpy 2 (NEP 50 promotion) Gymnasium's
/// mountain car computes `3 * position` in `float32` and drifts by ~1e-10
/// from the recording and the native environment: then compare to 1e-7 and
/// say so.
fn assert_same(a: &[f64], b: &[f64], exact: bool, what: &str) {
    if exact {
        assert_eq!(bits(a), bits(b), "{what}: {a:?} vs {b:?}");
    } else {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-7, "{what}: {a:?} vs {b:?}");
        }
    }
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn mountain_car_is_bit_identical_to_the_native_one() {
    let mut bridge = make(config("MountainCarContinuous-v0"), "mountain car bridge");
    let exact = bridge.versions().numpy.starts_with("1.");
    if !exact {
        eprintln!(
            "NOTE mountain car bridge: numpy {} promotes float32 scalars (NEP 50), so Gymnasium's \
             mountain car is not the recorded one bit for bit; comparing to 1e-7 \
             (`bash .ci/python-env` installs numpy 1.26.4)",
            bridge.versions().numpy
        );
    }
    assert_eq!(bridge.state_kind(), StateKind::Attribute);
    assert_eq!((bridge.obs_dim(), bridge.action_dim(), bridge.state_dim()), (2, 1, 2));
    assert_eq!(bridge.action_bounds().low, &[-1.0]);
    assert_eq!(bridge.dt(), 1.0);
    let mut native = MountainCar::new();
    let mut compared = 0usize;
    for (name, v) in files("mountaincar_seed") {
        let states = matrix(&v, "states");
        let actions = matrix(&v, "actions");
        let seed = v["seed"].as_u64().expect("seed");
        // Gymnasium's own reset with the recorded seed.
        bridge.reset(seed).unwrap();
        assert_eq!(bits(bridge.state()), bits(&states[0]), "{name}: reset(seed)");
        let a = bridge.reset_to(&states[0]).unwrap();
        let b = native.reset_to(&states[0]).unwrap();
        assert_eq!(bits(&a), bits(&b), "{name}: reset_to observation");
        for (t, action) in actions.iter().enumerate() {
            let a = bridge.step(action).unwrap();
            let b = native.step(action).unwrap();
            let what = format!("{name} step {t}");
            assert_same(&a.observation, &b.observation, exact, &what);
            assert_same(bridge.state(), native.state(), exact, &what);
            assert_same(&[a.reward], &[b.reward], exact, &what);
            assert_eq!((a.terminated, a.truncated), (b.terminated, b.truncated), "{what}");
            compared += 1;
        }
    }
    // A whole episode with out-of-range actions (clipped by both), pumping
    // until the car reaches the goal (terminated, +100).
    let start = [-0.5234567890123, 0.0];
    bridge.reset_to(&start).unwrap();
    native.reset_to(&start).unwrap();
    let mut terminated = false;
    for t in 0..999 {
        let action = [1.7 * ((t as f64) * 0.05).sin()];
        let a = bridge.step(&action).unwrap();
        let b = native.step(&action).unwrap();
        let what = format!("episode step {t}");
        assert_same(&a.observation, &b.observation, exact, &what);
        assert_same(&[a.reward], &[b.reward], exact, &what);
        assert_eq!((a.terminated, a.truncated), (b.terminated, b.truncated), "{what}");
        compared += 1;
        if a.terminated || a.truncated {
            terminated = a.terminated;
            break;
        }
    }
    assert!(terminated, "the pumping policy reaches the goal");
    assert!(matches!(bridge.step(&[0.0]), Err(EnvError::EpisodeEnded { .. })));
    eprintln!(
        "mountain car bridge (numpy {}): {compared} steps {} the native environment",
        bridge.versions().numpy,
        if exact { "bit-identical to" } else { "within 1e-7 of" }
    );
    bridge.close().unwrap();
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn swimmer_through_the_bridge_agrees_with_the_native_one() {
    let mut bridge = make(config("Swimmer-v5"), "swimmer bridge");
    assert_eq!(bridge.state_kind(), StateKind::Mujoco);
    assert_eq!((bridge.obs_dim(), bridge.action_dim(), bridge.state_dim()), (8, 2, 10));
    assert!((bridge.dt() - 0.04).abs() < 1e-15);
    let mut native = Swimmer::new();
    let mut errors = OneStepErrors::default();
    let mut vs_recorded = 0.0f64;
    let mut drift = Vec::new();
    for rec in load_swimmer() {
        bridge.reset(rec.seed).unwrap();
        let reset_err = bridge
            .state()
            .iter()
            .zip(&rec.states[0])
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(reset_err == 0.0, "{}: reset(seed) differs by {reset_err}", rec.name);
        for (t, action) in rec.actions.iter().enumerate() {
            bridge.reset_to(&rec.states[t]).unwrap();
            native.reset_to(&rec.states[t]).unwrap();
            let a = bridge.step(action).unwrap();
            let b = native.step(action).unwrap();
            errors.add(native.limit_was_active(), native.state(), bridge.state());
            let diff = a
                .observation
                .iter()
                .zip(&b.observation)
                .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
            assert!(diff < 1e-10, "{} step {t}: observations differ by {diff}", rec.name);
            assert!((a.reward - b.reward).abs() < 1e-9, "{} step {t}", rec.name);
            for (x, y) in bridge.state().iter().zip(&rec.states[t + 1]) {
                vs_recorded = vs_recorded.max((x - y).abs());
            }
        }
        // Open loop from the reset state.
        bridge.reset_to(&rec.states[0]).unwrap();
        native.reset_to(&rec.states[0]).unwrap();
        let mut worst = 0.0f64;
        for action in &rec.actions {
            bridge.step(action).unwrap();
            native.step(action).unwrap();
            for (x, y) in bridge.state().iter().zip(native.state()) {
                worst = worst.max((x - y).abs());
            }
        }
        drift.push(format!("{}: {worst:.1e}", rec.name));
    }
    eprintln!(
        "swimmer bridge ({}) vs native: one step, {} free steps worst |error| {:.2e}, {} with \
         an active limit worst |error| {:.2e} (relative {:.2e}); bridge vs recorded {:.2e}; \
         300-step open loop {}",
        bridge.versions().gymnasium,
        errors.free,
        errors.free_abs,
        errors.limited,
        errors.limited_abs,
        errors.limited_rel,
        vs_recorded,
        drift.join(", ")
    );
    assert!(errors.free_abs < 1e-8, "{errors:?}");
    assert!(errors.limited_rel < 1e-3, "{errors:?}");
    bridge.close().unwrap();
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn env_config_builds_the_bridge() {
    let text = serde_json::json!({
        "system": {"kind": "gymnasium", "id": "MountainCarContinuous-v0", "python": interpreter()},
        "disturbances": {"episode_length": 3}
    });
    let config: EnvConfig = serde_json::from_value(text).unwrap();
    let mut env = config
        .build()
        .unwrap_or_else(|e| panic!("env config bridge: {e} ({NEEDS_PYTHON})"));
    let mut native = MountainCar::new();
    env.reset_to(&[-0.5, 0.0]).unwrap();
    native.reset_to(&[-0.5, 0.0]).unwrap();
    for t in 0..3 {
        let a = env.step(&[0.3]).unwrap();
        let b = native.step(&[0.3]).unwrap();
        assert_same(&a.observation, &b.observation, false, "config bridge");
        assert_same(&[a.reward], &[b.reward], false, "config bridge");
        // The episode length of the config cuts the episode.
        assert_eq!(a.truncated, t == 2);
    }
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn unknown_ids_and_missing_modules_are_named() {
    // Start the children at once: each `make` is a Python start-up.
    let shadowed = GymnasiumConfig {
        python_path: vec![here().join("shadow")],
        ..config("MountainCarContinuous-v0")
    };
    let no_mujoco = GymnasiumConfig {
        python_path: vec![here().join("shadow_mujoco")],
        ..config("Swimmer-v5")
    };
    let configs = [
        no_mujoco,
        config("NoSuchEnvironment-v3"),
        config("pilco_no_such_package:Foo-v0"),
        config("pilco_bridge_test_envs:PilcoNeedsMissing-v0"),
        config("pilco_bridge_test_envs:PilcoDiscrete-v0"),
        shadowed,
    ];
    let results: Vec<Result<GymnasiumEnv, EnvError>> = std::thread::scope(|s| {
        let handles: Vec<_> = configs
            .into_iter()
            .map(|c| s.spawn(move || GymnasiumEnv::with_config(c)))
            .collect();
        handles.into_iter().map(|h| h.join().expect("no panic")).collect()
    });
    let mut results = results.into_iter();
    let mut next = || results.next().expect("six results");
    // A missing dependency of the environment, with Gymnasium's hint.
    match next() {
        Err(EnvError::PythonModuleMissing { module, install, .. }) if module == "mujoco" => {
            // Gymnasium's hint: pip install "gymnasium[mujoco]".
            assert!(install.starts_with("pip install") && install.contains("gymnasium[mujoco]"));
        }
        Err(e) => panic!("bridge errors: {e} ({NEEDS_PYTHON})"),
        Ok(_) => panic!("Swimmer-v5 started with mujoco shadowed"),
    }
    match next() {
        Err(EnvError::UnknownGymnasiumEnv { id, message }) => {
            assert_eq!(id, "NoSuchEnvironment-v3");
            assert!(message.contains("NoSuchEnvironment"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    match next() {
        Err(EnvError::UnknownGymnasiumEnv { .. }) => {}
        other => panic!("{other:?}"),
    }
    match next() {
        Err(EnvError::PythonModuleMissing { module, install, .. }) => {
            assert_eq!(module, "pilco_no_such_module");
            assert_eq!(install, "pip install pilco_no_such_module");
        }
        other => panic!("{other:?}"),
    }
    match next() {
        Err(EnvError::UnsupportedGymnasiumEnv { reason, .. }) => {
            assert!(reason.contains("action space"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    // Gymnasium shadowed by a module that fails to import: named as missing.
    match next() {
        Err(e @ EnvError::PythonModuleMissing { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("`gymnasium`") && text.contains("pip install gymnasium"),
                "{text}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn a_child_dying_mid_episode_names_the_step() {
    let config = scripted(serde_json::json!({"crash_at": 3}), 30.0);
    let mut env = make(config, "bridge crash");
    assert_eq!(env.state_kind(), StateKind::Observation);
    env.reset(0).unwrap();
    for t in 1..=2 {
        let s = env.step(&[0.25]).unwrap();
        assert_eq!(s.observation, vec![t as f64]);
        assert_eq!(s.reward, 0.25);
    }
    let started = Instant::now();
    match env.step(&[0.0]) {
        Err(
            ref e @ EnvError::BridgeChildExited {
                ref during,
                last_step,
                ref status,
                ref stderr,
                ..
            },
        ) => {
            assert_eq!(during, "step 3");
            assert_eq!(last_step, 2);
            assert!(status.contains('7'), "{status}");
            assert!(stderr.contains("crashing on purpose"), "{stderr}");
            assert!(e.to_string().contains("step 3"), "{e}");
        }
        other => panic!("{other:?}"),
    }
    assert!(started.elapsed() < Duration::from_secs(5));
    // Later calls report the same death instead of hanging.
    assert!(matches!(env.reset(0), Err(EnvError::BridgeChildExited { .. })));
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn a_hung_child_times_out() {
    // The timeout bounds every read, the child's start (Python importing
    // gymnasium) included: that takes ~2 s on a loaded 2-core machine, with
    // the other bridge tests starting their children alongside, and a 1 s
    // timeout made this test fail at the start.
    let timeout = 10.0;
    let config = scripted(serde_json::json!({"hang_at": 2}), timeout);
    let mut env = make(config, "bridge hang");
    env.reset(0).unwrap();
    env.step(&[0.0]).unwrap();
    let started = Instant::now();
    match env.step(&[0.0]) {
        Err(EnvError::BridgeTimeout { during, seconds, .. }) => {
            assert_eq!(during, "step 2");
            assert_eq!(seconds, timeout);
        }
        other => panic!("{other:?}"),
    }
    let waited = started.elapsed().as_secs_f64();
    assert!(waited >= timeout - 0.1 && waited < timeout + 10.0, "{waited} s");
    assert!(matches!(env.step(&[0.0]), Err(EnvError::BridgeTimeout { .. })));
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn malformed_replies_and_exceptions_are_named() {
    let config = scripted(serde_json::json!({"bad_obs_at": 2, "raise_at": 1}), 30.0);
    let mut env = make(config, "bridge malformed");
    // An exception in the environment is reported and leaves the bridge usable.
    env.reset(0).unwrap();
    match env.step(&[0.0]) {
        Err(EnvError::GymnasiumFailed { during, message, .. }) => {
            assert_eq!(during, "step 1");
            assert!(message.contains("raising on purpose"), "{message}");
        }
        other => panic!("{other:?}"),
    }
    // Reset_to is refused: this environment's state cannot be set.
    assert!(matches!(
        env.reset_to(&[0.0]),
        Err(EnvError::UnsupportedGymnasiumEnv { .. })
    ));
    // The scripted env counted the failed step: step 2 observes 2 numbers.
    match env.step(&[0.0]) {
        Err(EnvError::BridgeMalformedReply { reason, .. }) => {
            assert!(reason.contains("`obs` has 2 numbers, expected 1"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
#[ignore = "needs Python with gymnasium and mujoco: .ci/run runs it with -- --ignored"]
fn truncation_comes_from_the_python_side() {
    let mut env = make(scripted(serde_json::json!({}), 30.0), "bridge truncation");
    assert!(matches!(env.step(&[0.0]), Err(EnvError::NotReset)));
    env.reset(1).unwrap();
    assert!(matches!(env.step(&[f64::NAN]), Err(EnvError::NonFiniteAction { .. })));
    for t in 1..=5 {
        let s = env.step(&[0.5]).unwrap();
        assert_eq!(s.truncated, t == 5);
    }
    assert!(matches!(
        env.step(&[0.5]),
        Err(EnvError::EpisodeEnded { terminated: false })
    ));
    env.close().unwrap();
}
