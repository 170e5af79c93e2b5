//! A fully connected layer `y = x W + b` on a batch of rows.
//!
//! `x` is `m x in` (one sample a row), `W` is `in x out`, `b` is the
//! `1 x out` bias row broadcast over the batch. On the tape the layer is two
//! nodes for the whole batch (a matrix product and a broadcast add), never
//! one per sample.

use ad_core::{Tape, Var};
use faer::{Accum, Mat, MatRef, Par};
use rand::{Rng, RngExt};

use crate::config::Init;
use crate::error::{DklError, Result};

/// A linear layer with its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    /// `in x out`.
    pub(crate) weight: Mat<f64>,
    /// `1 x out`.
    pub(crate) bias: Mat<f64>,
}

/// A standard normal draw (Box-Muller; `rand_distr` is not a dependency).
fn standard_normal(rng: &mut impl Rng) -> f64 {
    // u1 in (0, 1] so that the logarithm is finite.
    let u1: f64 = 1.0 - rng.random_range(0.0..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl Linear {
    /// A layer `in_dim -> out_dim` drawn by `init` from `rng`: weights
    /// first (row by row), then biases.
    pub fn new(in_dim: usize, out_dim: usize, init: Init, rng: &mut impl Rng) -> Self {
        let fan_in = in_dim as f64;
        let mut weight = Mat::zeros(in_dim, out_dim);
        let mut bias = Mat::zeros(1, out_dim);
        match init {
            Init::Uniform => {
                let bound = 1.0 / fan_in.sqrt();
                for i in 0..in_dim {
                    for j in 0..out_dim {
                        weight[(i, j)] = rng.random_range(-bound..bound);
                    }
                }
                for j in 0..out_dim {
                    bias[(0, j)] = rng.random_range(-bound..bound);
                }
            }
            Init::HeNormal | Init::XavierNormal => {
                let var = match init {
                    Init::HeNormal => 2.0 / fan_in,
                    _ => 2.0 / (fan_in + out_dim as f64),
                };
                let sd = var.sqrt();
                for i in 0..in_dim {
                    for j in 0..out_dim {
                        weight[(i, j)] = sd * standard_normal(rng);
                    }
                }
            }
        }
        Self { weight, bias }
    }

    /// A layer with the given weights (`in x out`) and bias (`1 x out`).
    pub fn from_parts(weight: Mat<f64>, bias: Mat<f64>) -> Result<Self> {
        if bias.nrows() != 1 || bias.ncols() != weight.ncols() {
            return Err(DklError::DimensionMismatch {
                what: "bias entries (one per output of the layer)",
                expected: weight.ncols(),
                got: bias.nrows() * bias.ncols(),
            });
        }
        Ok(Self { weight, bias })
    }

    /// The identity map on `dim` features (`W = I`, `b = 0`).
    pub fn identity(dim: usize) -> Self {
        Self {
            weight: Mat::identity(dim, dim),
            bias: Mat::zeros(1, dim),
        }
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.weight.nrows()
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.weight.ncols()
    }

    /// The weights `W` (`in x out`).
    pub fn weight(&self) -> MatRef<'_, f64> {
        self.weight.as_ref()
    }

    /// The bias row `b` (`1 x out`).
    pub fn bias(&self) -> MatRef<'_, f64> {
        self.bias.as_ref()
    }

    /// `x W + b` on the tape with the weights and bias given as nodes
    /// (parameters for training, constants for propagation).
    pub fn forward_on_tape(tape: &mut Tape, x: Var, weight: Var, bias: Var) -> Result<Var> {
        let h = tape.matmul(x, weight)?;
        Ok(tape.add(h, bias)?)
    }

    /// `x W + b` off the tape (`x`: `m x in`).
    pub fn forward(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        affine(x, self.weight.as_ref(), self.bias.as_ref())
    }
}

/// `x W + b` with `b` a row broadcast over the rows of `x`.
pub(crate) fn affine(x: MatRef<'_, f64>, w: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let (m, out) = (x.nrows(), w.ncols());
    let mut y = Mat::from_fn(m, out, |_, j| b[(0, j)]);
    faer::linalg::matmul::matmul(y.as_mut(), Accum::Add, x, w, 1.0, Par::Seq);
    y
}
