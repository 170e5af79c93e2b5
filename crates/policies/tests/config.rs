//! Policy configs: TOML parsing, defaults, unknown keys and bad values.

use policies::{
    Activation, LinearConfig, MlpConfig, PolicyConfig, PolicyError, RbfConfig, RbfWeights, Squash, StateDistribution,
};

#[derive(serde::Deserialize)]
struct File {
    policy: PolicyConfig,
}

fn parse(toml_text: &str) -> Result<PolicyConfig, toml::de::Error> {
    toml::from_str::<File>(toml_text).map(|f| f.policy)
}

#[test]
fn every_kind_parses_from_toml() {
    let rbf = parse(
        "[policy]\nkind = \"rbf\"\nnum_basis = 10\nsquash = \"sin\"\nweights = \"direct\"\n\
         target_noise = 1e-3\ninit_lengthscale = 2.0\ninit_target_std = 0.5\n",
    )
    .unwrap();
    assert_eq!(
        rbf,
        PolicyConfig::Rbf(RbfConfig {
            num_basis: 10,
            squash: Squash::Sin,
            weights: RbfWeights::Direct,
            target_noise: 1e-3,
            init_lengthscale: 2.0,
            init_target_std: 0.5,
        })
    );
    let linear = parse("[policy]\nkind = \"linear\"\nsquash = \"none\"\n").unwrap();
    assert_eq!(
        linear,
        PolicyConfig::Linear(LinearConfig {
            squash: Squash::None,
            ..LinearConfig::default()
        })
    );
    let mlp = parse("[policy]\nkind = \"mlp\"\nhidden = [8, 4]\nactivation = \"relu\"\n").unwrap();
    assert_eq!(
        mlp,
        PolicyConfig::Mlp(MlpConfig {
            hidden: vec![8, 4],
            activation: Activation::Relu,
            squash: Squash::Tanh,
        })
    );
}

#[test]
fn kind_alone_gives_the_documented_defaults() {
    assert_eq!(
        parse("[policy]\nkind = \"rbf\"\n").unwrap(),
        PolicyConfig::Rbf(RbfConfig::default())
    );
    let d = RbfConfig::default();
    assert_eq!(
        (d.num_basis, d.squash, d.weights),
        (50, Squash::Tanh, RbfWeights::PseudoTargets)
    );
    assert_eq!(
        (d.target_noise, d.init_lengthscale, d.init_target_std),
        (1e-4, 1.0, 0.1)
    );
    assert_eq!(MlpConfig::default().hidden, vec![32, 32]);
    assert_eq!(LinearConfig::default().init_std, 0.1);
    assert_eq!(PolicyConfig::default(), PolicyConfig::Rbf(RbfConfig::default()));
}

#[test]
fn defaults_round_trip_through_toml_and_json() {
    for c in [
        PolicyConfig::Rbf(RbfConfig::default()),
        PolicyConfig::Linear(LinearConfig::default()),
        PolicyConfig::Mlp(MlpConfig::default()),
    ] {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            policy: &'a PolicyConfig,
        }
        let text = toml::to_string(&Out { policy: &c }).unwrap();
        assert_eq!(parse(&text).unwrap(), c, "{text}");
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<PolicyConfig>(&json).unwrap(), c);
        c.validate().unwrap();
    }
}

#[test]
fn unknown_keys_and_kinds_are_errors() {
    let err = parse("[policy]\nkind = \"rbf\"\nnum_basiss = 3\n").unwrap_err();
    assert!(err.to_string().contains("num_basiss"), "{err}");
    let err = parse("[policy]\nkind = \"mlp\"\nhidden = [3]\nsquash = \"cubic\"\n").unwrap_err();
    assert!(err.to_string().contains("cubic"), "{err}");
    let err = parse("[policy]\nkind = \"gp\"\n").unwrap_err();
    assert!(err.to_string().contains("gp"), "{err}");
    assert!(parse("[policy]\nnum_basis = 3\n").is_err());
}

fn key_of(e: PolicyError) -> &'static str {
    match e {
        PolicyError::InvalidConfig { key, .. } => key,
        other => panic!("not a config error: {other}"),
    }
}

#[test]
fn bad_values_name_the_key() {
    let init = StateDistribution::diagonal(vec![0.0], &[1.0]).unwrap();
    let cases: Vec<(PolicyConfig, &str)> = vec![
        (
            PolicyConfig::Rbf(RbfConfig {
                num_basis: 0,
                ..Default::default()
            }),
            "rbf.num_basis",
        ),
        (
            PolicyConfig::Rbf(RbfConfig {
                target_noise: 0.0,
                ..Default::default()
            }),
            "rbf.target_noise",
        ),
        (
            PolicyConfig::Rbf(RbfConfig {
                init_lengthscale: 1e-4,
                ..Default::default()
            }),
            "rbf.init_lengthscale",
        ),
        (
            PolicyConfig::Rbf(RbfConfig {
                init_target_std: f64::NAN,
                ..Default::default()
            }),
            "rbf.init_target_std",
        ),
        (
            PolicyConfig::Linear(LinearConfig {
                init_std: -1.0,
                ..Default::default()
            }),
            "linear.init_std",
        ),
        (
            PolicyConfig::Mlp(MlpConfig {
                hidden: vec![4, 0],
                ..Default::default()
            }),
            "mlp.hidden",
        ),
    ];
    for (c, key) in cases {
        let err = c.validate().unwrap_err();
        assert!(err.to_string().contains(key), "{err}");
        assert_eq!(key_of(err), key);
        assert_eq!(key_of(c.build(&[1.0], &init, 0).unwrap_err()), key);
    }
    for bad in [&[][..], &[0.0][..], &[f64::INFINITY][..], &[-1.0][..]] {
        let err = PolicyConfig::default().build(bad, &init, 0).unwrap_err();
        assert_eq!(key_of(err), "action_max");
    }
}
