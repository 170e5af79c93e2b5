//! Bad input gives one clear error naming what is wrong.

use pilco::{PilcoError, RunConfig, RunDir};

#[test]
fn unknown_key_in_a_nested_section_is_named() {
    let err = RunConfig::from_toml("[task]\nepisode_stepz = 3\n", "bad.toml").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("bad.toml") && msg.contains("episode_stepz"), "{msg}");
}

#[test]
fn missing_config_file_names_the_path() {
    let err = RunConfig::from_file(std::path::Path::new("/nonexistent/run.toml")).unwrap_err();
    assert!(matches!(err, PilcoError::Io { .. }));
    assert!(err.to_string().contains("/nonexistent/run.toml"));
}

#[test]
fn a_run_directory_is_not_overwritten_and_other_versions_are_refused() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let p = tmp.path().join("r");
    RunDir::create(&p).expect("first");
    let err = RunDir::create(&p).unwrap_err();
    assert!(err.to_string().contains("--resume"), "{err}");
    std::fs::write(
        p.join("run.json"),
        r#"{"format": "pilco.run", "version": 99, "crate_version": "9.9.9"}"#,
    )
    .expect("write");
    let err = RunDir::open(&p).unwrap_err();
    assert!(err.to_string().contains("version 99"), "{err}");
    std::fs::write(p.join("run.json"), "{ not json").expect("write");
    assert!(matches!(RunDir::open(&p).unwrap_err(), PilcoError::CorruptFile { .. }));
}

#[test]
fn mismatched_dimensions_are_config_errors() {
    let mut c = RunConfig::mountain_car_dkl();
    c.planning.initial_mean = vec![0.0, 0.0, 0.0];
    c.features.scale = Vec::new();
    c.planning.initial_cov = vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]];
    c.planning.reading_noise = Some(pilco::ReadingNoise {
        variances: vec![0.01, 0.0, 0.0],
        ..pilco::ReadingNoise::default()
    });
    c.reward = ut::RewardConfig::Exponential {
        target: vec![0.0; 3],
        weight: vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]],
    };
    let err = pilco::Learner::new(c, None).unwrap_err();
    assert!(err.to_string().contains("planning.initial_mean"), "{err}");
}

/// A config that leaves the success test out gets the system's own, and
/// the run's resolved `config.toml` names it.
#[test]
fn the_resolved_config_names_the_system_s_success_test() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let mut c = pilco::RunConfig::mountain_car_dkl();
    c.task.success = None;
    let dir = pilco::RunDir::create(&tmp.path().join("run")).expect("run dir");
    let learner = pilco::Learner::new(c, Some(dir)).expect("learner");
    assert_eq!(learner.config().task.success, Some(pilco::SuccessConfig::Terminated {}));
    let text = std::fs::read_to_string(tmp.path().join("run/config.toml")).expect("config.toml");
    let written: pilco::RunConfig = toml::from_str(&text).expect("parses");
    assert_eq!(written.task.success, Some(pilco::SuccessConfig::Terminated {}));
}

/// A config that names only the system and the reward (and a small budget)
/// runs: the belief comes from the system's resets and the success test is
/// the system's, both written into the resolved config.
#[test]
fn a_config_of_the_system_and_the_reward_runs() {
    let text = super::short_pendulum(1, 3, Some(5));
    let config = pilco::RunConfig::from_toml(&text, "short.toml").expect("a short config is complete");
    let tmp = tempfile::tempdir().expect("temp dir");
    let dir = pilco::RunDir::create(&tmp.path().join("run")).expect("run dir");
    let mut learner = pilco::Learner::new(config, Some(dir)).expect("learner");
    learner
        .run(None, &mut |_| ad_core::optim::Control::Continue)
        .expect("run");
    assert_eq!(learner.metrics().len(), 2);
    let text = std::fs::read_to_string(tmp.path().join("run/config.toml")).expect("config.toml");
    let written: pilco::RunConfig = toml::from_str(&text).expect("parses");
    assert_eq!(written.planning.initial_mean.len(), 3);
    assert_eq!(written.planning.initial_cov.len(), 3);
    assert_eq!(written.task.success, Some(pilco::SuccessConfig::None {}));
}
