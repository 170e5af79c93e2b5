//! The multilayer perceptron policy
//! `u = squash(W_L h_{L-1} + b_L)`, `h_l = act(W_l h_{l-1} + b_l)`, `h_0 = x`.
//!
//! Parameters: `W_1, b_1, W_2, b_2, ...` (`W_l` is `out x in`, `b_l` is
//! `1 x out`), each row-major. Seeded initialisation ([`MlpPolicy::init`]):
//! Glorot-uniform weights `U(-r, r)`, `r = sqrt(6 / (in + out))`, drawn
//! layer by layer and row by row, zero biases.

use ad_core::{Tape, Var};
use faer::{Mat, MatMut, MatRef};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use crate::config::MlpConfig;
use crate::dense::{affine, affine_into};
use crate::error::{PolicyError, Result};
use crate::policy::{
    Policy, PolicyVars, check_act, check_action_max, check_batch, check_mat_finite, check_shape, check_theta,
    read_block, write_block,
};
use crate::squash::Squash;

/// The nonlinearity of the hidden layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `tanh` (the default; smooth, which the gradient-based policy search
    /// prefers).
    #[default]
    Tanh,
    /// `max(x, 0)`.
    Relu,
}

impl Activation {
    #[inline]
    fn apply(self, x: f64) -> f64 {
        match self {
            // Same expressions as the tape's elementwise ops.
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.max(0.0),
        }
    }

    fn apply_tape(self, tape: &mut Tape, x: Var) -> Result<Var> {
        Ok(match self {
            Activation::Tanh => tape.tanh(x)?,
            Activation::Relu => tape.relu(x)?,
        })
    }
}

/// One affine layer `y = W x + b`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// `W` (`out x in`).
    pub weight: Mat<f64>,
    /// `b` (`1 x out`).
    pub bias: Mat<f64>,
}

/// The MLP policy (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct MlpPolicy {
    layers: Vec<Layer>,
    activation: Activation,
    action_max: Vec<f64>,
    squash: Squash,
}

impl MlpPolicy {
    /// A policy from its layers, input first; the last layer has `F` outputs.
    pub fn new(layers: Vec<Layer>, activation: Activation, action_max: Vec<f64>, squash: Squash) -> Result<Self> {
        let f = action_max.len();
        check_action_max(&action_max, f)?;
        let Some(first) = layers.first() else {
            return Err(PolicyError::InvalidConfig {
                key: "mlp.layers",
                value: "[]".into(),
                reason: "needs at least one layer",
            });
        };
        let mut width = first.weight.ncols();
        if width == 0 {
            return Err(PolicyError::StateDim { expected: 1, got: 0 });
        }
        for (l, layer) in layers.iter().enumerate() {
            let out = layer.weight.nrows();
            if out == 0 {
                return Err(PolicyError::InvalidConfig {
                    key: "mlp.hidden",
                    value: format!("layer {l} has 0 outputs"),
                    reason: "every layer needs at least one unit",
                });
            }
            check_shape("layer weight", layer.weight.as_ref(), (out, width))?;
            check_shape("layer bias", layer.bias.as_ref(), (1, out))?;
            check_mat_finite("layer weight", layer.weight.as_ref())?;
            check_mat_finite("layer bias", layer.bias.as_ref())?;
            width = out;
        }
        if width != f {
            return Err(PolicyError::Shape {
                what: "last layer weight",
                expected: (f, layers[layers.len() - 1].weight.ncols()),
                got: (width, layers[layers.len() - 1].weight.ncols()),
            });
        }
        Ok(Self {
            layers,
            activation,
            action_max,
            squash,
        })
    }

    /// Seeded Glorot-uniform initialisation (module docs) of a
    /// `D -> hidden... -> F` network.
    pub fn init<R: Rng + ?Sized>(
        config: &MlpConfig,
        state_dim: usize,
        action_max: &[f64],
        rng: &mut R,
    ) -> Result<Self> {
        config.validate()?;
        let mut widths = Vec::with_capacity(config.hidden.len() + 2);
        widths.push(state_dim);
        widths.extend_from_slice(&config.hidden);
        widths.push(action_max.len());
        let mut layers = Vec::with_capacity(widths.len() - 1);
        for w in widths.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let r = (6.0 / (fan_in + fan_out).max(1) as f64).sqrt();
            let mut weight = Mat::zeros(fan_out, fan_in);
            for o in 0..fan_out {
                for k in 0..fan_in {
                    weight[(o, k)] = rng.random_range(-r..r);
                }
            }
            layers.push(Layer {
                weight,
                bias: Mat::zeros(1, fan_out),
            });
        }
        Self::new(layers, config.activation, action_max.to_vec(), config.squash)
    }

    /// The layers, input first.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// The hidden-layer nonlinearity.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// Widest layer output (the fast path's buffer size).
    fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.weight.nrows()).max().unwrap_or(0)
    }
}

impl Policy for MlpPolicy {
    fn state_dim(&self) -> usize {
        self.layers[0].weight.ncols()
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
        let mut shapes = Vec::with_capacity(2 * self.layers.len());
        for l in &self.layers {
            shapes.push((l.weight.nrows(), l.weight.ncols()));
            shapes.push((1, l.bias.ncols()));
        }
        shapes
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
        let mut o = 0;
        for l in &self.layers {
            o = write_block(out, o, l.weight.as_ref());
            o = write_block(out, o, l.bias.as_ref());
        }
        Ok(())
    }

    fn set_params(&mut self, theta: &[f64]) -> Result<()> {
        check_theta(theta, self.num_params())?;
        let mut o = 0;
        for l in &mut self.layers {
            let (r, c) = (l.weight.nrows(), l.weight.ncols());
            l.weight = read_block(theta, o, r, c);
            o += r * c;
            l.bias = read_block(theta, o, 1, r);
            o += r;
        }
        Ok(())
    }

    fn vars_from_blocks(&self, tape: &mut Tape, params: Vec<Var>) -> Result<PolicyVars> {
        PolicyVars::from_blocks(tape, params, self.param_shapes(), &self.action_max)
    }

    fn forward_unsquashed(&self, tape: &mut Tape, vars: &PolicyVars, x: Var) -> Result<Var> {
        vars.check(&self.param_shapes(), 0)?;
        check_batch(tape, x, self.state_dim())?;
        let last = self.layers.len() - 1;
        let mut h = x;
        for l in 0..self.layers.len() {
            h = affine(tape, h, vars.params[2 * l], vars.params[2 * l + 1])?;
            if l < last {
                h = self.activation.apply_tape(tape, h)?;
            }
        }
        Ok(h)
    }

    /// The tape's kernels for one state, with two scratch rows of the widest
    /// layer's size.
    fn act(&self, x: &[f64], u: &mut [f64]) -> Result<()> {
        let (d, f) = (self.state_dim(), self.action_dim());
        check_act(x, u, d, f)?;
        let width = self.max_width().max(d);
        let mut cur = vec![0.0; width];
        let mut next = vec![0.0; width];
        cur[..d].copy_from_slice(x);
        let mut n_in = d;
        let last = self.layers.len() - 1;
        for (l, layer) in self.layers.iter().enumerate() {
            let n_out = layer.weight.nrows();
            affine_into(
                MatRef::from_row_major_slice(&cur[..n_in], 1, n_in),
                layer.weight.as_ref(),
                layer.bias.as_ref(),
                MatMut::from_row_major_slice_mut(&mut next[..n_out], 1, n_out),
            );
            if l < last {
                for v in &mut next[..n_out] {
                    *v = self.activation.apply(*v);
                }
            }
            std::mem::swap(&mut cur, &mut next);
            n_in = n_out;
        }
        for a in 0..f {
            u[a] = self.squash.apply(cur[a], self.action_max[a]);
        }
        Ok(())
    }
}
