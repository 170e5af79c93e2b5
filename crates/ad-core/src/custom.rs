//! The escape hatch for fused operations defined outside this crate.
//!
//! A downstream crate computes a value itself and records it with
//! [`Tape::custom`], passing a [`CustomOp`] that knows its vector-Jacobian
//! product. This is how a crate can fuse, say, an expected reward into one
//! node without `ad-core` knowing about rewards.

use faer::{Mat, MatMut, MatRef};

use crate::error::{AdError, Result};
use crate::tape::{Ctx, Op, Tape, Var};

/// The backward half of a user-defined operation.
pub trait CustomOp: Send + Sync {
    /// A short name for error messages.
    fn name(&self) -> &'static str;

    /// Accumulates `grad_output^T d output / d input_k` into
    /// `grad_inputs[k]` for every `k` whose slot is `Some` (the others take
    /// no gradient). The slots start at zero; add, do not overwrite.
    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        output: MatRef<'_, f64>,
        grad_output: MatRef<'_, f64>,
        grad_inputs: &mut [Option<MatMut<'_, f64>>],
    ) -> Result<()>;
}

pub(crate) fn vjp(
    ctx: &mut Ctx<'_>,
    op: &dyn CustomOp,
    start: usize,
    len: usize,
    out: usize,
    g: &Mat<f64>,
) -> Result<()> {
    let values = ctx.values;
    let parents = &ctx.extra[start..start + len];
    let inputs: Vec<MatRef<'_, f64>> = parents.iter().map(|&p| values[p].as_ref()).collect();
    // Separate zeroed buffers per input, so a variable used twice gets both
    // contributions.
    let mut bufs: Vec<Option<Mat<f64>>> = parents
        .iter()
        .map(|&p| {
            ctx.wants(p)
                .then(|| ctx.pool.take_zeroed(values[p].nrows(), values[p].ncols()))
        })
        .collect();
    {
        let mut slots: Vec<Option<MatMut<'_, f64>>> = bufs.iter_mut().map(|b| b.as_mut().map(|m| m.as_mut())).collect();
        op.backward(&inputs, values[out].as_ref(), g.as_ref(), &mut slots)?;
    }
    for (k, &p) in parents.iter().enumerate() {
        if let Some(b) = bufs[k].take() {
            let acc = ctx.acc(p);
            for j in 0..b.ncols() {
                for i in 0..b.nrows() {
                    acc[(i, j)] += b[(i, j)];
                }
            }
            ctx.give(b);
        }
    }
    Ok(())
}

impl Tape {
    /// Records a node computed outside the tape: `value` is the output of
    /// `op` applied to `inputs`, and `op.backward` gives its gradient.
    pub fn custom(&mut self, inputs: &[Var], value: Mat<f64>, op: Box<dyn CustomOp>) -> Result<Var> {
        let start = self.extra.len();
        for &v in inputs {
            match self.idx(v) {
                Ok(i) => self.extra.push(i),
                Err(e) => {
                    self.extra.truncate(start);
                    return Err(e);
                }
            }
        }
        if !crate::linalg::all_finite(value.as_ref()) {
            self.extra.truncate(start);
            return Err(AdError::NonFinite {
                op: op.name(),
                what: "the output of a custom op",
            });
        }
        let needs = self.extra[start..].iter().any(|&p| self.nodes[p].needs_grad);
        let value = self.pool.adopt(value);
        self.customs.push(op);
        let op = self.customs.len() - 1;
        Ok(self.push_raw(
            Op::Custom {
                start,
                len: inputs.len(),
                op,
            },
            value,
            needs,
        ))
    }
}
