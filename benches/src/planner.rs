//! The planner's objective as the learner evaluates it, set up through the
//! program's own entry points only: a shipped config read as `pilco run`
//! reads it ([`RunConfig::from_file`]), the [`Learner`]'s random trial, the
//! dynamics model trained on its data as an iteration trains it
//! ([`DynamicsModel::train`]), and the learner's [`Planner`] for that model,
//! at the policy the first policy optimisation starts from.

use std::path::Path;

use ad_core::optim::Control;
use pilco::{DynamicsModel, Learner, Planner, Result, RunConfig};
use policies::{AnyPolicy, Policy};

/// A learner after its random trial and the model trained on that trial:
/// what the first policy optimisation of a run works with.
pub struct PlannerCase {
    learner: Learner,
    model: DynamicsModel,
    theta: Vec<f64>,
}

impl PlannerCase {
    /// The case of the shipped config `configs/<name>`.
    pub fn shipped(name: &str) -> Result<Self> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs").join(name);
        Self::new(RunConfig::from_file(&path)?)
    }

    /// The case of `config`: its random trial(s), then its model trained
    /// on them (seeded as the first learned iteration).
    pub fn new(config: RunConfig) -> Result<Self> {
        let seed = config.seed;
        let mut learner = Learner::new(config, None)?;
        learner.run(Some(1), &mut |_| Control::Continue)?;
        let (x, y) = learner.training_data()?;
        let (model, _) = DynamicsModel::train(&learner.config().model, &x, &y, seed)?;
        let theta = learner.policy().params();
        Ok(Self { learner, model, theta })
    }

    /// The planner of the run for the trained model (one per benchmark,
    /// as one policy optimisation keeps one).
    pub fn planner(&self) -> Planner<'_> {
        self.learner.planner(&self.model)
    }

    /// The policy being optimised.
    pub fn policy(&self) -> &AnyPolicy {
        self.learner.policy()
    }

    /// Its parameters, where the optimisation starts.
    pub fn theta(&self) -> &[f64] {
        &self.theta
    }
}
