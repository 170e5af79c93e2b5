//! Sine squashing of a Gaussian (maths.md 6.2, PILCO's `gSin`), and chaining it
//! after a policy's moments.
//!
//! For `u~ ~ N(m, s)` (`F`-dimensional) and `u = a_max sin(u~)`:
//!
//! ```text
//! M_i   = a_i exp(-s_ii / 2) sin(m_i)
//! lq_ij = -(s_ii + s_jj) / 2,    q_ij = exp(lq_ij)
//! S_ij  = a_i a_j / 2 [ (exp(lq_ij + s_ij) - q_ij) cos(m_i - m_j)
//!                     - (exp(lq_ij - s_ij) - q_ij) cos(m_i + m_j) ]
//! C     = s^-1 cov(u~, u) = diag(a_i exp(-s_ii / 2) cos(m_i))
//! ```
//!
//! all exact. Chained with a policy whose `V_policy = S_x^-1 cov(x, u~)`:
//! `V_total = V_policy C` is `S_x^-1 cov(x, u)` (the cross-covariance of a
//! jointly Gaussian `(x, u~)` passes through the squashing as
//! `cov(x, u) = cov(x, u~) s^-1 cov(u~, u)`).

use ad_core::{Mat, Tape, Var};

use crate::error::{MmError, Result};
use crate::moments::Moments;

/// The moments of `a_max sin(u~)` for `u~ ~ N(mean, cov)` (`1 x F`,
/// `F x F`): mean `1 x F`, covariance `F x F`, and in
/// [`Moments::v`] the `F x F` matrix `C = cov^-1 cov(u~, u)` (module docs).
/// `a_max` holds one positive limit per control.
pub fn sin_squash(tape: &mut Tape, mean: Var, cov: Var, a_max: &[f64]) -> Result<Moments> {
    let f = a_max.len();
    if tape.shape(mean)? != (1, f) {
        return Err(MmError::shape(
            "squashing input mean",
            format!("1 x {f}"),
            tape.shape(mean)?,
        ));
    }
    if tape.shape(cov)? != (f, f) {
        return Err(MmError::shape(
            "squashing input covariance",
            format!("{f} x {f}"),
            tape.shape(cov)?,
        ));
    }
    if let Some(a) = a_max.iter().find(|a| !(a.is_finite() && **a > 0.0)) {
        return Err(MmError::invalid(
            "action limit",
            format!("{a}; limits must be finite and positive"),
        ));
    }
    let a_row = tape.constant(Mat::from_fn(1, f, |_, j| a_max[j]));
    let aa_half = tape.constant(Mat::from_fn(f, f, |i, j| 0.5 * a_max[i] * a_max[j]));
    let sd_col = tape.diag(cov)?; // F x 1
    let sd_row = tape.transpose(sd_col)?; // 1 x F
    let half = tape.scale(sd_row, -0.5)?;
    let e = tape.exp(half)?; // exp(-s_ii / 2)
    let sin_m = tape.sin(mean)?;
    let cos_m = tape.cos(mean)?;
    let es = tape.mul(e, sin_m)?;
    let m_out = tape.mul(es, a_row)?;

    let sum_sd = tape.add(sd_col, sd_row)?; // s_ii + s_jj
    let lq = tape.scale(sum_sd, -0.5)?;
    let q = tape.exp(lq)?;
    let lq_plus = tape.add(lq, cov)?;
    let lq_minus = tape.sub(lq, cov)?;
    let ep = tape.exp(lq_plus)?;
    let em = tape.exp(lq_minus)?;
    let ep_q = tape.sub(ep, q)?;
    let em_q = tape.sub(em, q)?;
    let m_col = tape.transpose(mean)?;
    let diff = tape.sub(m_col, mean)?; // m_i - m_j
    let sum = tape.add(m_col, mean)?; // m_i + m_j
    let cos_diff = tape.cos(diff)?;
    let cos_sum = tape.cos(sum)?;
    let t1 = tape.mul(ep_q, cos_diff)?;
    let t2 = tape.mul(em_q, cos_sum)?;
    let inner = tape.sub(t1, t2)?;
    let s_out = tape.mul(inner, aa_half)?;
    let s_out = ut::symmetrize(tape, s_out)?;

    let ec = tape.mul(e, cos_m)?;
    let aec = tape.mul(ec, a_row)?;
    let c = tape.diag_mat(aec)?;
    Ok(Moments {
        mean: m_out,
        cov: s_out,
        v: c,
    })
}

/// `V_total = V_policy C` (`D x F`): the state-action cross-covariance
/// (`S_x^-1`-premultiplied) after squashing, from the policy's `V` and the
/// squashing's `C` (module docs).
pub fn chain_v(tape: &mut Tape, v_policy: Var, c: Var) -> Result<Var> {
    Ok(tape.matmul(v_policy, c)?)
}
