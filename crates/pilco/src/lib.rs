//! The learning loop of DKL-PILCO (thesis Algorithm 5) and classic PILCO
//! (Algorithm 2), and the `pilco` program.
//!
//! A run is a [`RunConfig`] (read from TOML, every unknown key an error)
//! driven by a [`Learner`]: random trials, then iterations of model
//! training, policy optimisation through the predicted belief
//! ([`Planner`]) and a trial on the system. Every iteration writes the
//! data, the policy, the model and the metrics to the run directory
//! ([`RunDir`]) atomically, so `pilco run --resume` continues an
//! interrupted run and reproduces the uninterrupted one.
//!
//! ```
//! use pilco::{Learner, RunConfig};
//! use ad_core::optim::Control;
//!
//! let mut config = RunConfig::mountain_car_dkl(); // configs/mountain_car_dkl.toml
//! config.task.iterations = 1;
//! config.task.random_rollout_steps = 20;
//! config.task.episode_steps = 20;
//! config.planning.horizon = Some(5);
//! if let pilco::OptimizerConfig::Adam(a) = &mut config.planning.optimiser {
//!     a.max_iters = 3;
//! }
//! let mut learner = Learner::new(config, None)?;
//! learner.run(None, &mut |_| Control::Continue)?;
//! assert_eq!(learner.metrics().len(), 2); // random trials + one iteration
//! # Ok::<(), pilco::PilcoError>(())
//! ```
//!
//! Dependencies:
//! - `ad-core`, `gp`, `dkl`, `ut`, `mm`, `policies`, `envs`: the parts being tied together
//!   (`ut` and `mm` are the two propagators a config chooses between, or
//!   combines: `mm`'s exact policy moments before `ut`'s model stage).
//! - `faer`: the matrices they exchange (and the QR factorisation of the
//!   random rotations of the model stage's turned points).
//! - `rand`, `rand_xoshiro`: the seeded generator of those rotations and of
//!   the draws of random symmetric points (`propagation.model_stage.points`).
//! - `serde`, `serde_json`, `toml`: configs, run directories, metrics.
//! - `thiserror`: the [`PilcoError`] type.
//! - `plotters`: the figures of a run ([`figures`]: return per iteration,
//!   predicted against real trajectories with the 95% band) and of a
//!   summary of many (learning curves with their spread over seeds).
//! - `rayon`: a thread pool per sweep cell ([`sweep`]), so that cells run
//!   side by side share the cores instead of each claiming all of them
//!   for its model training (`gp` and `dkl` train outputs on rayon).
//! - `crc`: the masked CRC-32C checksums of TensorBoard's event-file
//!   records ([`tensorboard`]).
//! - `clap`, `indicatif`, `anyhow` (optional, the `cli` feature, on by
//!   default): the `pilco` program's command line, progress bars and
//!   top-level error plumbing. The library uses none of them; build it with
//!   `default-features = false` to leave them out.

mod config;
mod error;
mod features;
pub mod figures;
mod filter;
mod learner;
mod metrics;
mod model;
mod planner;
mod prediction;
mod propagators;
mod rotation;
mod run_dir;
mod success;
pub mod summary;
pub mod sweep;
pub mod tensorboard;

/// The optimiser of the policy (`planning.optimiser`), ad-core's.
pub use ad_core::optim::OptimizerConfig;
pub use config::{
    DklModelConfig, FeatureConfig, FeatureModelStage, LoggingConfig, MOUNTAIN_CAR_DKL, MmPropagationConfig,
    ModelConfig, ModelStage, PlanningConfig, PolicyStage, PropagationConfig, ReadingNoise, RewardFeatures,
    RolloutConfig, RunConfig, SeGpModelConfig, StagePoints, StateModelStage, SuccessConfig, TaskConfig,
    UnscentedPoints, UtPropagationConfig,
};
pub use error::{PilcoError, Result, Stage};
pub use features::Features;
pub use filter::{BeliefFilter, run_filtered_policy_on, uniform_noise_variance};
pub use learner::{Event, Learner, run_policy_on, training_data};
pub use metrics::IterationMetrics;
pub use model::{DynamicsModel, ModelObserver, ModelProgress, ModelReport};
pub use planner::{ObjectiveError, PlanReport, Planner, PredictedTrajectory};
pub use prediction::PredictionComparison;
pub use run_dir::{RUN_FORMAT, RUN_VERSION, RunDir, RunInfo};
pub use success::succeeded;
