//! Choosing and disturbing a system from a config file: [`EnvConfig`].

use serde::{Deserialize, Serialize};

use crate::{
    ActionNoise, ActionRepeat, CartPole, CartPoleConfig, Env, EnvError, GymnasiumConfig, GymnasiumEnv,
    InitialStateRange, MountainCar, MountainCarConfig, ObservationNoise, Pendulum, PendulumConfig, Swimmer,
    SwimmerConfig, TimeLimit,
};

/// Which system, with its settings; tagged by `kind`
/// (`"mountain_car"`, `"pendulum"`, `"cart_pole"`, `"swimmer"`,
/// `"gymnasium"`). Each variant's struct rejects unknown fields and
/// defaults every missing one (except the Gymnasium `id`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum SystemConfig {
    /// [`MountainCar`].
    MountainCar(MountainCarConfig),
    /// [`Pendulum`].
    Pendulum(PendulumConfig),
    /// [`CartPole`].
    CartPole(CartPoleConfig),
    /// [`Swimmer`].
    Swimmer(SwimmerConfig),
    /// A Python Gymnasium environment through [`GymnasiumEnv`]
    /// (`{ kind = "gymnasium", id = "Swimmer-v5" }`). Building it starts
    /// the Python child, so `validate` does too.
    Gymnasium(GymnasiumConfig),
}

impl Default for SystemConfig {
    fn default() -> Self {
        Self::MountainCar(MountainCarConfig::default())
    }
}

/// What the end of an episode by `terminated` means for a system.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// The system reached its goal (mountain car at the flag).
    Goal,
    /// The system failed (Gymnasium's balancing and locomotion tasks: a
    /// pole that fell, a body that left its healthy range).
    Failure,
    /// The system never terminates an episode (pendulum, cart-pole and
    /// swimmer here: only a time limit ends them).
    Never,
}

impl SystemConfig {
    /// What `terminated` means for this system. Gymnasium's mountain-car
    /// tasks (ids starting `MountainCar`) terminate at the goal, its
    /// `Pendulum` never terminates, and every other Gymnasium task here
    /// (the balancing and MuJoCo locomotion tasks) terminates on failure;
    /// a user's own environment with another meaning names its success
    /// test in the config.
    pub fn termination(&self) -> Termination {
        match self {
            SystemConfig::MountainCar(_) => Termination::Goal,
            SystemConfig::Pendulum(_) | SystemConfig::CartPole(_) | SystemConfig::Swimmer(_) => Termination::Never,
            SystemConfig::Gymnasium(g) => {
                let name = g.id.rsplit(':').next().unwrap_or(&g.id);
                if name.starts_with("MountainCar") {
                    Termination::Goal
                } else if name.starts_with("Pendulum") || name.starts_with("Swimmer") {
                    Termination::Never
                } else {
                    Termination::Failure
                }
            }
        }
    }
}

/// A box `[low, high)` of internal states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateRange {
    /// Lower corner, in [`Env::state`] order.
    pub low: Vec<f64>,
    /// Upper corner.
    pub high: Vec<f64>,
}

/// The disturbances of the robustness experiments (thesis 4-3) and the
/// episode mechanics; the defaults change nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Disturbances {
    /// Half-width `sigma` of the uniform action noise (default 0: none).
    pub action_noise: f64,
    /// Half-width `sigma` of the uniform observation noise (default 0).
    pub observation_noise: f64,
    /// Per-component multipliers of `observation_noise`, one per
    /// observation component (default `None`: 1 on every component); a zero
    /// leaves that component clean.
    pub observation_noise_weights: Option<Vec<f64>>,
    /// Seed of the noise generators (default 0); each episode's noise is
    /// derived from it and the reset seed.
    pub noise_seed: u64,
    /// Replaces the system's initial-state distribution (default `None`).
    pub initial_state: Option<StateRange>,
    /// Each action is held for this many system steps (default 1).
    pub action_repeat: usize,
    /// Truncate episodes after this many (outer) steps (default `None`: the
    /// system's own limit).
    pub episode_length: Option<usize>,
}

impl Default for Disturbances {
    fn default() -> Self {
        Self {
            action_noise: 0.0,
            observation_noise: 0.0,
            observation_noise_weights: None,
            noise_seed: 0,
            initial_state: None,
            action_repeat: 1,
            episode_length: None,
        }
    }
}

/// A system and its disturbances, as read from a config file.
///
/// [`build`](EnvConfig::build) stacks, from the inside out: the system,
/// the initial-state range, action repeat, action noise, observation noise,
/// the episode length. Noise therefore disturbs each action the policy
/// gives (held over the repeat) and each observation it sees once.
///
/// ```
/// use envs::{Env, EnvConfig};
///
/// let text = r#"{
///     "system": { "kind": "pendulum", "max_episode_steps": 100 },
///     "disturbances": { "action_noise": 0.2, "action_repeat": 2 }
/// }"#;
/// let config: EnvConfig = serde_json::from_str(text).unwrap();
/// let mut env = config.build().unwrap();
/// env.reset(0).unwrap();
/// assert!((env.dt() - 0.1).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// The system.
    pub system: SystemConfig,
    /// Its disturbances (default: none).
    #[serde(default)]
    pub disturbances: Disturbances,
}

impl EnvConfig {
    /// Check every setting (by building the environment once).
    pub fn validate(&self) -> Result<(), EnvError> {
        self.build().map(|_| ())
    }

    /// The configured environment.
    pub fn build(&self) -> Result<Box<dyn Env>, EnvError> {
        let system: Box<dyn Env> = match &self.system {
            SystemConfig::MountainCar(c) => {
                check_limit(c.max_episode_steps)?;
                Box::new(MountainCar::with_config(*c))
            }
            SystemConfig::Pendulum(c) => {
                check_limit(c.max_episode_steps)?;
                Box::new(Pendulum::with_config(*c))
            }
            SystemConfig::CartPole(c) => Box::new(CartPole::with_config(*c)?),
            SystemConfig::Swimmer(c) => Box::new(Swimmer::with_config(*c)?),
            SystemConfig::Gymnasium(c) => Box::new(GymnasiumEnv::with_config(c.clone())?),
        };
        let d = &self.disturbances;
        let env: Box<dyn Env> = match &d.initial_state {
            Some(range) => Box::new(InitialStateRange::new(system, &range.low, &range.high)?),
            None => system,
        };
        let env = ActionRepeat::new(env, d.action_repeat)?;
        let env = ActionNoise::new(env, d.action_noise, d.noise_seed)?;
        let env = match &d.observation_noise_weights {
            Some(w) => ObservationNoise::with_weights(env, d.observation_noise, w, d.noise_seed)?,
            None => ObservationNoise::new(env, d.observation_noise, d.noise_seed)?,
        };
        Ok(match d.episode_length {
            Some(n) => Box::new(TimeLimit::new(env, n)?),
            None => Box::new(env),
        })
    }
}

fn check_limit(limit: Option<usize>) -> Result<(), EnvError> {
    if limit == Some(0) {
        Err(EnvError::ZeroCount {
            what: "max_episode_steps",
            value: 0,
        })
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_system_says_what_termination_means() {
        let gym = |id: &str| SystemConfig::Gymnasium(GymnasiumConfig::new(id));
        assert_eq!(SystemConfig::default().termination(), Termination::Goal);
        assert_eq!(
            SystemConfig::CartPole(CartPoleConfig::default()).termination(),
            Termination::Never
        );
        assert_eq!(gym("MountainCarContinuous-v0").termination(), Termination::Goal);
        assert_eq!(gym("InvertedPendulum-v5").termination(), Termination::Failure);
        assert_eq!(gym("Swimmer-v5").termination(), Termination::Never);
        assert_eq!(gym("Pendulum-v1").termination(), Termination::Never);
        assert_eq!(gym("my_module:MountainCarLike-v0").termination(), Termination::Goal);
    }

    fn parse(text: &str) -> Result<EnvConfig, serde_json::Error> {
        serde_json::from_str(text)
    }

    #[test]
    fn default_round_trips() {
        let config = EnvConfig::default();
        let text = serde_json::to_string(&config).unwrap();
        assert_eq!(parse(&text).unwrap(), config);
        for system in [
            SystemConfig::Pendulum(PendulumConfig::default()),
            SystemConfig::CartPole(CartPoleConfig::default()),
            SystemConfig::Swimmer(SwimmerConfig::default()),
        ] {
            let config = EnvConfig {
                system,
                disturbances: Disturbances {
                    initial_state: Some(StateRange {
                        low: vec![0.0],
                        high: vec![1.0],
                    }),
                    ..Default::default()
                },
            };
            let text = serde_json::to_string(&config).unwrap();
            assert_eq!(parse(&text).unwrap(), config);
        }
    }

    #[test]
    fn no_step_limit_survives_a_round_trip() {
        let limits = [None, Some(7)];
        for limit in limits {
            let system = SystemConfig::Pendulum(PendulumConfig {
                max_episode_steps: limit,
                ..PendulumConfig::default()
            });
            let config = EnvConfig {
                system,
                disturbances: Disturbances::default(),
            };
            let text = serde_json::to_string(&config).unwrap();
            assert_eq!(parse(&text).unwrap(), config, "{text}");
        }
        let text = r#"{"system": {"kind": "cart_pole", "max_episode_steps": "never"}}"#;
        let err = parse(text).unwrap_err().to_string();
        assert!(err.contains("\"never\"") && err.contains("\"none\""), "{err}");
    }

    #[test]
    fn unknown_fields_are_rejected_at_every_level() {
        assert!(parse(r#"{"system": {"kind": "mountain_car", "rounding": false}}"#).is_err());
        assert!(parse(r#"{"system": {"kind": "cart_pole"}, "noise": 1}"#).is_err());
        assert!(parse(r#"{"system": {"kind": "pendulum"}, "disturbances": {"sigma": 1}}"#).is_err());
        assert!(parse(r#"{"system": {"kind": "acrobot"}}"#).is_err());
        let c = parse(r#"{"system": {"kind": "cart_pole", "substeps": 10}}"#).unwrap();
        assert!(matches!(
            c.system,
            SystemConfig::CartPole(CartPoleConfig { substeps: 10, .. })
        ));
    }

    #[test]
    fn observation_noise_weights_are_built_and_checked() {
        let c = parse(
            r#"{"system": {"kind": "mountain_car"},
                "disturbances": {"observation_noise": 0.5, "observation_noise_weights": [1.0, 0.0]}}"#,
        )
        .unwrap();
        let mut env = c.build().unwrap();
        let obs = env.reset(3).unwrap();
        assert_eq!(obs[1], env.state()[1], "the velocity is observed clean");
        let bad = parse(
            r#"{"system": {"kind": "mountain_car"},
                "disturbances": {"observation_noise": 0.5, "observation_noise_weights": [1.0]}}"#,
        )
        .unwrap();
        let err = bad.build().err().expect("one weight for two observations");
        assert!(err.to_string().contains("observation_noise_weights"), "{err}");
    }

    #[test]
    fn gymnasium_and_swimmer_configs_parse() {
        let c = parse(r#"{"system": {"kind": "gymnasium", "id": "Swimmer-v5"}}"#).unwrap();
        assert_eq!(c.system, SystemConfig::Gymnasium(GymnasiumConfig::new("Swimmer-v5")));
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(parse(&text).unwrap(), c);
        assert!(parse(r#"{"system": {"kind": "gymnasium"}}"#).is_err());
        assert!(parse(r#"{"system": {"kind": "gymnasium", "id": "x", "seed": 1}}"#).is_err());
        let c = parse(r#"{"system": {"kind": "swimmer", "frame_skip": 2}}"#).unwrap();
        let env = c.build().unwrap();
        assert!((env.dt() - 0.02).abs() < 1e-15);
        assert!(parse(r#"{"system": {"kind": "swimmer", "gear": 1}}"#).is_err());
        let c = parse(r#"{"system": {"kind": "gymnasium", "id": "Swimmer-v5", "python": "/nonexistent/py"}}"#).unwrap();
        assert!(matches!(c.build(), Err(EnvError::PythonNotFound { .. })));
    }

    #[test]
    fn build_validates() {
        let mut config = EnvConfig::default();
        assert!(config.validate().is_ok());
        config.disturbances.action_noise = -1.0;
        assert!(matches!(config.validate(), Err(EnvError::InvalidSigma { .. })));
        config.disturbances.action_noise = 0.0;
        config.disturbances.initial_state = Some(StateRange {
            low: vec![0.0],
            high: vec![1.0],
        });
        assert!(matches!(config.validate(), Err(EnvError::RangeLength { .. })));
        config.disturbances.initial_state = None;
        config.disturbances.action_repeat = 0;
        assert!(config.validate().is_err());
        config.disturbances.action_repeat = 1;
        config.system = SystemConfig::MountainCar(MountainCarConfig {
            max_episode_steps: Some(0),
            ..Default::default()
        });
        assert!(config.validate().is_err());
    }

    #[test]
    fn the_default_builds_plain_mountain_car() {
        let mut built = EnvConfig::default().build().unwrap();
        let mut plain = MountainCar::new();
        assert_eq!(built.reset(3).unwrap(), plain.reset(3).unwrap());
        for a in [0.5, -2.0, 1.0] {
            assert_eq!(built.step(&[a]), plain.step(&[a]));
        }
    }

    #[test]
    fn episode_length_and_repeat() {
        let config = EnvConfig {
            system: SystemConfig::Pendulum(PendulumConfig::default()),
            disturbances: Disturbances {
                action_repeat: 4,
                episode_length: Some(10),
                ..Default::default()
            },
        };
        let mut env = config.build().unwrap();
        let t = crate::random_rollout(&mut env, 100, 0).unwrap();
        assert_eq!(t.len(), 10);
        assert!(t.truncated);
    }
}

/// Serde form of an episode's step limit (`max_episode_steps`): a count, or
/// the string `"none"` for no limit, so that a config written out and read
/// back keeps `None` (TOML has no null, and a left-out key takes the
/// default limit).
pub(crate) mod step_limit {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    #[serde(untagged)]
    enum Limit {
        Steps(usize),
        Word(String),
    }

    pub(crate) fn serialize<S: Serializer>(limit: &Option<usize>, s: S) -> Result<S::Ok, S::Error> {
        match limit {
            Some(n) => Limit::Steps(*n),
            None => Limit::Word("none".into()),
        }
        .serialize(s)
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
        match Limit::deserialize(d)? {
            Limit::Steps(n) => Ok(Some(n)),
            Limit::Word(w) if w == "none" => Ok(None),
            Limit::Word(w) => Err(serde::de::Error::custom(format!(
                "max_episode_steps is \"{w}\"; give a number of steps or \"none\""
            ))),
        }
    }
}
