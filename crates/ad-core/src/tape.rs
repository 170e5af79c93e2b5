//! The tape: an append-only arena of matrix-valued nodes in topological order.
//!
//! Every value is a dense `faer::Mat<f64>` (a scalar is `1 x 1`). Each
//! operation appends one node holding its value and how to send a gradient
//! back to its parents. [`Tape::backward`] is one reverse scan over the
//! arena. [`Tape::clear`] hands every buffer to a pool, so rebuilding the
//! same computation reuses the memory of the last pass.

use faer::{Mat, MatRef, Par};

use crate::custom::CustomOp;
use crate::error::{AdError, Result, Shape};
use crate::linalg::{JitterPolicy, Scratch};
use crate::ops;
use crate::pool::Pool;

/// A handle to a node of a [`Tape`]: small, `Copy`, and valid until the tape
/// is cleared (using it afterwards is an [`AdError::StaleVar`] error).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Var {
    pub(crate) index: u32,
    pub(crate) generation: u32,
}

impl Var {
    /// Position of the node on its tape.
    pub fn index(self) -> usize {
        self.index as usize
    }
}

/// How a node was computed. One arm per operation; the backward pass is one
/// exhaustive `match` over this enum (see [`Tape::backward_with`]).
#[derive(Debug, Clone)]
pub(crate) enum Op {
    Leaf,
    Binary {
        kind: ops::elementwise::BinaryKind,
        a: usize,
        b: usize,
    },
    Unary {
        kind: ops::unary::UnaryKind,
        a: usize,
    },
    Scale {
        a: usize,
        c: f64,
    },
    Shift {
        a: usize,
    },
    Powi {
        a: usize,
        n: i32,
    },
    MatMul {
        a: usize,
        b: usize,
        ta: bool,
        tb: bool,
    },
    Transpose {
        a: usize,
    },
    Sum {
        a: usize,
    },
    SumRows {
        a: usize,
    },
    SumCols {
        a: usize,
    },
    Dot {
        a: usize,
        b: usize,
    },
    Trace {
        a: usize,
    },
    Block {
        a: usize,
        r0: usize,
        c0: usize,
    },
    Concat {
        start: usize,
        len: usize,
        horizontal: bool,
    },
    Diag {
        a: usize,
    },
    AddDiag {
        a: usize,
        d: usize,
    },
    DiagMat {
        a: usize,
    },
    SqDist {
        a: usize,
        b: usize,
        s: Option<usize>,
    },
    Cholesky {
        a: usize,
        jitter: f64,
    },
    TriSolve {
        l: usize,
        b: usize,
        spec: ops::triangular::TriSolveSpec,
    },
    CholSolve {
        l: usize,
        b: usize,
    },
    LogDetChol {
        l: usize,
    },
    SpdSolve {
        a: usize,
        b: usize,
        factor: usize,
        jitter: f64,
    },
    /// A [`CustomOp`]: parents `extra[start..start + len]`, the op
    /// `customs[op]`, its saved matrices `saved[saved..saved + saved_len]`.
    Custom {
        start: usize,
        len: usize,
        op: usize,
        saved: usize,
        saved_len: usize,
    },
}

#[derive(Debug)]
pub(crate) struct Node {
    pub(crate) op: Op,
    pub(crate) needs_grad: bool,
}

/// A Wengert list of matrix operations with reverse-mode differentiation.
///
/// ```
/// use ad_core::Tape;
/// let mut tape = Tape::new();
/// let x = tape.param(faer::mat![[1.0, 2.0], [3.0, 4.0]]);
/// let y = tape.exp(x)?;
/// let s = tape.sum(y)?;
/// tape.backward(s)?;
/// let g = tape.grad(x).expect("x is a parameter");
/// assert!((g[(1, 0)] - 3.0f64.exp()).abs() < 1e-12);
/// # Ok::<(), ad_core::AdError>(())
/// ```
pub struct Tape {
    pub(crate) nodes: Vec<Node>,
    pub(crate) values: Vec<Mat<f64>>,
    pub(crate) grads: Vec<Option<Mat<f64>>>,
    /// Parent lists of variadic ops (concatenation, custom ops).
    pub(crate) extra: Vec<usize>,
    /// Matrices saved by ops for their backward pass (Cholesky factors...).
    pub(crate) saved: Vec<Mat<f64>>,
    pub(crate) customs: Vec<Box<dyn CustomOp>>,
    pub(crate) pool: Pool,
    pub(crate) scratch: Scratch,
    pub(crate) jitter: JitterPolicy,
    pub(crate) par: Par,
    generation: u32,
}

impl Default for Tape {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for Tape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tape")
            .field("nodes", &self.nodes.len())
            .field("pooled_buffers", &self.pool.len())
            .field("generation", &self.generation)
            .finish()
    }
}

impl Tape {
    /// An empty tape with the default jitter policy and sequential kernels.
    pub fn new() -> Self {
        Self {
            nodes: Vec::new(),
            values: Vec::new(),
            grads: Vec::new(),
            extra: Vec::new(),
            saved: Vec::new(),
            customs: Vec::new(),
            pool: Pool::default(),
            scratch: Scratch::default(),
            jitter: JitterPolicy::default(),
            par: Par::Seq,
            generation: 0,
        }
    }

    /// Replaces the jitter policy used by every Cholesky on this tape.
    pub fn set_jitter_policy(&mut self, policy: JitterPolicy) {
        self.jitter = policy;
    }

    /// The jitter policy in force.
    pub fn jitter_policy(&self) -> &JitterPolicy {
        &self.jitter
    }

    /// Sets faer's parallelism for the dense kernels (default `Par::Seq`).
    pub fn set_par(&mut self, par: Par) {
        self.par = par;
    }

    /// Removes every node, keeping all buffers for reuse. Variables created
    /// before the call become stale.
    pub fn clear(&mut self) {
        for m in self.values.drain(..) {
            self.pool.give(m);
        }
        for m in self.saved.drain(..) {
            self.pool.give(m);
        }
        for m in self.grads.drain(..).flatten() {
            self.pool.give(m);
        }
        self.nodes.clear();
        self.extra.clear();
        self.customs.clear();
        self.generation = self.generation.wrapping_add(1);
    }

    /// Number of nodes on the tape.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the tape has no nodes.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Number of buffers waiting in the recycling pool.
    pub fn pooled_buffers(&self) -> usize {
        self.pool.len()
    }

    // ----- leaves -------------------------------------------------------------

    /// A leaf that takes a gradient.
    pub fn param(&mut self, value: Mat<f64>) -> Var {
        self.push_leaf(value, true)
    }

    /// A leaf that takes no gradient (data, fixed matrices).
    pub fn constant(&mut self, value: Mat<f64>) -> Var {
        self.push_leaf(value, false)
    }

    /// A parameter copied from a matrix view into a recycled buffer.
    pub fn param_ref(&mut self, value: MatRef<'_, f64>) -> Var {
        let mut m = self.pool.take(value.nrows(), value.ncols());
        m.copy_from(value);
        self.push_leaf(m, true)
    }

    /// A constant copied from a matrix view into a recycled buffer.
    pub fn constant_ref(&mut self, value: MatRef<'_, f64>) -> Var {
        let mut m = self.pool.take(value.nrows(), value.ncols());
        m.copy_from(value);
        self.push_leaf(m, false)
    }

    /// A `rows x cols` parameter read from `data` in row-major order.
    pub fn param_slice(&mut self, rows: usize, cols: usize, data: &[f64]) -> Result<Var> {
        let m = self.matrix_from_slice(rows, cols, data)?;
        Ok(self.push_leaf(m, true))
    }

    /// A `rows x cols` constant read from `data` in row-major order.
    pub fn constant_slice(&mut self, rows: usize, cols: usize, data: &[f64]) -> Result<Var> {
        let m = self.matrix_from_slice(rows, cols, data)?;
        Ok(self.push_leaf(m, false))
    }

    /// A `1 x 1` parameter.
    pub fn param_scalar(&mut self, value: f64) -> Var {
        let mut m = self.pool.take(1, 1);
        m[(0, 0)] = value;
        self.push_leaf(m, true)
    }

    /// A `1 x 1` constant.
    pub fn scalar(&mut self, value: f64) -> Var {
        let mut m = self.pool.take(1, 1);
        m[(0, 0)] = value;
        self.push_leaf(m, false)
    }

    fn matrix_from_slice(&mut self, rows: usize, cols: usize, data: &[f64]) -> Result<Mat<f64>> {
        if data.len() != rows * cols {
            return Err(AdError::LengthMismatch {
                what: "matrix data",
                expected: rows * cols,
                got: data.len(),
            });
        }
        let mut m = self.pool.take(rows, cols);
        for i in 0..rows {
            for j in 0..cols {
                m[(i, j)] = data[i * cols + j];
            }
        }
        Ok(m)
    }

    fn push_leaf(&mut self, value: Mat<f64>, needs_grad: bool) -> Var {
        self.push_raw(Op::Leaf, value, needs_grad)
    }

    // ----- access -------------------------------------------------------------

    /// The value of a node.
    pub fn value(&self, v: Var) -> Result<MatRef<'_, f64>> {
        Ok(self.values[self.idx(v)?].as_ref())
    }

    /// The value of a `1 x 1` node.
    pub fn scalar_value(&self, v: Var) -> Result<f64> {
        let m = &self.values[self.idx(v)?];
        if m.nrows() != 1 || m.ncols() != 1 {
            return Err(AdError::NotScalar {
                shape: (m.nrows(), m.ncols()),
            });
        }
        Ok(m[(0, 0)])
    }

    /// The shape of a node.
    pub fn shape(&self, v: Var) -> Result<Shape> {
        let m = &self.values[self.idx(v)?];
        Ok((m.nrows(), m.ncols()))
    }

    /// Whether gradients flow into this node (it is a parameter or depends on one).
    pub fn requires_grad(&self, v: Var) -> Result<bool> {
        Ok(self.nodes[self.idx(v)?].needs_grad)
    }

    /// The gradient of the last [`backward`](Self::backward) output with respect
    /// to `v`, or `None` when no gradient reached it (a constant, or a node the
    /// output does not depend on, or a stale variable).
    pub fn grad(&self, v: Var) -> Option<MatRef<'_, f64>> {
        let i = self.idx(v).ok()?;
        self.grads.get(i)?.as_ref().map(|g| g.as_ref())
    }

    /// Writes the gradient with respect to `v` into `out` in row-major order,
    /// zeros when none reached it.
    pub fn grad_into(&self, v: Var, out: &mut [f64]) -> Result<()> {
        let (r, c) = self.shape(v)?;
        if out.len() != r * c {
            return Err(AdError::LengthMismatch {
                what: "gradient buffer",
                expected: r * c,
                got: out.len(),
            });
        }
        match self.grad(v) {
            Some(g) => {
                for i in 0..r {
                    for j in 0..c {
                        out[i * c + j] = g[(i, j)];
                    }
                }
            }
            None => out.fill(0.0),
        }
        Ok(())
    }

    /// The absolute jitter added by the Cholesky (or SPD solve) that
    /// produced `v`, if `v` is such a node.
    pub fn jitter_used(&self, v: Var) -> Option<f64> {
        let i = self.idx(v).ok()?;
        match self.nodes[i].op {
            Op::Cholesky { jitter, .. } | Op::SpdSolve { jitter, .. } => Some(jitter),
            _ => None,
        }
    }

    // ----- plumbing for the op modules ----------------------------------------

    pub(crate) fn idx(&self, v: Var) -> Result<usize> {
        let i = v.index as usize;
        if v.generation != self.generation || i >= self.nodes.len() {
            return Err(AdError::StaleVar {
                index: i,
                tape: self.generation,
                var: v.generation,
            });
        }
        Ok(i)
    }

    pub(crate) fn shape_of(&self, i: usize) -> Shape {
        (self.values[i].nrows(), self.values[i].ncols())
    }

    pub(crate) fn push_raw(&mut self, op: Op, value: Mat<f64>, needs_grad: bool) -> Var {
        let index = self.nodes.len() as u32;
        self.nodes.push(Node { op, needs_grad });
        self.values.push(value);
        Var {
            index,
            generation: self.generation,
        }
    }

    /// Appends a node whose gradient flag is inherited from its parents.
    pub(crate) fn push(&mut self, op: Op, value: Mat<f64>, parents: &[usize]) -> Var {
        let needs_grad = parents.iter().any(|&p| self.nodes[p].needs_grad);
        self.push_raw(op, value, needs_grad)
    }

    pub(crate) fn save(&mut self, m: Mat<f64>) -> usize {
        self.saved.push(m);
        self.saved.len() - 1
    }

    // ----- the reverse sweep ----------------------------------------------------

    /// Reverse sweep from a `1 x 1` output: afterwards [`grad`](Self::grad)
    /// holds `d output / d v` for every node `v` that requires a gradient.
    pub fn backward(&mut self, output: Var) -> Result<()> {
        let i = self.idx(output)?;
        let shape = self.shape_of(i);
        if shape != (1, 1) {
            return Err(AdError::NotScalar { shape });
        }
        let mut seed = self.pool.take(1, 1);
        seed[(0, 0)] = 1.0;
        self.sweep(i, seed)
    }

    /// Reverse sweep seeded with a cotangent `seed` of the output's shape: the
    /// gradients are then the vector-Jacobian product `seed^T J`.
    pub fn backward_with(&mut self, output: Var, seed: MatRef<'_, f64>) -> Result<()> {
        let i = self.idx(output)?;
        let shape = self.shape_of(i);
        if shape != (seed.nrows(), seed.ncols()) {
            return Err(AdError::ShapeMismatch {
                op: "backward_with",
                left: shape,
                right: (seed.nrows(), seed.ncols()),
            });
        }
        let mut s = self.pool.take(shape.0, shape.1);
        s.copy_from(seed);
        self.sweep(i, s)
    }

    fn sweep(&mut self, out: usize, seed: Mat<f64>) -> Result<()> {
        for g in self.grads.drain(..).flatten() {
            self.pool.give(g);
        }
        self.grads.resize_with(self.nodes.len(), || None);
        self.grads[out] = Some(seed);
        for i in (0..=out).rev() {
            if !self.nodes[i].needs_grad {
                continue;
            }
            let Some(g) = self.grads[i].take() else {
                continue;
            };
            let result = self.node_vjp(i, &g);
            self.grads[i] = Some(g);
            result?;
        }
        Ok(())
    }

    /// Sends the gradient `g` of node `i` to its parents. The one exhaustive
    /// match of the crate: every op's vector-Jacobian product is one arm.
    fn node_vjp(&mut self, i: usize, g: &Mat<f64>) -> Result<()> {
        let op = self.nodes[i].op.clone();
        let mut ctx = Ctx {
            nodes: &self.nodes,
            values: &self.values,
            grads: &mut self.grads,
            pool: &mut self.pool,
            saved: &self.saved,
            extra: &self.extra,
            par: self.par,
        };
        match op {
            Op::Leaf => {}
            Op::Binary { kind, a, b } => ops::elementwise::vjp(&mut ctx, kind, a, b, i, g),
            Op::Unary { kind, a } => ops::unary::vjp(&mut ctx, kind, a, i, g),
            Op::Scale { a, c } => ops::scalar::vjp_scale(&mut ctx, a, c, g),
            Op::Shift { a } => ops::scalar::vjp_shift(&mut ctx, a, g),
            Op::Powi { a, n } => ops::scalar::vjp_powi(&mut ctx, a, n, g),
            Op::MatMul { a, b, ta, tb } => ops::matmul::vjp(&mut ctx, a, b, ta, tb, g),
            Op::Transpose { a } => ops::shape::vjp_transpose(&mut ctx, a, g),
            Op::Sum { a } => ops::reduce::vjp_sum(&mut ctx, a, g),
            Op::SumRows { a } => ops::reduce::vjp_sum_rows(&mut ctx, a, g),
            Op::SumCols { a } => ops::reduce::vjp_sum_cols(&mut ctx, a, g),
            Op::Dot { a, b } => ops::reduce::vjp_dot(&mut ctx, a, b, g),
            Op::Trace { a } => ops::reduce::vjp_trace(&mut ctx, a, g),
            Op::Block { a, r0, c0 } => ops::shape::vjp_block(&mut ctx, a, r0, c0, g),
            Op::Concat { start, len, horizontal } => ops::shape::vjp_concat(&mut ctx, start, len, horizontal, g),
            Op::Diag { a } => ops::shape::vjp_diag(&mut ctx, a, g),
            Op::DiagMat { a } => ops::shape::vjp_diag_mat(&mut ctx, a, g),
            Op::AddDiag { a, d } => ops::diagonal::vjp(&mut ctx, a, d, g),
            Op::SqDist { a, b, s } => ops::sqdist::vjp(&mut ctx, a, b, s, g),
            Op::Cholesky { a, .. } => ops::cholesky::vjp(&mut ctx, a, i, g),
            Op::TriSolve { l, b, spec } => ops::triangular::vjp(&mut ctx, l, b, spec, i, g),
            Op::CholSolve { l, b } => ops::solve::vjp_chol_solve(&mut ctx, l, b, i, g),
            Op::LogDetChol { l } => ops::logdet::vjp(&mut ctx, l, g),
            Op::SpdSolve { a, b, factor, .. } => ops::solve::vjp_spd_solve(&mut ctx, a, b, factor, i, g),
            Op::Custom {
                start,
                len,
                op,
                saved,
                saved_len,
            } => self.custom_vjp(i, g, (start, len, op, saved, saved_len))?,
        }
        Ok(())
    }
}

/// What a vector-Jacobian product may touch: the values (read), the gradients
/// of the parents (accumulate), the pool (for temporaries).
pub(crate) struct Ctx<'t> {
    pub(crate) nodes: &'t [Node],
    pub(crate) values: &'t [Mat<f64>],
    pub(crate) grads: &'t mut [Option<Mat<f64>>],
    pub(crate) pool: &'t mut Pool,
    pub(crate) saved: &'t [Mat<f64>],
    pub(crate) extra: &'t [usize],
    pub(crate) par: Par,
}

impl Ctx<'_> {
    /// Whether node `p` takes a gradient.
    pub(crate) fn wants(&self, p: usize) -> bool {
        self.nodes[p].needs_grad
    }

    /// The gradient accumulator of node `p`, zeroed on first touch.
    pub(crate) fn acc(&mut self, p: usize) -> &mut Mat<f64> {
        let (r, c) = (self.values[p].nrows(), self.values[p].ncols());
        let pool = &mut *self.pool;
        self.grads[p].get_or_insert_with(|| pool.take_zeroed(r, c))
    }

    /// The gradient slot of node `p` and whether it is fresh: a fresh slot
    /// holds garbage and must be written, not accumulated into.
    pub(crate) fn slot(&mut self, p: usize) -> (&mut Mat<f64>, bool) {
        let (r, c) = (self.values[p].nrows(), self.values[p].ncols());
        let fresh = self.grads[p].is_none();
        let pool = &mut *self.pool;
        (self.grads[p].get_or_insert_with(|| pool.take(r, c)), fresh)
    }

    /// A temporary buffer; give it back with [`Ctx::give`].
    pub(crate) fn temp(&mut self, rows: usize, cols: usize) -> Mat<f64> {
        self.pool.take(rows, cols)
    }

    pub(crate) fn give(&mut self, m: Mat<f64>) {
        self.pool.give(m);
    }
}
