//! The one error type of `pilco`.

use std::path::PathBuf;

/// Which part of an iteration failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Collecting a trial on the environment.
    Interaction,
    /// Training the dynamics model.
    ModelTraining,
    /// Optimising the policy through the predicted trajectory.
    PolicyOptimisation,
    /// Evaluating a policy.
    Evaluation,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Stage::Interaction => "interaction",
            Stage::ModelTraining => "model training",
            Stage::PolicyOptimisation => "policy optimisation",
            Stage::Evaluation => "evaluation",
        })
    }
}

/// Everything that can go wrong in a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PilcoError {
    /// A config file that does not parse (unknown key, wrong type...).
    #[error("config {path}: {message}")]
    ConfigParse {
        /// The file (or `<default>`).
        path: String,
        /// What the parser said, with the key and position.
        message: String,
    },
    /// A config value that parses but is not allowed.
    #[error("config key `{key}`: {message}")]
    ConfigValue {
        /// The key, as `section.key`.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// A file or directory that could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A file that exists but whose content is wrong.
    #[error("{}: {message}", path.display())]
    CorruptFile {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A run directory that cannot be used as asked.
    #[error("run directory {}: {message}", path.display())]
    RunDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A sweep that cannot be laid out or run as asked.
    #[error("sweep {}: {message}", path.display())]
    Sweep {
        /// The sweep file or directory.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A figure that could not be drawn or written.
    #[error("figure {}: {message}", path.display())]
    Figure {
        /// The file.
        path: PathBuf,
        /// What plotters said.
        message: String,
    },
    /// A failure inside an iteration; every file written before it is kept.
    #[error("iteration {iteration}, {stage}: {message}")]
    Stage {
        /// The iteration (0 is the initial random trials).
        iteration: usize,
        /// The stage.
        stage: Stage,
        /// What went wrong, with the cause.
        message: String,
    },
    /// A bad input to, or a failure of, the observation filter
    /// ([`BeliefFilter`](crate::BeliefFilter)).
    #[error("state filter: {message}")]
    Filter {
        /// What is wrong.
        message: String,
    },
    /// An environment error outside an iteration.
    #[error(transparent)]
    Env(#[from] envs::EnvError),
    /// A policy error outside an iteration.
    #[error(transparent)]
    Policy(#[from] policies::PolicyError),
    /// A GP error outside an iteration.
    #[error(transparent)]
    Gp(#[from] gp::GpError),
    /// A deep-kernel error outside an iteration.
    #[error(transparent)]
    Dkl(#[from] dkl::DklError),
    /// A propagation error outside an iteration.
    #[error(transparent)]
    Ut(#[from] ut::UtError),
    /// A tape or optimiser error outside an iteration.
    #[error(transparent)]
    Ad(#[from] ad_core::AdError),
}

impl PilcoError {
    /// Wraps an error as the failure of `stage` in `iteration`.
    pub fn at(iteration: usize, stage: Stage, err: impl std::fmt::Display) -> Self {
        PilcoError::Stage {
            iteration,
            stage,
            message: err.to_string(),
        }
    }

    /// The error of an I/O operation on `path` (for `map_err`).
    pub fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| PilcoError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    /// A bad config value.
    pub fn value(key: impl Into<String>, message: impl Into<String>) -> Self {
        PilcoError::ConfigValue {
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Parses TOML `text` (from `origin`, named in the error) into `T`, the
/// parser's message on one line; no validation.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, origin: &str) -> Result<T> {
    toml::from_str(text).map_err(|e| PilcoError::ConfigParse {
        path: origin.to_string(),
        message: e.to_string().trim_end().replace('\n', " "),
    })
}

/// Result alias of this crate.
pub type Result<T, E = PilcoError> = std::result::Result<T, E>;
