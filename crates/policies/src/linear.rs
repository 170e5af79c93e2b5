//! The linear policy `u = squash(W x + b)`.
//!
//! Parameters: `W` (`F x D`) then `b` (`1 x F`), each row-major. Seeded
//! initialisation ([`LinearPolicy::init`]): `W_ak ~ N(0, init_std^2)` drawn
//! row by row, `b = 0`.

use ad_core::{Tape, Var};
use faer::{Mat, MatRef};
use rand::Rng;

use crate::config::LinearConfig;
use crate::dense::{affine, affine_into};
use crate::error::{PolicyError, Result};
use crate::init::standard_normal;
use crate::policy::{
    Policy, PolicyVars, check_act, check_action_max, check_batch, check_mat_finite, check_shape, check_theta,
    read_block, write_block,
};
use crate::squash::Squash;

/// The linear policy (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct LinearPolicy {
    weight: Mat<f64>,
    bias: Mat<f64>,
    action_max: Vec<f64>,
    squash: Squash,
}

impl LinearPolicy {
    /// A policy from `W` (`F x D`) and `b` (length `F`).
    pub fn new(weight: Mat<f64>, bias: &[f64], action_max: Vec<f64>, squash: Squash) -> Result<Self> {
        let f = action_max.len();
        check_action_max(&action_max, f)?;
        if weight.ncols() == 0 {
            return Err(PolicyError::StateDim { expected: 1, got: 0 });
        }
        check_shape("weight", weight.as_ref(), (f, weight.ncols()))?;
        let bias = Mat::from_fn(1, bias.len(), |_, j| bias[j]);
        check_shape("bias", bias.as_ref(), (1, f))?;
        check_mat_finite("weight", weight.as_ref())?;
        check_mat_finite("bias", bias.as_ref())?;
        Ok(Self {
            weight,
            bias,
            action_max,
            squash,
        })
    }

    /// Seeded initialisation: `W ~ N(0, init_std^2)` row by row, `b = 0`.
    pub fn init<R: Rng + ?Sized>(
        config: &LinearConfig,
        state_dim: usize,
        action_max: &[f64],
        rng: &mut R,
    ) -> Result<Self> {
        config.validate()?;
        let f = action_max.len();
        let mut weight = Mat::zeros(f, state_dim);
        for a in 0..f {
            for k in 0..state_dim {
                weight[(a, k)] = config.init_std * standard_normal(rng);
            }
        }
        Self::new(weight, &vec![0.0; f], action_max.to_vec(), config.squash)
    }

    /// `W` (`F x D`).
    pub fn weight(&self) -> MatRef<'_, f64> {
        self.weight.as_ref()
    }

    /// `b` (`1 x F`).
    pub fn bias(&self) -> MatRef<'_, f64> {
        self.bias.as_ref()
    }
}

impl Policy for LinearPolicy {
    fn state_dim(&self) -> usize {
        self.weight.ncols()
    }

    fn action_dim(&self) -> usize {
        self.action_max.len()
    }

    fn action_max(&self) -> &[f64] {
        &self.action_max
    }

    fn squash(&self) -> Squash {
        self.squash
    }

    fn param_shapes(&self) -> Vec<(usize, usize)> {
        vec![(self.action_dim(), self.state_dim()), (1, self.action_dim())]
    }

    fn params_into(&self, out: &mut [f64]) -> Result<()> {
        let n = self.num_params();
        if out.len() != n {
            return Err(PolicyError::ParamLength {
                what: "parameter buffer",
                expected: n,
                got: out.len(),
            });
        }
        let o = write_block(out, 0, self.weight.as_ref());
        write_block(out, o, self.bias.as_ref());
        Ok(())
    }

    fn set_params(&mut self, theta: &[f64]) -> Result<()> {
        check_theta(theta, self.num_params())?;
        let (d, f) = (self.state_dim(), self.action_dim());
        self.weight = read_block(theta, 0, f, d);
        self.bias = read_block(theta, f * d, 1, f);
        Ok(())
    }

    fn vars_from_blocks(&self, tape: &mut Tape, params: Vec<Var>) -> Result<PolicyVars> {
        PolicyVars::from_blocks(tape, params, self.param_shapes(), &self.action_max)
    }

    fn forward_unsquashed(&self, tape: &mut Tape, vars: &PolicyVars, x: Var) -> Result<Var> {
        vars.check(&self.param_shapes(), 0)?;
        check_batch(tape, x, self.state_dim())?;
        affine(tape, x, vars.params[0], vars.params[1])
    }

    fn act(&self, x: &[f64], u: &mut [f64]) -> Result<()> {
        let (d, f) = (self.state_dim(), self.action_dim());
        check_act(x, u, d, f)?;
        let xm = MatRef::from_row_major_slice(x, 1, d);
        affine_into(
            xm,
            self.weight.as_ref(),
            self.bias.as_ref(),
            faer::MatMut::from_row_major_slice_mut(u, 1, f),
        );
        for a in 0..f {
            u[a] = self.squash.apply(u[a], self.action_max[a]);
        }
        Ok(())
    }
}
