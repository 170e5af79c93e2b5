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
    match *test {
        SuccessConfig::Terminated {} => trial.terminated,
        SuccessConfig::CartPoleUpright {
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
        SuccessConfig::PendulumUpright { max_angle, last_steps } => tail(last_steps).is_some_and(|obs| {
            obs.iter().all(|o| {
                // (cos th, sin th, dth), upright at th = 0.
                o[1].atan2(o[0]).abs() <= max_angle
            })
        }),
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
}
