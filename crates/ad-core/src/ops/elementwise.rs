//! Elementwise `add`, `sub`, `mul`, `div` with broadcasting.
//!
//! Broadcasting rules: two equal shapes; or one operand `1 x 1` (a scalar);
//! or one operand `1 x c` (a row) against `r x c`; or one `r x 1` (a column)
//! against `r x c`. The gradient of a broadcast operand is the output
//! gradient summed over the broadcast axes.

use faer::Mat;

use crate::error::{AdError, Result, Shape};
use crate::tape::{Ctx, Op, Tape, Var};

/// Which binary operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BinaryKind {
    Add,
    Sub,
    Mul,
    Div,
}

impl BinaryKind {
    fn name(self) -> &'static str {
        match self {
            BinaryKind::Add => "add",
            BinaryKind::Sub => "sub",
            BinaryKind::Mul => "mul",
            BinaryKind::Div => "div",
        }
    }
}

/// The broadcast shape of two operands, or `None` if they do not broadcast.
pub(crate) fn broadcast_shape(a: Shape, b: Shape) -> Option<Shape> {
    let dim = |x: usize, y: usize| {
        if x == y {
            Some(x)
        } else if x == 1 {
            Some(y)
        } else if y == 1 {
            Some(x)
        } else {
            None
        }
    };
    Some((dim(a.0, b.0)?, dim(a.1, b.1)?))
}

#[inline]
fn at(m: &Mat<f64>, i: usize, j: usize) -> f64 {
    let r = if m.nrows() == 1 { 0 } else { i };
    let c = if m.ncols() == 1 { 0 } else { j };
    m[(r, c)]
}

fn forward(kind: BinaryKind, a: &Mat<f64>, b: &Mat<f64>, out: &mut Mat<f64>) {
    let (r, c) = (out.nrows(), out.ncols());
    let same = a.nrows() == r && a.ncols() == c && b.nrows() == r && b.ncols() == c;
    macro_rules! apply {
        ($f:expr) => {{
            let f = $f;
            if same {
                for j in 0..c {
                    for i in 0..r {
                        out[(i, j)] = f(a[(i, j)], b[(i, j)]);
                    }
                }
            } else {
                for j in 0..c {
                    for i in 0..r {
                        out[(i, j)] = f(at(a, i, j), at(b, i, j));
                    }
                }
            }
        }};
    }
    match kind {
        BinaryKind::Add => apply!(|x: f64, y: f64| x + y),
        BinaryKind::Sub => apply!(|x: f64, y: f64| x - y),
        BinaryKind::Mul => apply!(|x: f64, y: f64| x * y),
        BinaryKind::Div => apply!(|x: f64, y: f64| x / y),
    }
}

/// Adds `f(i, j)` over the output shape into a possibly broadcast gradient.
#[inline]
fn reduce_into(acc: &mut Mat<f64>, rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) {
    let (ar, ac) = (acc.nrows(), acc.ncols());
    for j in 0..cols {
        let jj = if ac == 1 { 0 } else { j };
        for i in 0..rows {
            let ii = if ar == 1 { 0 } else { i };
            acc[(ii, jj)] += f(i, j);
        }
    }
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, kind: BinaryKind, a: usize, b: usize, out: usize, g: &Mat<f64>) {
    let values = ctx.values;
    let (va, vb, y) = (&values[a], &values[b], &values[out]);
    let (r, c) = (g.nrows(), g.ncols());
    if ctx.wants(a) {
        let ga = ctx.acc(a);
        match kind {
            BinaryKind::Add | BinaryKind::Sub => reduce_into(ga, r, c, |i, j| g[(i, j)]),
            BinaryKind::Mul => reduce_into(ga, r, c, |i, j| g[(i, j)] * at(vb, i, j)),
            BinaryKind::Div => reduce_into(ga, r, c, |i, j| g[(i, j)] / at(vb, i, j)),
        }
    }
    if ctx.wants(b) {
        let gb = ctx.acc(b);
        match kind {
            BinaryKind::Add => reduce_into(gb, r, c, |i, j| g[(i, j)]),
            BinaryKind::Sub => reduce_into(gb, r, c, |i, j| -g[(i, j)]),
            BinaryKind::Mul => reduce_into(gb, r, c, |i, j| g[(i, j)] * at(va, i, j)),
            BinaryKind::Div => reduce_into(gb, r, c, |i, j| -g[(i, j)] * y[(i, j)] / at(vb, i, j)),
        }
    }
}

impl Tape {
    fn binary(&mut self, kind: BinaryKind, a: Var, b: Var) -> Result<Var> {
        let (ia, ib) = (self.idx(a)?, self.idx(b)?);
        let (sa, sb) = (self.shape_of(ia), self.shape_of(ib));
        let (r, c) = broadcast_shape(sa, sb).ok_or(AdError::ShapeMismatch {
            op: kind.name(),
            left: sa,
            right: sb,
        })?;
        let mut out = self.pool.take(r, c);
        forward(kind, &self.values[ia], &self.values[ib], &mut out);
        Ok(self.push(Op::Binary { kind, a: ia, b: ib }, out, &[ia, ib]))
    }

    /// `a + b`, elementwise with broadcasting (module docs of `elementwise`).
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Add, a, b)
    }

    /// `a - b`, elementwise with broadcasting.
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Sub, a, b)
    }

    /// `a * b` (Hadamard product), elementwise with broadcasting.
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Mul, a, b)
    }

    /// `a / b`, elementwise with broadcasting.
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Div, a, b)
    }
}
