//! `pilco eval` on a run directory: the episode length it runs, its
//! refusal of a zero length, and per-coordinate observation noise; `pilco
//! run`'s refusal of a bad config before it writes anything.

use std::process::Command;

fn eval(path: &std::path::Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pilco"))
        .arg("eval")
        .arg("--run")
        .arg(path)
        .args(["--episodes", "2"])
        .args(extra)
        .output()
        .expect("the pilco binary runs")
}

#[test]
fn eval_runs_the_asked_episode_length_and_refuses_zero() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let path = tmp.path().join("run");
    super::small_run_in(&path, 1);

    let default = eval(&path, &[]);
    assert!(default.status.success(), "{}", String::from_utf8_lossy(&default.stderr));
    let out = String::from_utf8_lossy(&default.stdout);
    assert!(out.contains("2 episodes of at most 20 decisions"), "{out}");

    let long = eval(&path, &["--decisions", "200"]);
    assert!(long.status.success(), "{}", String::from_utf8_lossy(&long.stderr));
    let out = String::from_utf8_lossy(&long.stdout);
    assert!(out.contains("2 episodes of at most 200 decisions"), "{out}");

    let zero = eval(&path, &["--decisions", "0"]);
    assert!(!zero.status.success());
    let err = String::from_utf8_lossy(&zero.stderr);
    assert!(err.contains("--decisions"), "{err}");
}

#[test]
fn eval_takes_per_coordinate_observation_noise_and_names_a_bad_length() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let path = tmp.path().join("run");
    super::small_run_in(&path, 1);

    let clean = eval(&path, &[]);
    let position_only = eval(&path, &["--obs-noise", "0.3", "--obs-noise-weights", "1", "0"]);
    assert!(
        position_only.status.success(),
        "{}",
        String::from_utf8_lossy(&position_only.stderr)
    );
    let both = eval(&path, &["--obs-noise", "0.3"]);
    assert!(both.status.success());
    // The noise changes what the policy sees, so the returns differ from the
    // clean ones (the outputs are one line each).
    assert_ne!(clean.stdout, position_only.stdout);
    assert_ne!(position_only.stdout, both.stdout);

    let bad = eval(&path, &["--obs-noise", "0.3", "--obs-noise-weights", "1"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("observation_noise_weights has 1 components"), "{err}");
}

/// `pilco run` on a config whose initial belief is not a covariance: one
/// line on standard error naming the key, exit code 2, and no run
/// directory.
#[test]
fn run_refuses_a_bad_initial_belief_before_writing_anything() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("bad.toml");
    std::fs::write(
        &config,
        "[planning]\ninitial_mean = [-0.5, 0.0]\ninitial_cov = [[nan, 0.0], [0.0, 1e-6]]\n",
    )
    .expect("config written");
    let out = dir.path().join("run");
    let result = Command::new(env!("CARGO_BIN_EXE_pilco"))
        .arg("run")
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("the pilco binary runs");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("planning.initial_cov") && stderr.contains("finite"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(!out.exists(), "the run directory was created");
}
