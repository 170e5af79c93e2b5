//! Elementwise functions of one matrix.
//!
//! Each derivative is written in terms of the input `x` and, where cheaper,
//! the output `y` (e.g. `d exp = y`, `d tanh = 1 - y^2`).

use faer::Mat;

use crate::error::Result;
use crate::tape::{Ctx, Op, Tape, Var};

/// Which elementwise function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum UnaryKind {
    Neg,
    Exp,
    Log,
    Sqrt,
    Square,
    Abs,
    Tanh,
    Sin,
    Cos,
    Relu,
    Softplus,
    Sigmoid,
    Elu,
}

/// `log(1 + exp(x))` without overflow.
#[inline]
pub(crate) fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// `1 / (1 + exp(-x))` without overflow.
#[inline]
pub(crate) fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

impl UnaryKind {
    #[inline]
    fn f(self, x: f64) -> f64 {
        match self {
            UnaryKind::Neg => -x,
            UnaryKind::Exp => x.exp(),
            UnaryKind::Log => x.ln(),
            UnaryKind::Sqrt => x.sqrt(),
            UnaryKind::Square => x * x,
            UnaryKind::Abs => x.abs(),
            UnaryKind::Tanh => x.tanh(),
            UnaryKind::Sin => x.sin(),
            UnaryKind::Cos => x.cos(),
            UnaryKind::Relu => x.max(0.0),
            UnaryKind::Softplus => softplus(x),
            UnaryKind::Sigmoid => sigmoid(x),
            UnaryKind::Elu => {
                if x > 0.0 {
                    x
                } else {
                    x.exp_m1()
                }
            }
        }
    }

    /// `dy/dx` from the input and the output.
    #[inline]
    fn df(self, x: f64, y: f64) -> f64 {
        match self {
            UnaryKind::Neg => -1.0,
            UnaryKind::Exp => y,
            UnaryKind::Log => 1.0 / x,
            UnaryKind::Sqrt => 0.5 / y,
            UnaryKind::Square => 2.0 * x,
            UnaryKind::Abs => {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            UnaryKind::Tanh => 1.0 - y * y,
            UnaryKind::Sin => x.cos(),
            UnaryKind::Cos => -x.sin(),
            UnaryKind::Relu => {
                if x > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            UnaryKind::Softplus => sigmoid(x),
            UnaryKind::Sigmoid => y * (1.0 - y),
            UnaryKind::Elu => {
                if x > 0.0 {
                    1.0
                } else {
                    y + 1.0
                }
            }
        }
    }
}

pub(crate) fn vjp(ctx: &mut Ctx<'_>, kind: UnaryKind, a: usize, out: usize, g: &Mat<f64>) {
    if !ctx.wants(a) {
        return;
    }
    let values = ctx.values;
    let (x, y) = (&values[a], &values[out]);
    let (ga, fresh) = ctx.slot(a);
    macro_rules! go {
        ($k:expr) => {
            crate::dense::acc_zip3(ga, fresh, g, x, y, |g, x, y| g * $k.df(x, y))
        };
    }
    // One monomorphised loop per function: the match stays out of the loop.
    match kind {
        UnaryKind::Neg => go!(UnaryKind::Neg),
        UnaryKind::Exp => go!(UnaryKind::Exp),
        UnaryKind::Log => go!(UnaryKind::Log),
        UnaryKind::Sqrt => go!(UnaryKind::Sqrt),
        UnaryKind::Square => go!(UnaryKind::Square),
        UnaryKind::Abs => go!(UnaryKind::Abs),
        UnaryKind::Tanh => go!(UnaryKind::Tanh),
        UnaryKind::Sin => go!(UnaryKind::Sin),
        UnaryKind::Cos => go!(UnaryKind::Cos),
        UnaryKind::Relu => go!(UnaryKind::Relu),
        UnaryKind::Softplus => go!(UnaryKind::Softplus),
        UnaryKind::Sigmoid => go!(UnaryKind::Sigmoid),
        UnaryKind::Elu => go!(UnaryKind::Elu),
    }
}

macro_rules! unary_methods {
    ($($(#[$doc:meta])* $name:ident => $kind:ident;)*) => {
        impl Tape {
            fn unary(&mut self, kind: UnaryKind, a: Var) -> Result<Var> {
                let ia = self.idx(a)?;
                let (r, c) = self.shape_of(ia);
                let mut out = self.pool.take(r, c);
                let x = &self.values[ia];
                macro_rules! go {
                    ($k:expr) => {
                        crate::dense::map_into(&mut out, x, |x| $k.f(x))
                    };
                }
                match kind {
                    UnaryKind::Neg => go!(UnaryKind::Neg),
                    UnaryKind::Exp => go!(UnaryKind::Exp),
                    UnaryKind::Log => go!(UnaryKind::Log),
                    UnaryKind::Sqrt => go!(UnaryKind::Sqrt),
                    UnaryKind::Square => go!(UnaryKind::Square),
                    UnaryKind::Abs => go!(UnaryKind::Abs),
                    UnaryKind::Tanh => go!(UnaryKind::Tanh),
                    UnaryKind::Sin => go!(UnaryKind::Sin),
                    UnaryKind::Cos => go!(UnaryKind::Cos),
                    UnaryKind::Relu => go!(UnaryKind::Relu),
                    UnaryKind::Softplus => go!(UnaryKind::Softplus),
                    UnaryKind::Sigmoid => go!(UnaryKind::Sigmoid),
                    UnaryKind::Elu => go!(UnaryKind::Elu),
                }
                Ok(self.push(Op::Unary { kind, a: ia }, out, &[ia]))
            }
            $(
                $(#[$doc])*
                pub fn $name(&mut self, a: Var) -> Result<Var> {
                    self.unary(UnaryKind::$kind, a)
                }
            )*
        }
    };
}

unary_methods! {
    /// `-a`.
    neg => Neg;
    /// `exp(a)`, elementwise.
    exp => Exp;
    /// Natural logarithm, elementwise (NaN or `-inf` outside the domain, as `f64::ln`).
    log => Log;
    /// Square root, elementwise.
    sqrt => Sqrt;
    /// `a^2`, elementwise.
    square => Square;
    /// `|a|`, elementwise; its derivative at 0 is taken as 0.
    abs => Abs;
    /// `tanh(a)`, elementwise.
    tanh => Tanh;
    /// `sin(a)`, elementwise.
    sin => Sin;
    /// `cos(a)`, elementwise.
    cos => Cos;
    /// `max(a, 0)`, elementwise; its derivative at 0 is taken as 0.
    relu => Relu;
    /// `log(1 + exp(a))`, elementwise, computed without overflow.
    softplus => Softplus;
    /// `1 / (1 + exp(-a))`, elementwise.
    sigmoid => Sigmoid;
    /// ELU with `alpha = 1`: `a` for `a > 0`, `exp(a) - 1` otherwise.
    elu => Elu;
}
