//! Configuration: documented defaults, unknown fields rejected, validation
//! naming the bad field, round trips.

use dkl::{Activation, DklConfig, DklError, EarlyStopping, Init, NetworkConfig, TrainConfig};
use gp::KernelKind;

#[test]
fn defaults_are_the_thesis_setting() {
    let c = DklConfig::default();
    assert_eq!(c.network.hidden, vec![32, 64, 16]);
    assert_eq!(c.network.output_dim, None);
    assert_eq!(c.network.activation, Activation::Relu);
    assert!(c.network.batch_norm);
    assert_eq!((c.network.momentum, c.network.eps), (0.1, 1e-5));
    assert_eq!(c.network.init, Init::Uniform);
    assert_eq!(c.kernel, KernelKind::SquaredExponential);
    assert!(!c.training.full_batch);
    assert_eq!(c.training.batch_size, 64);
    assert_eq!(c.training.effective_learning_rate(), 1e-3);
    let full = TrainConfig {
        full_batch: true,
        ..TrainConfig::default()
    };
    assert_eq!(full.effective_learning_rate(), 1e-2);
    assert_eq!(c.training.weight_decay, 0.0);
    assert_eq!(c.training.validation_fraction, 0.0);
    assert!(c.training.early_stopping.is_none());
    assert!(c.standardize.inputs && c.standardize.targets);
    assert!(!c.shared_network);
    c.validate().unwrap();
    // 3-32-64-16-3 with batch norm: PyTorch's parameter count for the same network.
    let net = dkl::Mlp::new(3, &c.network).unwrap();
    assert_eq!(net.num_parameters(), 3555);
    assert_eq!(net.parameter_shapes().len(), 14);
}

#[test]
fn empty_and_partial_json_take_defaults() {
    let c: DklConfig = serde_json::from_str("{}").unwrap();
    assert_eq!(c, DklConfig::default());
    let c: DklConfig = serde_json::from_str(
        r#"{ "kernel": "matern52", "network": { "hidden": [8], "activation": "elu" },
             "standardize": { "inputs": false },
             "training": { "full_batch": true, "early_stopping": { "patience": 3 } } }"#,
    )
    .unwrap();
    assert_eq!(c.kernel, KernelKind::Matern52);
    assert_eq!(c.network.hidden, vec![8]);
    assert_eq!(c.network.activation, Activation::Elu);
    assert_eq!(c.network.momentum, 0.1);
    // A partial table keeps the other field's default (targets stay standardised).
    assert!(!c.standardize.inputs && c.standardize.targets);
    assert_eq!(
        c.training.early_stopping,
        Some(EarlyStopping {
            patience: 3,
            ..EarlyStopping::default()
        })
    );
    assert_eq!(c.training.effective_learning_rate(), 1e-2);
}

#[test]
fn default_round_trips() {
    let c = DklConfig::default();
    let s = serde_json::to_string(&c).unwrap();
    let back: DklConfig = serde_json::from_str(&s).unwrap();
    assert_eq!(back, c);
}

#[test]
fn unknown_fields_are_rejected_at_every_level() {
    for json in [
        r#"{ "kernal": "se" }"#,
        r#"{ "network": { "hiden": [3] } }"#,
        r#"{ "training": { "batchsize": 3 } }"#,
        r#"{ "training": { "early_stopping": { "patience": 2, "wait": 1 } } }"#,
        r#"{ "standardize": { "input": true } }"#,
    ] {
        let e = serde_json::from_str::<DklConfig>(json).unwrap_err().to_string();
        assert!(e.contains("unknown field"), "{json}: {e}");
    }
}

#[test]
fn validation_names_the_field() {
    let cases: Vec<(DklConfig, &str)> = vec![
        (
            DklConfig {
                network: NetworkConfig {
                    hidden: vec![4, 0],
                    ..NetworkConfig::default()
                },
                ..DklConfig::default()
            },
            "network.hidden",
        ),
        (
            DklConfig {
                network: NetworkConfig {
                    momentum: 0.0,
                    ..NetworkConfig::default()
                },
                ..DklConfig::default()
            },
            "network.momentum",
        ),
        (
            DklConfig {
                training: TrainConfig {
                    learning_rate: Some(-1.0),
                    ..TrainConfig::default()
                },
                ..DklConfig::default()
            },
            "training.learning_rate",
        ),
        (
            DklConfig {
                training: TrainConfig {
                    validation_fraction: 1.0,
                    ..TrainConfig::default()
                },
                ..DklConfig::default()
            },
            "training.validation_fraction",
        ),
        (
            DklConfig {
                training: TrainConfig {
                    batch_size: 0,
                    ..TrainConfig::default()
                },
                ..DklConfig::default()
            },
            "training.batch_size",
        ),
        (
            DklConfig {
                training: TrainConfig {
                    early_stopping: Some(EarlyStopping {
                        patience: 0,
                        ..EarlyStopping::default()
                    }),
                    ..TrainConfig::default()
                },
                ..DklConfig::default()
            },
            "training.early_stopping.patience",
        ),
    ];
    for (c, field) in cases {
        match c.validate() {
            Err(DklError::InvalidConfig { field: f, reason }) => {
                assert_eq!(f, field, "{reason}");
            }
            other => panic!("{field}: {other:?}"),
        }
    }
    let mut c = DklConfig::default();
    c.initial.noise_variance = Some(-1.0);
    assert!(c.validate().unwrap_err().to_string().contains("initial.noise_variance"));
}
