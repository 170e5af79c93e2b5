//! The [`Policy`] trait: a controller `u = pi(x)` evaluated on the tape for a
//! batch of states, and off the tape for one state on the real system.
//!
//! # Parameters
//!
//! Every policy has a flat parameter vector `theta`, the concatenation of its
//! parameter blocks ([`Policy::param_shapes`]) each in row-major order. The
//! optimiser works on `theta`: [`Policy::params`] reads it,
//! [`Policy::set_params`] writes it, [`Policy::vars`] puts it on a tape, and
//! [`Policy::grad_into`] reads `d objective / d theta` back after
//! `tape.backward`. Constrained quantities (the RBF lengthscales) enter
//! `theta` through an unconstrained transform, so any finite `theta` is a
//! valid policy.
//!
//! # Batches
//!
//! On the tape the states are the rows of one `n x D` matrix (sigma points
//! travel together), and the actions come back as the rows of one `n x F`
//! matrix. The parameters are put on the tape once per pass
//! ([`Policy::vars`]); derived quantities (the RBF weights `beta`, which need a
//! Cholesky solve) are computed there once and reused by every
//! [`Policy::forward`] of that pass, e.g. at every step of a horizon.

use ad_core::{Tape, Var};
use faer::{Mat, MatRef};

use crate::error::{PolicyError, Result, check_finite};
use crate::squash::Squash;

/// Whether the parameters go on the tape as trainable leaves or as constants.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Leaf {
    /// Leaves that take a gradient ([`Tape::param`]).
    Param,
    /// Leaves that take none ([`Tape::constant`]): a fixed policy inside a
    /// computation differentiated with respect to something else.
    Constant,
}

/// A policy's parameters (and quantities derived from them) on one tape, as
/// returned by [`Policy::vars`]. Valid until the tape is cleared.
#[derive(Debug, Clone)]
pub struct PolicyVars {
    pub(crate) params: Vec<Var>,
    pub(crate) shapes: Vec<(usize, usize)>,
    pub(crate) derived: Vec<Var>,
    pub(crate) action_max: Var,
}

impl PolicyVars {
    /// The parameter blocks, in the order of [`Policy::param_shapes`].
    pub fn params(&self) -> &[Var] {
        &self.params
    }

    /// The `1 x F` constant row of action limits `a_max`.
    pub fn action_max(&self) -> Var {
        self.action_max
    }

    /// Wraps parameter blocks already on `tape` (checking their shapes
    /// against `shapes`) with the `1 x F` row of action limits.
    pub(crate) fn from_blocks(
        tape: &mut Tape,
        params: Vec<Var>,
        shapes: Vec<(usize, usize)>,
        action_max: &[f64],
    ) -> Result<Self> {
        if params.len() != shapes.len() {
            return Err(PolicyError::VarsMismatch {
                reason: format!(
                    "{} parameter blocks given, this policy has {}",
                    params.len(),
                    shapes.len()
                ),
            });
        }
        for (k, (&v, &shape)) in params.iter().zip(&shapes).enumerate() {
            let got = tape.shape(v)?;
            if got != shape {
                return Err(PolicyError::VarsMismatch {
                    reason: format!("parameter block {k} is {got:?}, expected {shape:?}"),
                });
            }
        }
        let action_max = tape.constant_slice(1, action_max.len(), action_max)?;
        Ok(Self {
            params,
            shapes,
            derived: Vec::new(),
            action_max,
        })
    }

    /// Checks that these variables were made for a policy with `shapes`.
    pub(crate) fn check(&self, shapes: &[(usize, usize)], derived: usize) -> Result<()> {
        if self.shapes != shapes || self.derived.len() != derived {
            return Err(PolicyError::VarsMismatch {
                reason: format!(
                    "parameter blocks {:?} with {} derived values, this policy has {:?} with {}",
                    self.shapes,
                    self.derived.len(),
                    shapes,
                    derived
                ),
            });
        }
        Ok(())
    }
}

/// A controller `u = pi(x)` from `D` states to `F` bounded controls.
///
/// Implementors: [`RbfPolicy`](crate::RbfPolicy),
/// [`LinearPolicy`](crate::LinearPolicy), [`MlpPolicy`](crate::MlpPolicy),
/// and the enum [`AnyPolicy`](crate::AnyPolicy) that a config builds.
///
/// The fast path [`act`](Policy::act) performs the same floating-point
/// operations as [`forward`](Policy::forward), so the two agree to the last
/// bit (tested to 1e-14).
pub trait Policy {
    /// State (input) dimension `D`.
    fn state_dim(&self) -> usize;

    /// Control (output) dimension `F`.
    fn action_dim(&self) -> usize;

    /// The action limits `a_max`, one per control (all positive).
    fn action_max(&self) -> &[f64];

    /// The squashing applied to the raw output.
    fn squash(&self) -> Squash;

    /// Shapes `(rows, cols)` of the parameter blocks, in the order they are
    /// concatenated (each row-major) in the flat parameter vector.
    fn param_shapes(&self) -> Vec<(usize, usize)>;

    /// Length of the flat parameter vector.
    fn num_params(&self) -> usize {
        self.param_shapes().iter().map(|(r, c)| r * c).sum()
    }

    /// Writes the flat parameter vector into `out` (length
    /// [`num_params`](Policy::num_params)).
    fn params_into(&self, out: &mut [f64]) -> Result<()>;

    /// The flat parameter vector.
    fn params(&self) -> Vec<f64> {
        let mut out = vec![0.0; self.num_params()];
        // The buffer has the right length, so this cannot fail.
        let _ = self.params_into(&mut out);
        out
    }

    /// Replaces the parameters by the flat vector `theta`: an error (and no
    /// change) if it has the wrong length or a non-finite entry.
    fn set_params(&mut self, theta: &[f64]) -> Result<()>;

    /// Takes parameter blocks already on `tape` (one `Var` per block of
    /// [`param_shapes`](Policy::param_shapes), e.g. slices of a larger
    /// parameter vector) and computes what every forward pass of this tape
    /// shares.
    fn vars_from_blocks(&self, tape: &mut Tape, params: Vec<Var>) -> Result<PolicyVars>;

    /// Puts `theta` on `tape` (trainable or constant, see [`Leaf`]), one leaf
    /// per block, then [`vars_from_blocks`](Policy::vars_from_blocks).
    fn vars(&self, tape: &mut Tape, theta: &[f64], leaf: Leaf) -> Result<PolicyVars> {
        let params = put_leaves(tape, theta, &self.param_shapes(), leaf)?;
        self.vars_from_blocks(tape, params)
    }

    /// [`vars`](Policy::vars) of the current parameters.
    fn current_vars(&self, tape: &mut Tape, leaf: Leaf) -> Result<PolicyVars> {
        let theta = self.params();
        self.vars(tape, &theta, leaf)
    }

    /// The raw output `u~` (before squashing) of the `n x D` batch `x`, an
    /// `n x F` matrix. Moment matching squashes separately (maths.md 6.2).
    fn forward_unsquashed(&self, tape: &mut Tape, vars: &PolicyVars, x: Var) -> Result<Var>;

    /// The actions `u = squash(u~)` of the `n x D` batch `x`, an `n x F`
    /// matrix.
    fn forward(&self, tape: &mut Tape, vars: &PolicyVars, x: Var) -> Result<Var> {
        let u = self.forward_unsquashed(tape, vars, x)?;
        self.squash().apply_tape(tape, u, vars.action_max)
    }

    /// After `tape.backward`, writes the gradient with respect to the flat
    /// parameter vector into `out` (zeros where no gradient arrived).
    fn grad_into(&self, tape: &Tape, vars: &PolicyVars, out: &mut [f64]) -> Result<()> {
        let shapes = self.param_shapes();
        let total: usize = shapes.iter().map(|(r, c)| r * c).sum();
        if out.len() != total {
            return Err(PolicyError::ParamLength {
                what: "gradient buffer",
                expected: total,
                got: out.len(),
            });
        }
        if vars.shapes != shapes {
            return Err(PolicyError::VarsMismatch {
                reason: format!("parameter blocks {:?}, this policy has {:?}", vars.shapes, shapes),
            });
        }
        let mut offset = 0;
        for (&v, &(r, c)) in vars.params.iter().zip(&shapes) {
            tape.grad_into(v, &mut out[offset..offset + r * c])?;
            offset += r * c;
        }
        Ok(())
    }

    /// The action for one state `x` (length `D`) written into `u` (length
    /// `F`), off the tape. Errors on wrong lengths and non-finite states.
    fn act(&self, x: &[f64], u: &mut [f64]) -> Result<()>;
}

// ----- helpers shared by the implementations ----------------------------------

/// Puts the blocks of `theta` on `tape` as leaves, after checking its length
/// and that it is finite.
pub(crate) fn put_leaves(tape: &mut Tape, theta: &[f64], shapes: &[(usize, usize)], leaf: Leaf) -> Result<Vec<Var>> {
    let total: usize = shapes.iter().map(|(r, c)| r * c).sum();
    check_theta(theta, total)?;
    let mut params = Vec::with_capacity(shapes.len());
    let mut offset = 0;
    for &(r, c) in shapes {
        let block = &theta[offset..offset + r * c];
        params.push(match leaf {
            Leaf::Param => tape.param_slice(r, c, block)?,
            Leaf::Constant => tape.constant_slice(r, c, block)?,
        });
        offset += r * c;
    }
    Ok(params)
}

/// Checks the buffers of [`Policy::act`].
pub(crate) fn check_act(x: &[f64], u: &[f64], d: usize, f: usize) -> Result<()> {
    if x.len() != d {
        return Err(PolicyError::StateDim {
            expected: d,
            got: x.len(),
        });
    }
    if u.len() != f {
        return Err(PolicyError::ActionDim {
            expected: f,
            got: u.len(),
        });
    }
    check_finite("state", x)
}

/// Checks that the batch `x` on the tape is `n x d` and finite; returns `n`.
pub(crate) fn check_batch(tape: &Tape, x: Var, d: usize) -> Result<usize> {
    let xv = tape.value(x)?;
    if xv.ncols() != d {
        return Err(PolicyError::StateDim {
            expected: d,
            got: xv.ncols(),
        });
    }
    for i in 0..xv.nrows() {
        for k in 0..d {
            let value = xv[(i, k)];
            if !value.is_finite() {
                return Err(PolicyError::NonFinite {
                    what: "batch of states",
                    index: i * d + k,
                    value,
                });
            }
        }
    }
    Ok(xv.nrows())
}

/// Checks the length of a flat parameter vector and that it is finite.
pub(crate) fn check_theta(theta: &[f64], expected: usize) -> Result<()> {
    if theta.len() != expected {
        return Err(PolicyError::ParamLength {
            what: "parameter vector",
            expected,
            got: theta.len(),
        });
    }
    check_finite("parameter vector", theta)
}

/// Writes `m` row-major into `out` from `offset`; returns the next offset.
pub(crate) fn write_block(out: &mut [f64], offset: usize, m: MatRef<'_, f64>) -> usize {
    let c = m.ncols();
    for i in 0..m.nrows() {
        for j in 0..c {
            out[offset + i * c + j] = m[(i, j)];
        }
    }
    offset + m.nrows() * c
}

/// Reads an `r x c` block row-major from `theta` at `offset`.
pub(crate) fn read_block(theta: &[f64], offset: usize, r: usize, c: usize) -> Mat<f64> {
    Mat::from_fn(r, c, |i, j| theta[offset + i * c + j])
}

/// Checks action limits: `f` finite positive values.
pub(crate) fn check_action_max(action_max: &[f64], f: usize) -> Result<()> {
    if action_max.len() != f {
        return Err(PolicyError::InvalidConfig {
            key: "action_max",
            value: format!("{action_max:?}"),
            reason: "needs one limit per control",
        });
    }
    if f == 0 {
        return Err(PolicyError::InvalidConfig {
            key: "action_max",
            value: "[]".into(),
            reason: "a policy needs at least one control",
        });
    }
    if action_max.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(PolicyError::InvalidConfig {
            key: "action_max",
            value: format!("{action_max:?}"),
            reason: "every limit must be finite and positive",
        });
    }
    Ok(())
}

/// Checks that a matrix is finite, naming it.
pub(crate) fn check_mat_finite(what: &'static str, m: MatRef<'_, f64>) -> Result<()> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            let value = m[(i, j)];
            if !value.is_finite() {
                return Err(PolicyError::NonFinite {
                    what,
                    index: i * m.ncols() + j,
                    value,
                });
            }
        }
    }
    Ok(())
}

/// Checks the shape of a matrix, naming it.
pub(crate) fn check_shape(what: &'static str, m: MatRef<'_, f64>, expected: (usize, usize)) -> Result<()> {
    if (m.nrows(), m.ncols()) != expected {
        return Err(PolicyError::Shape {
            what,
            expected,
            got: (m.nrows(), m.ncols()),
        });
    }
    Ok(())
}
