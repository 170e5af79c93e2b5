//! Observations as the policy and the model see them: angles replaced by
//! their `(sin, cos)` (maths.md 6.3), the other coordinates divided by their
//! typical scale.

use ad_core::{Tape, Var};

/// The feature map `x -> z`: the non-angle coordinates in order, then
/// `sin, cos` of each angle.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    state_dim: usize,
    others: Vec<usize>,
    angles: Vec<usize>,
    /// `1 / scale` of each of `others`.
    inv_scale: Vec<f64>,
}

impl Features {
    /// The map for a `state_dim`-dimensional state with these angle indices
    /// (checked by the config).
    pub fn new(state_dim: usize, angles: &[usize], scale: &[f64]) -> Self {
        let others: Vec<usize> = (0..state_dim).filter(|i| !angles.contains(i)).collect();
        let inv_scale = others.iter().map(|&i| scale.get(i).map_or(1.0, |s| 1.0 / s)).collect();
        Self {
            state_dim,
            others,
            angles: angles.to_vec(),
            inv_scale,
        }
    }

    /// Dimension of the state.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Dimension of the features.
    pub fn dim(&self) -> usize {
        self.others.len() + 2 * self.angles.len()
    }

    /// The angle indices.
    pub fn angles(&self) -> &[usize] {
        &self.angles
    }

    /// The factor of each state coordinate in the scaled state `x' = c * x`
    /// (`1 / scale` for the non-angle coordinates, 1 for the angles): in `x'`
    /// the features are `[x'_others, sin, cos]` without any scaling, which is
    /// how moment matching (crate `mm`) presents a state.
    pub fn state_scaling(&self) -> Vec<f64> {
        let mut c = vec![1.0; self.state_dim];
        for (&i, &s) in self.others.iter().zip(&self.inv_scale) {
            c[i] = s;
        }
        c
    }

    /// Whether the map is the identity.
    pub fn is_identity(&self) -> bool {
        self.angles.is_empty() && self.inv_scale.iter().all(|&s| s == 1.0)
    }

    /// `z` of one state, written into `out` (resized).
    pub fn apply(&self, x: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend(self.others.iter().zip(&self.inv_scale).map(|(&i, &s)| x[i] * s));
        for &a in &self.angles {
            out.push(x[a].sin());
            out.push(x[a].cos());
        }
    }

    /// `z` of every row of `x` (`n x D`) on the tape.
    pub fn on_tape(&self, tape: &mut Tape, x: Var) -> ad_core::Result<Var> {
        if self.is_identity() {
            return Ok(x);
        }
        let mut parts = Vec::with_capacity(self.others.len() + 2 * self.angles.len());
        for (&i, &s) in self.others.iter().zip(&self.inv_scale) {
            let c = tape.cols(x, i, 1)?;
            parts.push(if s == 1.0 { c } else { tape.scale(c, s)? });
        }
        for &a in &self.angles {
            let th = tape.cols(x, a, 1)?;
            parts.push(tape.sin(th)?);
            parts.push(tape.cos(th)?);
        }
        tape.hcat(&parts)
    }

    /// Applies the map to the state part of model inputs `[x, u]` (rows of
    /// `state_dim + F` values), returning rows of `[z, u]`.
    pub fn model_inputs(&self, inputs: &envs::Matrix) -> ad_core::Mat<f64> {
        let f = inputs.cols - self.state_dim;
        let mut z = Vec::new();
        ad_core::Mat::from_fn(inputs.rows, self.dim() + f, |i, j| {
            let row = &inputs.data[i * inputs.cols..(i + 1) * inputs.cols];
            if j < self.dim() {
                self.apply(&row[..self.state_dim], &mut z);
                z[j]
            } else {
                row[self.state_dim + j - self.dim()]
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_become_sin_cos_after_the_others() {
        let f = Features::new(4, &[3], &[]);
        let mut z = Vec::new();
        f.apply(&[1.0, 2.0, 3.0, 0.5], &mut z);
        assert_eq!(z, vec![1.0, 2.0, 3.0, 0.5f64.sin(), 0.5f64.cos()]);
        let mut t = Tape::new();
        let x = t.constant(faer::mat![[1.0, 2.0, 3.0, 0.5]]);
        let zt = f.on_tape(&mut t, x).unwrap();
        let v = t.value(zt).unwrap();
        for (j, zj) in z.iter().enumerate() {
            assert_eq!(v[(0, j)], *zj);
        }
    }
}
