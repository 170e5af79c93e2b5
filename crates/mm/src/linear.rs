//! Moments of the linear policy `u~ = W x + b` (before squashing).
//!
//! For `x ~ N(m, S)` (rows: `u~ = x W^T + b`):
//!
//! ```text
//! M = m W^T + b,    S_u = W S W^T,    V = S^-1 cov(x, u~) = W^T
//! ```
//!
//! exact for any `S` (`V` is the regression coefficient, defined even for
//! a singular `S`).

use ad_core::{Tape, Var};

use crate::error::{MmError, Result};
use crate::moments::Moments;

/// The moments of `u~ = x W^T + b` at `x ~ N(mean, cov)`: `weight` is
/// `F x D`, `bias` `1 x F` (module docs).
pub fn linear_moments(tape: &mut Tape, weight: Var, bias: Var, mean: Var, cov: Var) -> Result<Moments> {
    let (f, d) = tape.shape(weight)?;
    if tape.shape(bias)? != (1, f) {
        return Err(MmError::shape(
            "linear policy bias",
            format!("1 x {f}"),
            tape.shape(bias)?,
        ));
    }
    if tape.shape(mean)? != (1, d) {
        return Err(MmError::shape(
            "policy input mean",
            format!("1 x {d}"),
            tape.shape(mean)?,
        ));
    }
    if tape.shape(cov)? != (d, d) {
        return Err(MmError::shape(
            "policy input covariance",
            format!("{d} x {d}"),
            tape.shape(cov)?,
        ));
    }
    let mw = tape.matmul_nt(mean, weight)?;
    let m = tape.add(mw, bias)?;
    let ws = tape.matmul(weight, cov)?;
    let s = tape.matmul_nt(ws, weight)?;
    let s = ut::symmetrize(tape, s)?;
    let v = tape.transpose(weight)?;
    Ok(Moments { mean: m, cov: s, v })
}
