//! Configs: the documented TOML parses, defaults round-trip, unknown keys
//! are rejected, validation names the setting.

use gp::{GpConfig, HyperPriors, KernelKind, OptimizerConfig, PositiveTransform, Prior};

/// The example of the `config` module docs.
const EXAMPLE: &str = r#"
kernel = "se"
transform = "softplus"

[lower_bounds]
noise_variance = 1e-6

[initial]
noise_variance = 0.05

[fixed]
noise_variance = true

[priors]
noise_variance = { kind = "gamma", shape = 1.2, rate = 20.0 }

[standardize]
inputs = false
targets = false

[training]
restarts = 2
seed = 7
optimizer = { kind = "lbfgs", max_iters = 200 }
"#;

#[test]
fn documented_example_parses() {
    let c: GpConfig = toml::from_str(EXAMPLE).unwrap();
    c.validate().unwrap();
    assert_eq!(c.kernel, KernelKind::SquaredExponential);
    assert!(c.fixed.noise_variance);
    assert_eq!(c.initial.noise_variance, Some(0.05));
    assert_eq!(c.training.restarts, 2);
    let p = c.priors.unwrap();
    assert_eq!(p.lengthscale, HyperPriors::default().lengthscale);
    assert!(matches!(c.training.optimizer, OptimizerConfig::Lbfgs(ref l) if l.max_iters == 200));
}

#[test]
fn defaults_round_trip_and_are_documented_values() {
    let d = GpConfig::default();
    let text = toml::to_string(&d).unwrap();
    let back: GpConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, d);
    let empty: GpConfig = toml::from_str("").unwrap();
    assert_eq!(empty, d);
    let json: GpConfig = serde_json::from_str(&serde_json::to_string(&d).unwrap()).unwrap();
    assert_eq!(json, d);
    assert_eq!(d.transform, PositiveTransform::Softplus);
    assert_eq!(d.lower_bounds.noise_variance, 1e-6);
    assert!(d.priors.is_none());
}

#[test]
fn other_components_parse() {
    let c: GpConfig = toml::from_str(
        r#"
kernel = "matern52"
transform = "exp"
[priors]
lengthscale = { kind = "none" }
[training.optimizer]
kind = "adam"
learning_rate = 0.05
max_iters = 300
"#,
    )
    .unwrap();
    assert_eq!(c.kernel, KernelKind::Matern52);
    assert_eq!(c.priors.unwrap().lengthscale, Prior::None {});
    assert!(matches!(c.training.optimizer, OptimizerConfig::Adam(ref a) if a.learning_rate == 0.05));
}

#[test]
fn unknown_keys_and_bad_values_are_rejected() {
    for bad in [
        "kernal = \"se\"",
        "kernel = \"rbf\"",
        "[fixed]\nnoise = true",
        "[training]\nrestart = 3",
        "[training.optimizer]\nkind = \"lbfgs\"\nmemroy = 3",
        "[priors]\nnoise_variance = { kind = \"gamma\", shape = 1.0, rate = 2.0, scale = 1.0 }",
    ] {
        assert!(toml::from_str::<GpConfig>(bad).is_err(), "accepted: {bad}");
    }
    let c: GpConfig =
        toml::from_str("[priors]\nnoise_variance = { kind = \"gamma\", shape = -1.0, rate = 2.0 }").unwrap();
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("priors.noise_variance"), "{e}");
    let c: GpConfig = toml::from_str("[lower_bounds]\nnoise_variance = -1.0").unwrap();
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("lower_bounds.noise_variance")
    );
}
