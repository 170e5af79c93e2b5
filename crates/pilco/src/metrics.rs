//! Per-iteration metrics, written as CSV and JSON after every iteration.

use serde::{Deserialize, Serialize};

/// What one iteration achieved (iteration 0 is the random trials).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IterationMetrics {
    /// The iteration.
    pub iteration: usize,
    /// Trials on the system so far, random ones included.
    pub trials: usize,
    /// Of which random.
    pub random_trials: usize,
    /// Transitions the model was (or will be) trained on.
    pub data_size: usize,
    /// Steps taken on the system so far.
    pub interaction_steps: usize,
    /// Seconds of simulated interaction so far (steps times the control period).
    pub interaction_seconds: f64,
    /// The environment's own return of this iteration's trial.
    pub real_return: f64,
    /// The predicted objective `J = sum_{t=1..T} E[r(x_t)]` of the policy
    /// that was run (`None` for the random trials).
    pub predicted_return: Option<f64>,
    /// Whether this iteration's trial solved the task.
    pub success: bool,
    /// Seconds spent training the model.
    pub model_seconds: f64,
    /// Seconds spent optimising the policy.
    pub policy_seconds: f64,
    /// Wall-clock seconds of the whole iteration.
    pub seconds: f64,
    /// Predicted covariances given moment matching's minimal repair during
    /// the policy optimisation (`MmPropagationConfig::repair_tolerance`;
    /// always 0 with the unscented transform).
    #[serde(default)]
    pub covariance_repairs: usize,
    /// Iterations of the policy optimiser, all starts (0 for the random
    /// trials).
    #[serde(default)]
    pub policy_iterations: usize,
    /// Why the winning policy optimisation stopped (empty for the random
    /// trials).
    #[serde(default)]
    pub policy_stop: String,
}

impl IterationMetrics {
    /// The CSV header matching [`to_csv_row`](Self::to_csv_row).
    pub const CSV_HEADER: &'static str = "iteration,trials,random_trials,data_size,interaction_steps,interaction_seconds,real_return,predicted_return,success,model_seconds,policy_seconds,seconds,covariance_repairs,policy_iterations,policy_stop";

    /// One CSV row.
    pub fn to_csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{:.3},{:.3},{:.3},{},{},{}",
            self.iteration,
            self.trials,
            self.random_trials,
            self.data_size,
            self.interaction_steps,
            self.interaction_seconds,
            self.real_return,
            self.predicted_return.map_or(String::new(), |p| p.to_string()),
            self.success,
            self.model_seconds,
            self.policy_seconds,
            self.seconds,
            self.covariance_repairs,
            self.policy_iterations,
            // The stop reasons are short phrases; keep the CSV one field.
            self.policy_stop.replace(',', ";")
        )
    }

    /// A whole CSV file.
    pub fn to_csv(all: &[IterationMetrics]) -> String {
        let mut s = String::from(Self::CSV_HEADER);
        s.push('\n');
        for m in all {
            s.push_str(&m.to_csv_row());
            s.push('\n');
        }
        s
    }
}
