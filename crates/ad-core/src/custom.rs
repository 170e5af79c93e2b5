//! Fused operations defined outside this crate: [`CustomOp`],
//! [`Tape::custom`] and the contexts of the two passes (the crate docs,
//! "Custom operations", describe the design).

use faer::{Mat, MatMut, MatRef, Par};

use crate::error::{AdError, Result};
use crate::linalg::{JitterPolicy, Scratch};
use crate::pool::Pool;
use crate::tape::{Node, Op, Tape, Var};

/// The backward half of a user-defined operation (crate docs, "Custom
/// operations").
pub trait CustomOp: Send + Sync + 'static {
    /// A short name for error messages.
    fn name(&self) -> &'static str;

    /// Accumulates `grad_output^T d output / d input_k` into
    /// [`ctx.grad(k)`](CustomBackward::grad) for every input `k` that takes
    /// a gradient. The accumulators may hold other contributions already
    /// (and an input given twice has one accumulator): add, do not
    /// overwrite. `saved` holds the matrices the forward pass saved, in
    /// order. The backward pass may run more than once for one forward
    /// pass (several [`Tape::backward`] calls); if it changes `saved`, it
    /// must leave them ready for another sweep.
    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> Result<()>;
}

/// The methods both contexts have: buffers from the tape's pool, its
/// scratch memory, its parallelism.
macro_rules! pool_access {
    () => {
        /// A `rows x cols` matrix from the tape's pool, contents unspecified:
        /// in the forward pass for the output, intermediates to save, or
        /// temporaries; in the backward pass for temporaries.
        /// [`give`](Self::give) temporaries back.
        pub fn take(&mut self, rows: usize, cols: usize) -> Mat<f64> {
            self.pool.take(rows, cols)
        }

        /// [`take`](Self::take), filled with zeros.
        pub fn take_zeroed(&mut self, rows: usize, cols: usize) -> Mat<f64> {
            self.pool.take_zeroed(rows, cols)
        }

        /// Returns a temporary to the pool.
        pub fn give(&mut self, m: Mat<f64>) {
            self.pool.give(m);
        }

        /// The tape's scratch memory for faer's low-level kernels.
        pub fn scratch(&mut self) -> &mut Scratch {
            self.scratch
        }

        /// The tape's faer parallelism.
        pub fn par(&self) -> Par {
            self.par
        }
    };
}

/// The inputs of a custom node, as both passes see them.
#[derive(Clone, Copy)]
pub struct CustomInputs<'t> {
    parents: &'t [usize],
    nodes: &'t [Node],
    values: &'t [Mat<f64>],
}

impl<'t> CustomInputs<'t> {
    /// Number of inputs.
    pub fn len(&self) -> usize {
        self.parents.len()
    }

    /// Whether the node has no inputs.
    pub fn is_empty(&self) -> bool {
        self.parents.is_empty()
    }

    /// The value of input `k`.
    ///
    /// # Panics
    ///
    /// If `k` is not below [`len`](Self::len) (a bug of the op).
    pub fn get(&self, k: usize) -> MatRef<'t, f64> {
        let values: &'t [Mat<f64>] = self.values;
        values[self.parents[k]].as_ref()
    }

    /// Whether input `k` takes a gradient.
    ///
    /// # Panics
    ///
    /// If `k` is not below [`len`](Self::len).
    pub fn requires_grad(&self, k: usize) -> bool {
        self.nodes[self.parents[k]].needs_grad
    }

    /// Whether any input takes a gradient (otherwise the backward pass
    /// never runs, and nothing needs saving).
    pub fn any_requires_grad(&self) -> bool {
        self.parents.iter().any(|&p| self.nodes[p].needs_grad)
    }
}

/// What the forward pass of a custom node sees: its inputs, the tape's
/// buffer pool, and the node's saved matrices.
pub struct CustomForward<'t> {
    inputs: CustomInputs<'t>,
    pool: &'t mut Pool,
    saved: &'t mut Vec<Mat<f64>>,
    saved_start: usize,
    scratch: &'t mut Scratch,
    jitter: &'t JitterPolicy,
    par: Par,
}

impl<'t> CustomForward<'t> {
    /// The inputs.
    pub fn inputs(&self) -> CustomInputs<'t> {
        self.inputs
    }

    /// The value of input `k` (`self.inputs().get(k)`).
    pub fn input(&self, k: usize) -> MatRef<'t, f64> {
        self.inputs.get(k)
    }

    pool_access!();

    /// Keeps `m` on the node for the backward pass; returns its index in
    /// the backward pass's `saved` slice. Take it from the context so a
    /// reused tape recycles it (a matrix made elsewhere is kept too, and
    /// freed at [`Tape::clear`] if the pool already has enough of its shape).
    pub fn save(&mut self, m: Mat<f64>) -> usize {
        self.saved.push(m);
        self.saved.len() - 1 - self.saved_start
    }

    /// Saves `values` as a `1 x len` row (scalars the backward pass needs);
    /// returns its index as [`save`](Self::save) does.
    pub fn save_scalars(&mut self, values: &[f64]) -> usize {
        let mut m = self.pool.take(1, values.len());
        for (j, &v) in values.iter().enumerate() {
            m[(0, j)] = v;
        }
        self.save(m)
    }

    /// The tape's Cholesky jitter policy.
    pub fn jitter_policy(&self) -> &'t JitterPolicy {
        self.jitter
    }
}

/// What the backward pass of a custom node sees: its inputs and output, the
/// output's cotangent, one gradient accumulator per input, and the pool.
pub struct CustomBackward<'t> {
    inputs: CustomInputs<'t>,
    output: usize,
    grad_output: MatRef<'t, f64>,
    grads: &'t mut [Option<Mat<f64>>],
    pool: &'t mut Pool,
    scratch: &'t mut Scratch,
    par: Par,
}

impl<'t> CustomBackward<'t> {
    /// The inputs.
    pub fn inputs(&self) -> CustomInputs<'t> {
        self.inputs
    }

    /// The value of input `k` (`self.inputs().get(k)`).
    pub fn input(&self, k: usize) -> MatRef<'t, f64> {
        self.inputs.get(k)
    }

    /// The node's value.
    pub fn output(&self) -> MatRef<'t, f64> {
        let values: &'t [Mat<f64>] = self.inputs.values;
        values[self.output].as_ref()
    }

    /// The cotangent of the output (its shape).
    pub fn grad_output(&self) -> MatRef<'t, f64> {
        self.grad_output
    }

    /// The gradient accumulator of input `k` (its shape, taken zeroed from
    /// the pool on first touch), or `None` when the input takes no
    /// gradient. Add into it.
    ///
    /// # Panics
    ///
    /// If `k` is not below the number of inputs.
    pub fn grad(&mut self, k: usize) -> Option<MatMut<'_, f64>> {
        let p = self.inputs.parents[k];
        if !self.inputs.nodes[p].needs_grad {
            return None;
        }
        let (r, c) = (self.inputs.values[p].nrows(), self.inputs.values[p].ncols());
        let pool = &mut *self.pool;
        Some(self.grads[p].get_or_insert_with(|| pool.take_zeroed(r, c)).as_mut())
    }

    pool_access!();
}

impl Tape {
    /// Records a node computed outside the tape (crate docs, "Custom
    /// operations"): `forward` computes the value of `op` at `inputs` from a
    /// [`CustomForward`] and returns it (a matrix taken from the context,
    /// so that a reused tape recycles it); `op.backward` later sends the
    /// gradient back.
    ///
    /// Errors: a stale input variable, an error of `forward` (anything
    /// built from an [`AdError`]), or a non-finite output. On error the tape
    /// is as it was and every buffer taken goes back to the pool.
    pub fn custom<O, E, F>(
        &mut self,
        op: O,
        inputs: impl IntoIterator<Item = Var>,
        forward: F,
    ) -> std::result::Result<Var, E>
    where
        O: CustomOp,
        E: From<AdError>,
        F: FnOnce(&mut CustomForward<'_>) -> std::result::Result<Mat<f64>, E>,
    {
        let start = self.extra.len();
        for v in inputs {
            match self.idx(v) {
                Ok(i) => self.extra.push(i),
                Err(e) => {
                    self.extra.truncate(start);
                    return Err(e.into());
                }
            }
        }
        let saved_start = self.saved.len();
        let result = {
            let mut ctx = CustomForward {
                inputs: CustomInputs {
                    parents: &self.extra[start..],
                    nodes: &self.nodes,
                    values: &self.values,
                },
                pool: &mut self.pool,
                saved: &mut self.saved,
                saved_start,
                scratch: &mut self.scratch,
                jitter: &self.jitter,
                par: self.par,
            };
            forward(&mut ctx)
        };
        let value = match result {
            Ok(v) if crate::linalg::all_finite(v.as_ref()) => v,
            other => {
                let err = match other {
                    Err(e) => e,
                    Ok(v) => {
                        self.pool.give(v);
                        AdError::NonFinite {
                            op: op.name(),
                            what: "the output of a custom op",
                        }
                        .into()
                    }
                };
                for m in self.saved.drain(saved_start..) {
                    self.pool.give(m);
                }
                self.extra.truncate(start);
                return Err(err);
            }
        };
        let needs = self.extra[start..].iter().any(|&p| self.nodes[p].needs_grad);
        self.customs.push(Box::new(op));
        let custom = Op::Custom {
            start,
            len: self.extra.len() - start,
            op: self.customs.len() - 1,
            saved: saved_start,
            saved_len: self.saved.len() - saved_start,
        };
        Ok(self.push_raw(custom, value, needs))
    }

    /// The backward pass of custom node `i` (its op is `Op::Custom`).
    pub(crate) fn custom_vjp(
        &mut self,
        i: usize,
        g: &Mat<f64>,
        (start, len, op, saved, saved_len): (usize, usize, usize, usize, usize),
    ) -> Result<()> {
        let mut ctx = CustomBackward {
            inputs: CustomInputs {
                parents: &self.extra[start..start + len],
                nodes: &self.nodes,
                values: &self.values,
            },
            output: i,
            grad_output: g.as_ref(),
            grads: &mut self.grads,
            pool: &mut self.pool,
            scratch: &mut self.scratch,
            par: self.par,
        };
        self.customs[op].backward(&mut ctx, &mut self.saved[saved..saved + saved_len])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `y = x ⊙ z` elementwise; saves nothing, so its backward reads the
    /// inputs.
    struct Product;

    impl CustomOp for Product {
        fn name(&self) -> &'static str {
            "product"
        }

        fn backward(&self, ctx: &mut CustomBackward<'_>, _saved: &mut [Mat<f64>]) -> Result<()> {
            let (x, z, g) = (ctx.input(0), ctx.input(1), ctx.grad_output());
            for (k, other) in [(0, z), (1, x)] {
                if let Some(mut gk) = ctx.grad(k) {
                    for j in 0..g.ncols() {
                        for i in 0..g.nrows() {
                            gk[(i, j)] += g[(i, j)] * other[(i, j)];
                        }
                    }
                }
            }
            Ok(())
        }
    }

    fn product(tape: &mut Tape, x: Var, z: Var, fail: bool) -> Result<Var> {
        tape.custom(Product, [x, z], |f| {
            let (a, b) = (f.input(0), f.input(1));
            let mut y = f.take(a.nrows(), a.ncols());
            let scratch = f.take(a.nrows(), a.ncols());
            f.save(scratch);
            for j in 0..a.ncols() {
                for i in 0..a.nrows() {
                    y[(i, j)] = if fail { f64::NAN } else { a[(i, j)] * b[(i, j)] };
                }
            }
            Ok(y)
        })
    }

    #[test]
    fn an_input_given_twice_gets_both_contributions() {
        let mut tape = Tape::new();
        let x = tape.param(faer::mat![[1.5, -2.0]]);
        let y = product(&mut tape, x, x, false).unwrap();
        let s = tape.sum(y).unwrap();
        tape.backward(s).unwrap();
        assert_eq!(tape.grad(x).unwrap()[(0, 0)], 3.0);
        assert_eq!(tape.grad(x).unwrap()[(0, 1)], -4.0);
        // A second sweep gives the same gradient (accumulators start afresh).
        tape.backward(s).unwrap();
        assert_eq!(tape.grad(x).unwrap()[(0, 1)], -4.0);
    }

    #[test]
    fn a_failed_forward_pass_leaves_the_tape_as_it_was() {
        let mut tape = Tape::new();
        let x = tape.param(faer::mat![[1.0, 2.0]]);
        let (len, saved, pooled) = (tape.len(), tape.saved.len(), tape.pooled_buffers());
        assert!(matches!(product(&mut tape, x, x, true), Err(AdError::NonFinite { .. })));
        assert_eq!((tape.len(), tape.saved.len(), tape.extra.len()), (len, saved, 0));
        // The output and the saved matrix went back to the pool.
        assert_eq!(tape.pooled_buffers(), pooled + 2);
        let stale = {
            let mut other = Tape::new();
            other.clear();
            other.scalar(1.0)
        };
        assert!(matches!(
            product(&mut tape, x, stale, false),
            Err(AdError::StaleVar { .. })
        ));
        assert_eq!(tape.extra.len(), 0);
    }
}
