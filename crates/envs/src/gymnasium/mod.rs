//! A bridge to Python Gymnasium environments: [`GymnasiumEnv`] runs one in
//! a child process and drives it through [`Env`].
//!
//! The child is `python -c <bridge.py>` (the script ships inside the crate)
//! speaking a line-based JSON protocol on its stdin and stdout: `make(id,
//! kwargs)`, `reset(seed)`, `reset_to(state)`, `step(action)`, `close`
//! (the script's docstring lists the messages). Floats cross as JSON
//! numbers in their shortest round-trip form (Python's `repr`, Rust's
//! `serde_json` with `float_roundtrip`), so every `f64` arrives bit for bit;
//! non-finite values travel as `"NaN"`, `"Infinity"`, `"-Infinity"`.
//!
//! Every read waits at most [`GymnasiumConfig::timeout_secs`] (a reader
//! thread feeds a channel read with `recv_timeout`), so a hung or dead
//! child is an error, never a hang: [`EnvError::BridgeTimeout`] (the child
//! is then stopped), [`EnvError::BridgeChildExited`] (with the step it died
//! in and the end of its stderr), [`EnvError::BridgeMalformedReply`].
//! Setting up names what is missing: [`EnvError::PythonNotFound`],
//! [`EnvError::PythonModuleMissing`] (with the `pip install` command),
//! [`EnvError::UnknownGymnasiumEnv`], [`EnvError::UnsupportedGymnasiumEnv`].
//!
//! The interpreter is [`GymnasiumConfig::python`], else the environment
//! variable `PILCO_PYTHON`, else `python3`.

mod protocol;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};

use crate::EnvError;
use crate::env::{Bounds, Env, Episode, StepOutcome, check_action, check_observation_buffer, check_state};
use protocol::{Connection, flag, numbers, scalar};

/// The environment variable naming the bridge's Python interpreter.
pub const PYTHON_ENV_VAR: &str = "PILCO_PYTHON";

/// The interpreter used when neither the config nor `PILCO_PYTHON` names one.
pub const DEFAULT_PYTHON: &str = "python3";

/// Which Python Gymnasium environment to run and how; `kind = "gymnasium"`
/// in an [`EnvConfig`](crate::EnvConfig).
///
/// ```
/// let config: envs::GymnasiumConfig =
///     serde_json::from_str(r#"{ "id": "Swimmer-v5", "kwargs": { "reset_noise_scale": 0.05 } }"#)
///         .unwrap();
/// assert_eq!(config.timeout_secs, 60.0);
/// assert!(config.python.is_none());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GymnasiumConfig {
    /// The id given to `gymnasium.make` (`"Swimmer-v5"`,
    /// `"MountainCarContinuous-v0"`, `"my_module:MyEnv-v0"`, ...).
    pub id: String,
    /// Keyword arguments of `gymnasium.make` (default none).
    #[serde(default)]
    pub kwargs: BTreeMap<String, Value>,
    /// The Python interpreter (default: `PILCO_PYTHON`, else `python3`).
    #[serde(default)]
    pub python: Option<String>,
    /// Directories put in front of the child's `PYTHONPATH` (default none),
    /// for environments defined in the user's own modules.
    #[serde(default)]
    pub python_path: Vec<PathBuf>,
    /// Longest wait for any reply, in seconds (default 60: `make` may
    /// import heavy modules such as `mujoco`).
    #[serde(default = "default_timeout")]
    pub timeout_secs: f64,
}

fn default_timeout() -> f64 {
    60.0
}

impl GymnasiumConfig {
    /// The config for `id` with every default.
    pub fn new(id: impl Into<String>) -> Self {
        Self {
            id: id.into(),
            kwargs: BTreeMap::new(),
            python: None,
            python_path: Vec::new(),
            timeout_secs: default_timeout(),
        }
    }

    /// The interpreter to run: `python`, else `PILCO_PYTHON`, else `python3`.
    pub fn interpreter(&self) -> String {
        self.python
            .clone()
            .or_else(|| std::env::var(PYTHON_ENV_VAR).ok().filter(|s| !s.is_empty()))
            .unwrap_or_else(|| DEFAULT_PYTHON.to_string())
    }

    /// Check the settings that can be checked without Python.
    pub fn validate(&self) -> Result<(), EnvError> {
        if !(self.timeout_secs.is_finite() && self.timeout_secs > 0.0) {
            return Err(EnvError::InvalidParameter {
                name: "timeout_secs",
                value: self.timeout_secs,
                reason: "must be finite and positive",
            });
        }
        Ok(())
    }
}

/// How the bridge reads and sets the environment's internal state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum StateKind {
    /// A MuJoCo environment: `qpos ++ qvel`, set with
    /// `env.unwrapped.set_state(qpos, qvel)`.
    Mujoco,
    /// A classic-control environment: `env.unwrapped.state`, set by
    /// assignment (mountain car, pendulum, cart-pole).
    Attribute,
    /// Neither: the state is the observation and cannot be set
    /// ([`Env::reset_to`] is [`EnvError::UnsupportedGymnasiumEnv`]).
    Observation,
}

/// Versions reported by the child.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PythonVersions {
    /// Python's version.
    pub python: String,
    /// Gymnasium's version.
    pub gymnasium: String,
    /// NumPy's version.
    pub numpy: String,
}

/// A Python Gymnasium environment in a child process, as an [`Env`].
///
/// - The spaces come from the environment (`Box` spaces only, flattened):
///   [`Env::action_bounds`] and [`Env::observation_bounds`] are its
///   `action_space` and `observation_space` bounds as `f64`.
/// - [`Env::dt`] is `env.unwrapped.dt` where it exists (MuJoCo
///   environments, pendulum), else 1 (one step).
/// - [`Env::state`] is `qpos ++ qvel` for MuJoCo environments,
///   `env.unwrapped.state` for classic control, else the observation (see
///   [`StateKind`]). `make` resets once with seed 0 to learn its size.
/// - [`Env::reset`] is `env.reset(seed=seed)`; [`Env::reset_to`] is
///   `env.reset()` followed by setting the state, and returns
///   `env.unwrapped._get_obs()` (or the state cast to the observation's
///   dtype, as mountain car observes it).
/// - [`Env::step`] passes the action as `float64` (no rounding to the
///   space's dtype, so the child sees exactly the numbers given) and
///   returns Gymnasium's reward and flags; actions outside the bounds are
///   the environment's to clip, as in Gymnasium. Truncation is Gymnasium's
///   own time limit.
///
/// Dropping the environment closes the child (it is stopped if it does not
/// exit within a second); [`close`](GymnasiumEnv::close) does so and
/// reports errors.
///
/// ```no_run
/// use envs::{Env, GymnasiumEnv};
///
/// # fn main() -> Result<(), envs::EnvError> {
/// let mut env = GymnasiumEnv::new("MountainCarContinuous-v0")?;
/// let obs = env.reset(0)?;
/// let step = env.step(&[0.5])?;
/// assert_eq!(obs.len(), step.observation.len());
/// env.close()?;
/// # Ok(())
/// # }
/// ```
#[derive(Debug)]
pub struct GymnasiumEnv {
    config: GymnasiumConfig,
    connection: Connection,
    versions: PythonVersions,
    kind: StateKind,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
    obs_low: Vec<f64>,
    obs_high: Vec<f64>,
    state_dim: usize,
    dt: f64,
    state: Vec<f64>,
    episode: Episode,
}

impl GymnasiumEnv {
    /// Run `gymnasium.make(id)` in a child process.
    pub fn new(id: &str) -> Result<Self, EnvError> {
        Self::with_config(GymnasiumConfig::new(id))
    }

    /// Start the child and make the configured environment.
    pub fn with_config(config: GymnasiumConfig) -> Result<Self, EnvError> {
        config.validate()?;
        let interpreter = config.interpreter();
        let timeout = Duration::from_secs_f64(config.timeout_secs);
        let (mut connection, hello) = Connection::spawn(&config.id, &interpreter, &config.python_path, timeout)?;
        let text = |key: &str| hello.get(key).and_then(Value::as_str).unwrap_or("?").to_string();
        let versions = PythonVersions {
            python: text("python"),
            gymnasium: text("gymnasium"),
            numpy: text("numpy"),
        };
        let kwargs: Map<String, Value> = config.kwargs.clone().into_iter().collect();
        let made = connection.request(&json!({"cmd": "make", "id": config.id, "kwargs": kwargs}), "make", 0)?;
        let parsed = (|| -> Result<_, String> {
            let action_low = numbers(&made, "action_low", None)?;
            let action_high = numbers(&made, "action_high", Some(action_low.len()))?;
            let obs_low = numbers(&made, "obs_low", None)?;
            let obs_high = numbers(&made, "obs_high", Some(obs_low.len()))?;
            let kind = match made.get("state_kind").and_then(Value::as_str) {
                Some("mujoco") => StateKind::Mujoco,
                Some("attribute") => StateKind::Attribute,
                Some("observation") => StateKind::Observation,
                _ => return Err("`state_kind` is not one of mujoco, attribute, observation".into()),
            };
            let state_dim = made
                .get("state_dim")
                .and_then(Value::as_u64)
                .map(|n| n as usize)
                .unwrap_or(obs_low.len());
            let dt = scalar(&made, "dt")?;
            Ok((action_low, action_high, obs_low, obs_high, kind, state_dim, dt))
        })();
        let (action_low, action_high, obs_low, obs_high, kind, state_dim, dt) = match parsed {
            Ok(p) => p,
            Err(reason) => {
                let e = connection.malformed("make", &reason, &Value::Object(made).to_string());
                return Err(connection.fail(e));
            }
        };
        let state_dim = if kind == StateKind::Observation {
            obs_low.len()
        } else {
            state_dim
        };
        Ok(Self {
            config,
            connection,
            versions,
            kind,
            action_low,
            action_high,
            obs_low,
            obs_high,
            state_dim,
            dt,
            state: vec![0.0; state_dim],
            episode: Episode::new(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &GymnasiumConfig {
        &self.config
    }

    /// Versions of Python, Gymnasium and NumPy in the child.
    pub fn versions(&self) -> &PythonVersions {
        &self.versions
    }

    /// How the internal state is read and set.
    pub fn state_kind(&self) -> StateKind {
        self.kind
    }

    /// Close the environment and end the child, reporting any error. (Drop
    /// does the same, silently.)
    pub fn close(mut self) -> Result<(), EnvError> {
        self.connection.shutdown()
    }

    /// Parse the observation and state of a reset or step reply.
    fn take_observation(&mut self, reply: &Map<String, Value>, during: &str) -> Result<Vec<f64>, EnvError> {
        let parsed = numbers(reply, "obs", Some(self.obs_low.len())).and_then(|obs| {
            let state = match self.kind {
                StateKind::Observation => obs.clone(),
                _ => numbers(reply, "state", Some(self.state_dim))?,
            };
            Ok((obs, state))
        });
        match parsed {
            Ok((obs, state)) => {
                self.state = state;
                Ok(obs)
            }
            Err(reason) => {
                let reply = Value::Object(reply.clone()).to_string();
                let e = self.connection.malformed(during, &reason, &reply);
                Err(self.connection.fail(e))
            }
        }
    }
}

impl Env for GymnasiumEnv {
    fn obs_dim(&self) -> usize {
        self.obs_low.len()
    }

    fn action_dim(&self) -> usize {
        self.action_low.len()
    }

    fn state_dim(&self) -> usize {
        self.state_dim
    }

    fn action_bounds(&self) -> Bounds<'_> {
        Bounds {
            low: &self.action_low,
            high: &self.action_high,
        }
    }

    fn observation_bounds(&self) -> Option<Bounds<'_>> {
        Some(Bounds {
            low: &self.obs_low,
            high: &self.obs_high,
        })
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
        let reply = self
            .connection
            .request(&json!({"cmd": "reset", "seed": seed}), "reset", self.episode.steps())?;
        let obs = self.take_observation(&reply, "reset")?;
        self.episode.begin();
        Ok(obs)
    }

    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
        check_state(state, self.state_dim)?;
        if self.kind == StateKind::Observation {
            return Err(EnvError::UnsupportedGymnasiumEnv {
                id: self.config.id.clone(),
                reason: "its state cannot be set (no set_state, no state attribute)".to_string(),
            });
        }
        let reply = self.connection.request(
            &json!({"cmd": "reset_to", "state": state}),
            "reset_to",
            self.episode.steps(),
        )?;
        let obs = self.take_observation(&reply, "reset_to")?;
        self.episode.begin();
        Ok(obs)
    }

    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
        check_action(action, self.action_dim())?;
        check_observation_buffer(observation, self.obs_dim())?;
        self.episode.check_running()?;
        let last_step = self.episode.steps();
        let during = format!("step {}", last_step + 1);
        let reply = self
            .connection
            .request(&json!({"cmd": "step", "action": action}), &during, last_step)?;
        let flags = (|| -> Result<_, String> {
            Ok((
                scalar(&reply, "reward")?,
                flag(&reply, "terminated")?,
                flag(&reply, "truncated")?,
            ))
        })();
        let (reward, terminated, truncated) = match flags {
            Ok(f) => f,
            Err(reason) => {
                let text = Value::Object(reply).to_string();
                let e = self.connection.malformed(&during, &reason, &text);
                return Err(self.connection.fail(e));
            }
        };
        let obs = self.take_observation(&reply, &during)?;
        observation.copy_from_slice(&obs);
        self.episode.record(terminated, None);
        let outcome = StepOutcome {
            reward,
            terminated,
            truncated,
        };
        self.episode.end_if(&outcome);
        Ok(outcome)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_defaults_and_checks() {
        let c: GymnasiumConfig = serde_json::from_str(r#"{"id": "Pendulum-v1"}"#).unwrap();
        assert_eq!(c, GymnasiumConfig::new("Pendulum-v1"));
        assert!(serde_json::from_str::<GymnasiumConfig>(r#"{"id": "x", "seed": 1}"#).is_err());
        let mut c = GymnasiumConfig::new("x");
        c.python = Some("/opt/py".into());
        assert_eq!(c.interpreter(), "/opt/py");
        c.timeout_secs = 0.0;
        assert!(matches!(
            c.validate(),
            Err(EnvError::InvalidParameter {
                name: "timeout_secs",
                ..
            })
        ));
    }

    #[test]
    fn a_missing_interpreter_is_named() {
        let mut c = GymnasiumConfig::new("MountainCarContinuous-v0");
        c.python = Some("/nonexistent/pilco-python3".into());
        match GymnasiumEnv::with_config(c) {
            Err(EnvError::PythonNotFound { interpreter, .. }) => {
                assert_eq!(interpreter, "/nonexistent/pilco-python3")
            }
            other => panic!("{other:?}"),
        }
    }
}
