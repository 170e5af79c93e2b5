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
    /// Which start of the policy optimisation won (0: the warm start from
    /// the previous policy, `r` the `r`-th random restart; `None` for the
    /// random trials).
    #[serde(default)]
    pub policy_best_start: Option<usize>,
    /// Whether the loop went back to the previous policy after this
    /// iteration's trial (`TaskConfig::keep_successful_policy`: the new
    /// policy failed where the previous one had succeeded).
    #[serde(default)]
    pub kept_previous_policy: bool,
    /// The starts of the policy optimisation cut short by a failed
    /// evaluation of the objective, each as `start k: <error>`
    /// ([`crate::PlanReport::failures`]; the run goes on with the best
    /// iterate evaluated, or the previous policy).
    #[serde(default)]
    pub policy_failures: Vec<String>,
    /// The model's final training objective, summed over its outputs (the
    /// negative log marginal likelihood, or its penalised form; `None` for
    /// the random trials).
    #[serde(default)]
    pub model_objective: Option<f64>,
    /// The largest condition number of the predicted state covariance over
    /// the horizon, for the policy that was run reading the state itself
    /// (`None` for the random trials, or when that prediction failed).
    #[serde(default)]
    pub condition_number: Option<f64>,
    /// Why the model training failed, when it did (numerical trouble
    /// beyond the jitter policy's repair): the iteration optimised the
    /// policy with the previous model, or, with none yet, ran the current
    /// policy again; the run went on.
    #[serde(default)]
    pub model_failure: Option<String>,
}

impl IterationMetrics {
    /// The CSV header matching [`to_csv_row`](Self::to_csv_row).
    pub const CSV_HEADER: &'static str = "iteration,trials,random_trials,data_size,interaction_steps,interaction_seconds,real_return,predicted_return,success,model_seconds,policy_seconds,seconds,covariance_repairs,policy_iterations,policy_stop,policy_best_start,kept_previous_policy,policy_failures,model_objective,condition_number,model_failed";

    /// One CSV row.
    pub fn to_csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{:.3},{:.3},{:.3},{},{},{},{},{},{},{},{},{}",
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
            self.policy_stop.replace(',', ";"),
            self.policy_best_start.map_or(String::new(), |s| s.to_string()),
            self.kept_previous_policy,
            // The count; metrics.json holds the messages.
            self.policy_failures.len(),
            self.model_objective.map_or(String::new(), |v| v.to_string()),
            self.condition_number.map_or(String::new(), |v| v.to_string()),
            // Whether; metrics.json holds the message.
            self.model_failure.is_some()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn learned(best_start: Option<usize>, stop: &str) -> IterationMetrics {
        IterationMetrics {
            iteration: 2,
            trials: 3,
            random_trials: 1,
            data_size: 110,
            interaction_steps: 110,
            interaction_seconds: 11.0,
            real_return: 93.5,
            predicted_return: Some(17.25),
            success: true,
            model_seconds: 1.0,
            policy_seconds: 2.0,
            seconds: 3.5,
            covariance_repairs: 0,
            policy_iterations: 600,
            policy_stop: stop.into(),
            policy_best_start: best_start,
            kept_previous_policy: false,
            policy_failures: Vec::new(),
            model_objective: Some(-120.5),
            condition_number: None,
            model_failure: None,
        }
    }

    #[test]
    fn every_csv_row_has_the_header_s_fields() {
        let fields = IterationMetrics::CSV_HEADER.split(',').count();
        for m in [learned(Some(1), "gradient below tolerance, step 12"), learned(None, "")] {
            let row = m.to_csv_row();
            assert_eq!(row.split(',').count(), fields, "{row}");
        }
        let row = learned(Some(1), "max iterations").to_csv_row();
        assert!(row.ends_with(",max iterations,1,false,0,-120.5,,false"), "{row}");
        assert!(learned(None, "").to_csv_row().ends_with(",,,false,0,-120.5,,false"));
    }

    #[test]
    fn metrics_saved_before_the_winning_start_was_recorded_still_load() {
        let mut v = serde_json::to_value(learned(Some(0), "")).unwrap();
        v.as_object_mut().unwrap().remove("policy_best_start");
        let m: IterationMetrics = serde_json::from_value(v).unwrap();
        assert_eq!(m.policy_best_start, None);
    }
}
