//! Elementwise `add`, `sub`, `mul`, `div` with broadcasting.
//!
//! Broadcasting rules: two equal shapes; or one operand `1 x 1` (a scalar);
//! or one operand `1 x c` (a row) against `r x c`; or one `r x 1` (a column)
//! against `r x c`. The gradient of a broadcast operand is the output
//! gradient summed over the broadcast axes.

use faer::Mat;

use crate::dense;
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
    let full = |m: &Mat<f64>| m.nrows() == r && m.ncols() == c;
    let scalar = |m: &Mat<f64>| m.nrows() == 1 && m.ncols() == 1;
    macro_rules! apply {
        ($f:expr) => {{
            let f = $f;
            if full(a) && full(b) {
                dense::zip_into(out, a, b, f);
            } else if full(a) && scalar(b) {
                let bv = b[(0, 0)];
                dense::map_into(out, a, |x| f(x, bv));
            } else if scalar(a) && full(b) {
                let av = a[(0, 0)];
                dense::map_into(out, b, |y| f(av, y));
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

/// Accumulates into the gradient of one operand `acc` the entries
/// `g(i, j) * h(i, j)` of the output shape, summed over broadcast axes.
/// `h` is the partial derivative of the output with respect to that operand.
fn send(acc: &mut Mat<f64>, g: &Mat<f64>, h: impl Fn(usize, usize) -> f64) {
    reduce_into(acc, g.nrows(), g.ncols(), |i, j| g[(i, j)] * h(i, j));
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, kind: BinaryKind, a: usize, b: usize, out: usize, g: &Mat<f64>) {
    let values = ctx.values;
    let (va, vb, y) = (&values[a], &values[b], &values[out]);
    let gshape = (g.nrows(), g.ncols());
    let full = |m: &Mat<f64>| (m.nrows(), m.ncols()) == gshape;
    let scalar = |m: &Mat<f64>| m.nrows() == 1 && m.ncols() == 1;
    if ctx.wants(a) {
        let (ga, fresh) = ctx.slot(a);
        match kind {
            BinaryKind::Add | BinaryKind::Sub if full(va) => dense::acc_scaled(ga, fresh, g, 1.0),
            BinaryKind::Mul if full(va) && full(vb) => dense::acc_zip(ga, fresh, g, vb, |g, b| g * b),
            BinaryKind::Mul if full(va) && scalar(vb) => dense::acc_scaled(ga, fresh, g, vb[(0, 0)]),
            BinaryKind::Div if full(va) && full(vb) => dense::acc_zip(ga, fresh, g, vb, |g, b| g / b),
            _ if fresh => {
                ga.fill(0.0);
                general_a(kind, ga, g, vb);
            }
            _ => general_a(kind, ga, g, vb),
        }
    }
    if ctx.wants(b) {
        let (gb, fresh) = ctx.slot(b);
        match kind {
            BinaryKind::Add if full(vb) => dense::acc_scaled(gb, fresh, g, 1.0),
            BinaryKind::Sub if full(vb) => dense::acc_scaled(gb, fresh, g, -1.0),
            BinaryKind::Mul if full(vb) && full(va) => dense::acc_zip(gb, fresh, g, va, |g, a| g * a),
            BinaryKind::Mul if full(vb) && scalar(va) => dense::acc_scaled(gb, fresh, g, va[(0, 0)]),
            BinaryKind::Div if full(vb) && full(va) => dense::acc_zip3(gb, fresh, g, y, vb, |g, y, b| -g * y / b),
            _ if fresh => {
                gb.fill(0.0);
                general_b(kind, gb, g, va, vb, y);
            }
            _ => general_b(kind, gb, g, va, vb, y),
        }
    }
}

/// The gradient of the first operand in the broadcasting cases.
fn general_a(kind: BinaryKind, ga: &mut Mat<f64>, g: &Mat<f64>, vb: &Mat<f64>) {
    let scalar = |m: &Mat<f64>| m.nrows() == 1 && m.ncols() == 1;
    let full_g = |m: &Mat<f64>| m.nrows() == g.nrows() && m.ncols() == g.ncols();
    {
        match kind {
            BinaryKind::Mul if scalar(ga) && full_g(vb) => ga[(0, 0)] += dense::sum_zip(g, vb, |g, b| g * b),
            BinaryKind::Add | BinaryKind::Sub => send(ga, g, |_, _| 1.0),
            BinaryKind::Mul => send(ga, g, |i, j| at(vb, i, j)),
            BinaryKind::Div => send(ga, g, |i, j| 1.0 / at(vb, i, j)),
        }
    }
}

/// The gradient of the second operand in the broadcasting cases.
fn general_b(kind: BinaryKind, gb: &mut Mat<f64>, g: &Mat<f64>, va: &Mat<f64>, vb: &Mat<f64>, y: &Mat<f64>) {
    let scalar = |m: &Mat<f64>| m.nrows() == 1 && m.ncols() == 1;
    let full_g = |m: &Mat<f64>| m.nrows() == g.nrows() && m.ncols() == g.ncols();
    {
        match kind {
            BinaryKind::Mul if scalar(gb) && full_g(va) => gb[(0, 0)] += dense::sum_zip(g, va, |g, a| g * a),
            BinaryKind::Add => send(gb, g, |_, _| 1.0),
            BinaryKind::Sub => send(gb, g, |_, _| -1.0),
            BinaryKind::Mul => send(gb, g, |i, j| at(va, i, j)),
            BinaryKind::Div => send(gb, g, |i, j| -y[(i, j)] / at(vb, i, j)),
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
