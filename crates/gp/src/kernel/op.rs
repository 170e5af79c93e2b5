//! `k(A, B)` as one custom node of the tape (gradient formulas in the
//! module docs of [`crate::kernel`]).

use ad_core::{AdError, CustomBackward, CustomOp, Tape, Var};
use faer::Mat;

use super::dense::{cross_into, inverse_squares_into, row_into, scaled_sqdist_col};
use super::{Kernel, KernelVars, with_profile};
use crate::error::{GpError, Result};
use crate::util::col;

/// The backward half of the kernel node (zero-sized for the built-in
/// kernels); the node saves `1 / l_k^2` (`d x 1`).
struct CrossCovariance<K> {
    kernel: K,
}

impl<K: Kernel> CustomOp for CrossCovariance<K> {
    fn name(&self) -> &'static str {
        "gp kernel matrix"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let (Some(inv), 4) = (saved.first(), ctx.inputs().len()) else {
            return Err(AdError::LengthMismatch {
                what: "gp kernel matrix inputs",
                expected: 4,
                got: ctx.inputs().len(),
            });
        };
        let (a, b, l, g) = (ctx.input(0), ctx.input(1), ctx.input(2), ctx.grad_output());
        let (n, m, d) = (a.nrows(), b.nrows(), a.ncols());
        let sf2 = ctx.input(3)[(0, 0)];
        let inv = inv.col_as_slice(0);
        let inputs = ctx.inputs();
        let (want_a, want_b, want_l) = (
            inputs.requires_grad(0),
            inputs.requires_grad(1),
            inputs.requires_grad(2),
        );
        let mut d_sf2 = 0.0;
        let mut ga = want_a.then(|| ctx.take_zeroed(n, d));
        // t, tt (n each); brow, gb_row, d_inv (d each).
        let mut work = ctx.take(2 * n + 3 * d, 1);
        let (t, rest) = work.col_as_slice_mut(0).split_at_mut(n);
        let (tt, rest) = rest.split_at_mut(n);
        let (brow, rest) = rest.split_at_mut(d);
        let (gb_row, rest) = rest.split_at_mut(d);
        let d_inv = &mut rest[..d];
        d_inv.fill(0.0);
        for j in 0..m {
            row_into(brow, b, j);
            scaled_sqdist_col(t, a, 0, brow, inv);
            for i in 0..n {
                let r = self.kernel.correlation(t[i]);
                let gij = g[(i, j)];
                d_sf2 += gij * r;
                tt[i] = gij * sf2 * self.kernel.correlation_slope(t[i], r);
            }
            if !(want_a || want_b || want_l) {
                continue;
            }
            gb_row.fill(0.0);
            for k in 0..d {
                let (bk, ak) = (brow[k], col(a, k));
                let two_s = 2.0 * inv[k];
                let mut acc_b = 0.0;
                let mut acc_l = 0.0;
                for i in 0..n {
                    let diff = ak[i] - bk;
                    let w = tt[i] * diff;
                    acc_b += w;
                    acc_l += w * diff;
                    if let Some(ga) = ga.as_mut() {
                        ga[(i, k)] += two_s * w;
                    }
                }
                gb_row[k] = -two_s * acc_b;
                d_inv[k] += acc_l;
            }
            if let Some(mut gb) = ctx.grad(1) {
                for k in 0..d {
                    gb[(j, k)] += gb_row[k];
                }
            }
        }
        if let (Some(mut dst), Some(src)) = (ctx.grad(0), ga.as_ref()) {
            for k in 0..d {
                for i in 0..n {
                    dst[(i, k)] += src[(i, k)];
                }
            }
        }
        if let Some(mut gl) = ctx.grad(2) {
            // d t / d l_k = -2 (diff)^2 / l_k^3.
            for k in 0..d {
                let lk = l[(0, k)];
                gl[(0, k)] += -2.0 * d_inv[k] / (lk * lk * lk);
            }
        }
        if let Some(mut gs) = ctx.grad(3) {
            gs[(0, 0)] += d_sf2;
        }
        if let Some(ga) = ga {
            ctx.give(ga);
        }
        ctx.give(work);
        Ok(())
    }
}

/// Checks the kernel hyperparameters on a tape (lengthscales a `1 x d` row
/// of positive finite values, signal variance a non-negative finite
/// `1 x 1`) and returns the signal variance.
pub(crate) fn read_kernel_vars(tape: &Tape, d: usize, hypers: KernelVars) -> Result<f64> {
    let l = tape.value(hypers.lengthscales)?;
    if l.nrows() != 1 || l.ncols() != d {
        return Err(GpError::DimensionMismatch {
            what: "number of lengthscales (a 1 x d row) for the input dimension",
            expected: d,
            got: if l.nrows() == 1 {
                l.ncols()
            } else {
                l.nrows() * l.ncols()
            },
        });
    }
    for k in 0..d {
        let v = l[(0, k)];
        if !(v > 0.0 && v.is_finite()) {
            return Err(GpError::InvalidHyperparameter {
                name: format!("lengthscales[{k}]"),
                value: v,
                reason: "must be positive and finite".into(),
            });
        }
    }
    let s = tape.value(hypers.signal_variance)?;
    if s.nrows() != 1 || s.ncols() != 1 {
        return Err(GpError::DimensionMismatch {
            what: "entries of the signal variance (1 x 1)",
            expected: 1,
            got: s.nrows() * s.ncols(),
        });
    }
    let sf2 = s[(0, 0)];
    if !(sf2 >= 0.0 && sf2.is_finite()) {
        return Err(GpError::InvalidHyperparameter {
            name: "signal_variance".into(),
            value: sf2,
            reason: "must be non-negative and finite".into(),
        });
    }
    Ok(sf2)
}

pub(crate) fn cross_covariance<K: Kernel>(
    tape: &mut Tape,
    kernel: K,
    a: Var,
    b: Var,
    hypers: KernelVars,
) -> Result<Var> {
    let (sa, sb) = (tape.shape(a)?, tape.shape(b)?);
    if sa.1 != sb.1 {
        return Err(GpError::DimensionMismatch {
            what: "columns of the second row set of a kernel matrix",
            expected: sa.1,
            got: sb.1,
        });
    }
    let sf2 = read_kernel_vars(tape, sa.1, hypers)?;
    let inputs = [a, b, hypers.lengthscales, hypers.signal_variance];
    with_profile!(kernel, |k| tape.custom(
        CrossCovariance { kernel: k.clone() },
        inputs,
        |f| {
            let mut inv = f.take(sa.1, 1);
            inverse_squares_into(inv.col_as_slice_mut(0), f.input(2));
            let mut out = f.take(sa.0, sb.0);
            cross_into(k, out.as_mut(), f.input(0), f.input(1), inv.col_as_slice(0), sf2);
            f.save(inv);
            Ok::<_, GpError>(out)
        }
    ))
}
