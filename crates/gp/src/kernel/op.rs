//! `k(A, B)` as one custom node of the tape (gradient formulas in the
//! module docs of [`crate::kernel`]).

use ad_core::{AdError, CustomOp, Tape, Var};
use faer::{Mat, MatMut, MatRef};

use super::dense::{columns, cross_into, inverse_squares, row_into, scaled_sqdist_col};
use super::{Kernel, KernelVars};
use crate::error::{GpError, Result};

/// The backward half of the kernel node.
struct CrossCovariance<K> {
    kernel: K,
}

impl<K: Kernel> CustomOp for CrossCovariance<K> {
    fn name(&self) -> &'static str {
        "gp kernel matrix"
    }

    fn backward(
        &self,
        inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let [a, b, l, s] = inputs else {
            return Err(AdError::LengthMismatch {
                what: "gp kernel matrix inputs",
                expected: 4,
                got: inputs.len(),
            });
        };
        let (n, m, d) = (a.nrows(), b.nrows(), a.ncols());
        let sf2 = s[(0, 0)];
        let ls: Vec<f64> = (0..d).map(|k| l[(0, k)]).collect();
        let inv = inverse_squares(&ls);
        let a_cols = columns(*a);
        let (want_a, want_b) = (grads[0].is_some(), grads[1].is_some());
        let want_l = grads[2].is_some();
        let mut d_sf2 = 0.0;
        let mut d_inv = vec![0.0; d];
        let mut ga = want_a.then(|| Mat::<f64>::zeros(n, d));
        let mut brow = vec![0.0; d];
        let mut t = vec![0.0; n];
        let mut tt = vec![0.0; n];
        let mut gb_row = vec![0.0; d];
        for j in 0..m {
            row_into(&mut brow, *b, j);
            scaled_sqdist_col(&mut t, &a_cols, &brow, &inv);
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
                let (bk, ak) = (brow[k], a_cols[k]);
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
            if let Some(gb) = grads[1].as_mut() {
                for k in 0..d {
                    gb[(j, k)] += gb_row[k];
                }
            }
        }
        if let (Some(dst), Some(src)) = (grads[0].as_mut(), ga.as_ref()) {
            for k in 0..d {
                for i in 0..n {
                    dst[(i, k)] += src[(i, k)];
                }
            }
        }
        if let Some(gl) = grads[2].as_mut() {
            // d t / d l_k = -2 (diff)^2 / l_k^3.
            for k in 0..d {
                gl[(0, k)] += -2.0 * d_inv[k] / (ls[k] * ls[k] * ls[k]);
            }
        }
        if let Some(gs) = grads[3].as_mut() {
            gs[(0, 0)] += d_sf2;
        }
        Ok(())
    }
}

/// Reads and checks the kernel hyperparameters on a tape: lengthscales a
/// `1 x d` row of positive finite values, signal variance a non-negative
/// finite `1 x 1`.
pub(crate) fn read_kernel_vars(tape: &Tape, d: usize, hypers: KernelVars) -> Result<(Vec<f64>, f64)> {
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
    let ls: Vec<f64> = (0..d).map(|k| l[(0, k)]).collect();
    for (k, &v) in ls.iter().enumerate() {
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
    Ok((ls, sf2))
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
    let (ls, sf2) = read_kernel_vars(tape, sa.1, hypers)?;
    let inv = inverse_squares(&ls);
    let mut out = Mat::zeros(sa.0, sb.0);
    cross_into(&kernel, out.as_mut(), tape.value(a)?, tape.value(b)?, &inv, sf2);
    Ok(tape.custom(
        &[a, b, hypers.lengthscales, hypers.signal_variance],
        out,
        Box::new(CrossCovariance { kernel }),
    )?)
}
