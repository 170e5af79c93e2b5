//! Whether a trial solved its task (`task.success` of the config).

use crate::config::SuccessConfig;

/// Applies the success test to a trial.
pub fn succeeded(test: &SuccessConfig, trial: &envs::Trajectory) -> bool {
    let tail = |n: usize| {
        let obs = &trial.observations;
        // The states after each step (the reset observation is not judged).
        if obs.len() < n + 1 {
            None
        } else {
            Some(&obs[obs.len() - n..])
        }
    };
    match test {
        SuccessConfig::Terminated {} => trial.terminated,
        SuccessConfig::NotTerminated {} => !trial.terminated,
        SuccessConfig::ReturnAtLeast { value } => trial.total_reward() >= *value,
        SuccessConfig::InBox {
            coordinates,
            low,
            high,
            last_steps,
        } => tail(*last_steps).is_some_and(|obs| {
            obs.iter().all(|o| {
                coordinates
                    .iter()
                    .zip(low.iter().zip(high))
                    .all(|(&i, (&lo, &hi))| (lo..=hi).contains(&o[i]))
            })
        }),
        &SuccessConfig::CartPoleUpright {
            pole_length,
            max_distance,
            last_steps,
        } => tail(last_steps).is_some_and(|obs| {
            obs.iter().all(|o| {
                // (x, dx, dth, th): tip at (x + l sin th, -l cos th), target (0, l).
                let (x, th) = (o[0], o[3]);
                let dx = x + pole_length * th.sin();
                let dy = -pole_length * th.cos() - pole_length;
                (dx * dx + dy * dy).sqrt() <= max_distance
            })
        }),
        &SuccessConfig::PendulumUpright { max_angle, last_steps } => tail(last_steps).is_some_and(|obs| {
            obs.iter().all(|o| {
                // (cos th, sin th, dth), upright at th = 0.
                o[1].atan2(o[0]).abs() <= max_angle
            })
        }),
        SuccessConfig::None {} => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(obs: Vec<Vec<f64>>, terminated: bool) -> envs::Trajectory {
        let n = obs.len() - 1;
        envs::Trajectory {
            states: obs.clone(),
            observations: obs,
            actions: vec![vec![0.0]; n],
            rewards: vec![0.0; n],
            terminated,
            truncated: false,
        }
    }

    #[test]
    fn cart_pole_needs_the_tip_up_for_the_last_steps() {
        let test = SuccessConfig::CartPoleUpright {
            pole_length: 0.5,
            max_distance: 0.1,
            last_steps: 2,
        };
        let down = vec![0.0, 0.0, 0.0, 0.0];
        let up = vec![0.0, 0.0, 0.0, std::f64::consts::PI];
        assert!(succeeded(
            &test,
            &trial(vec![down.clone(), up.clone(), up.clone()], false)
        ));
        assert!(!succeeded(
            &test,
            &trial(vec![down.clone(), down.clone(), up.clone()], false)
        ));
        assert!(!succeeded(&test, &trial(vec![down, up], false)));
    }

    #[test]
    fn terminated_means_the_goal() {
        assert!(succeeded(
            &SuccessConfig::Terminated {},
            &trial(vec![vec![0.0, 0.0]; 2], true)
        ));
        assert!(!succeeded(
            &SuccessConfig::Terminated {},
            &trial(vec![vec![0.0, 0.0]; 2], false)
        ));
    }

    #[test]
    fn not_terminated_is_a_whole_trial_without_a_failure() {
        let test = SuccessConfig::NotTerminated {};
        assert!(succeeded(&test, &trial(vec![vec![0.0]; 5], false)));
        assert!(!succeeded(&test, &trial(vec![vec![0.0]; 3], true)));
    }

    #[test]
    fn return_at_least_sums_the_environment_s_rewards() {
        let mut t = trial(vec![vec![0.0]; 4], false);
        t.rewards = vec![1.0, 2.0, 0.5];
        assert!(succeeded(&SuccessConfig::ReturnAtLeast { value: 3.5 }, &t));
        assert!(!succeeded(&SuccessConfig::ReturnAtLeast { value: 3.6 }, &t));
    }

    #[test]
    fn in_box_needs_every_named_coordinate_inside_for_the_last_steps() {
        let test = SuccessConfig::InBox {
            coordinates: vec![0, 2],
            low: vec![-0.1, f64::NEG_INFINITY],
            high: vec![0.1, 1.0],
            last_steps: 2,
        };
        let inside = vec![0.05, 9.0, -3.0];
        let outside = vec![0.2, 0.0, 0.0];
        assert!(succeeded(
            &test,
            &trial(
                vec![outside.clone(), outside.clone(), inside.clone(), inside.clone()],
                false
            )
        ));
        assert!(!succeeded(
            &test,
            &trial(vec![inside.clone(), inside.clone(), outside, inside.clone()], false)
        ));
        // Shorter than the steps asked for: not judged a success.
        assert!(!succeeded(&test, &trial(vec![inside.clone(), inside], false)));
    }

    #[test]
    fn none_never_succeeds() {
        assert!(!succeeded(&SuccessConfig::None {}, &trial(vec![vec![0.0]; 3], true)));
        assert!(!succeeded(&SuccessConfig::None {}, &trial(vec![vec![0.0]; 3], false)));
    }
}
