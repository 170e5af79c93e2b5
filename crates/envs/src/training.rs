//! Training pairs for the dynamics models: inputs `x~ = [x_t, u_t]`,
//! targets `Delta = x_{t+1} - x_t`.

use serde::{Deserialize, Serialize};

use crate::EnvError;
use crate::rollout::Trajectory;

/// A dense row-major matrix: element `(i, j)` is `data[i * cols + j]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Matrix {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// `rows * cols` elements, row after row.
    pub data: Vec<f64>,
}

impl Matrix {
    /// Row `i` as a slice, or `None` if `i >= rows`.
    pub fn row(&self, i: usize) -> Option<&[f64]> {
        if i < self.rows {
            self.data.get(i * self.cols..(i + 1) * self.cols)
        } else {
            None
        }
    }

    /// Element `(i, j)`, or `None` outside the matrix.
    pub fn get(&self, i: usize, j: usize) -> Option<f64> {
        (i < self.rows && j < self.cols).then(|| self.data[i * self.cols + j])
    }
}

/// The data set of a dynamics model: row `k` of `inputs` is
/// `x~_k = [x_t, u_t]` (`obs_dim + action_dim` columns), row `k` of
/// `targets` is `Delta_k = x_{t+1} - x_t` (`obs_dim` columns).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingSet {
    /// `n x (D + F)` inputs `x~ = [x, u]`.
    pub inputs: Matrix,
    /// `n x D` targets `Delta = x_{t+1} - x_t`.
    pub targets: Matrix,
}

/// Training pairs from the observations and actions of every step of every
/// trajectory, in order (the actions as the policy gave them). All
/// trajectories must have the same observation and action dimensions
/// ([`EnvError::TrajectoryShape`] otherwise); no trajectories give `0 x 0`
/// matrices.
pub fn training_pairs(trajectories: &[Trajectory]) -> Result<TrainingSet, EnvError> {
    let shape = |t: &Trajectory| {
        (
            t.observations.first().map_or(0, Vec::len),
            t.actions.first().map_or(0, Vec::len),
        )
    };
    let nonempty = || trajectories.iter().filter(|t| !t.is_empty());
    let (d, f) = nonempty().next().map_or((0, 0), shape);
    let mut n = 0;
    for (index, t) in trajectories.iter().enumerate() {
        if t.is_empty() {
            continue;
        }
        let well_formed = t.observations.len() == t.actions.len() + 1
            && t.observations.iter().all(|o| o.len() == d)
            && t.actions.iter().all(|a| a.len() == f);
        if !well_formed {
            let found = t.observations.iter().map(Vec::len).find(|&l| l != d).unwrap_or(d);
            let found_f = t.actions.iter().map(Vec::len).find(|&l| l != f).unwrap_or(f);
            return Err(EnvError::TrajectoryShape {
                index,
                expected: (d, f),
                found: (found, found_f),
            });
        }
        n += t.len();
    }
    let mut inputs = Vec::with_capacity(n * (d + f));
    let mut targets = Vec::with_capacity(n * d);
    for t in nonempty() {
        for (step, action) in t.actions.iter().enumerate() {
            let (x, next) = (&t.observations[step], &t.observations[step + 1]);
            inputs.extend_from_slice(x);
            inputs.extend_from_slice(action);
            targets.extend(next.iter().zip(x).map(|(b, a)| b - a));
        }
    }
    let cols_in = if n == 0 { 0 } else { d + f };
    let cols_out = if n == 0 { 0 } else { d };
    Ok(TrainingSet {
        inputs: Matrix {
            rows: n,
            cols: cols_in,
            data: inputs,
        },
        targets: Matrix {
            rows: n,
            cols: cols_out,
            data: targets,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MountainCar, Pendulum, random_rollout};

    #[test]
    fn pairs_from_two_trajectories() {
        let mut env = MountainCar::new();
        let a = random_rollout(&mut env, 5, 1).unwrap();
        let b = random_rollout(&mut env, 3, 2).unwrap();
        let set = training_pairs(&[a.clone(), b.clone()]).unwrap();
        assert_eq!((set.inputs.rows, set.inputs.cols), (8, 3));
        assert_eq!((set.targets.rows, set.targets.cols), (8, 2));
        assert_eq!(
            set.inputs.row(0).unwrap(),
            &[a.observations[0][0], a.observations[0][1], a.actions[0][0]]
        );
        assert_eq!(
            set.targets.row(5).unwrap(),
            &[
                b.observations[1][0] - b.observations[0][0],
                b.observations[1][1] - b.observations[0][1]
            ]
        );
        assert_eq!(set.inputs.get(7, 2), Some(b.actions[2][0]));
        assert_eq!(set.inputs.get(8, 0), None);
        assert_eq!(set.inputs.row(8), None);
    }

    #[test]
    fn mismatched_shapes_are_errors() {
        let a = random_rollout(&mut MountainCar::new(), 2, 1).unwrap();
        let b = random_rollout(&mut Pendulum::new(), 2, 1).unwrap();
        assert_eq!(
            training_pairs(&[a, b]),
            Err(EnvError::TrajectoryShape {
                index: 1,
                expected: (2, 1),
                found: (3, 1)
            })
        );
    }

    #[test]
    fn empty_input() {
        let set = training_pairs(&[]).unwrap();
        assert_eq!((set.inputs.rows, set.inputs.cols), (0, 0));
    }
}
