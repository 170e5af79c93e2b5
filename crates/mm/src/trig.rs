//! Angles as `(sin, cos)` pairs (maths.md 6.3, PILCO's `gTrig`), for moment
//! matching.
//!
//! For angles `th ~ N(mu, s)` (`I`-dimensional; in a step this is the
//! marginal of the angle dimensions of the state), with
//! `e_i = exp(-s_ii / 2)` and the `I x I` matrices
//! `L-_ij = exp(-(s_ii + s_jj) / 2 + s_ij)`, `L+_ij = exp(-(s_ii + s_jj) / 2 - s_ij)`:
//!
//! ```text
//! E[sin th_i] = e_i sin mu_i,   E[cos th_i] = e_i cos mu_i
//! cov(sin th_i, sin th_j) = 1/2 (L-_ij cos(mu_i - mu_j) - L+_ij cos(mu_i + mu_j)) - E[sin th_i] E[sin th_j]
//! cov(cos th_i, cos th_j) = 1/2 (L-_ij cos(mu_i - mu_j) + L+_ij cos(mu_i + mu_j)) - E[cos th_i] E[cos th_j]
//! cov(sin th_i, cos th_j) = 1/2 (L+_ij sin(mu_i + mu_j) + L-_ij sin(mu_i - mu_j)) - E[sin th_i] E[cos th_j]
//! C = s^-1 cov(th, [sin, cos]):  C[i, sin_i] = e_i cos mu_i,  C[i, cos_i] = -e_i sin mu_i, 0 elsewhere
//! ```
//!
//! (`i = j` gives maths.md 6.3's `Var[sin th] = (1 - exp(-2 s) cos 2 mu) / 2 -
//! E[sin th]^2` and so on; the cross terms between angles follow from
//! `sin a sin b = (cos(a - b) - cos(a + b)) / 2` and its siblings.) The
//! outputs are interleaved as PILCO orders them: `[sin th_1, cos th_1,
//! sin th_2, cos th_2, ...]`. All moments are exact; the augmented state is
//! then approximated as jointly Gaussian, the covariance with any other
//! state variable `x_j` being `cov(x_j, th) C` ([`crate::Joint::append`]).

use ad_core::{Mat, Tape, Var};

use crate::error::{MmError, Result};
use crate::moments::Moments;

/// The interleaving permutation: column `2i` takes block column `i` (the
/// sines), column `2i + 1` block column `I + i` (the cosines).
fn interleave(k: usize) -> Mat<f64> {
    Mat::from_fn(2 * k, 2 * k, |r, c| {
        let want = if c % 2 == 0 { c / 2 } else { k + c / 2 };
        if r == want { 1.0 } else { 0.0 }
    })
}

/// The moments of `[sin th_1, cos th_1, ...]` for angles
/// `th ~ N(mean, cov)` (`1 x I`, `I x I`): mean `1 x 2I`, covariance
/// `2I x 2I`, and in [`Moments::v`] the `I x 2I` matrix
/// `C = cov^-1 cov(th, trig)` (module docs).
pub fn trig_moments(tape: &mut Tape, mean: Var, cov: Var) -> Result<Moments> {
    let (r, k) = tape.shape(mean)?;
    if r != 1 || k == 0 {
        return Err(MmError::shape("angle mean", "a 1 x I row, I >= 1", (r, k)));
    }
    if tape.shape(cov)? != (k, k) {
        return Err(MmError::shape(
            "angle covariance",
            format!("{k} x {k}"),
            tape.shape(cov)?,
        ));
    }
    let sd_col = tape.diag(cov)?;
    let sd_row = tape.transpose(sd_col)?;
    let half = tape.scale(sd_row, -0.5)?;
    let e = tape.exp(half)?;
    let sin_m = tape.sin(mean)?;
    let cos_m = tape.cos(mean)?;
    let es = tape.mul(e, sin_m)?; // E[sin], 1 x I
    let ec = tape.mul(e, cos_m)?; // E[cos], 1 x I

    let sum_sd = tape.add(sd_col, sd_row)?;
    let base = tape.scale(sum_sd, -0.5)?;
    let lm_arg = tape.add(base, cov)?;
    let lp_arg = tape.sub(base, cov)?;
    let lm = tape.exp(lm_arg)?;
    let lp = tape.exp(lp_arg)?;
    let m_col = tape.transpose(mean)?;
    let diff = tape.sub(m_col, mean)?;
    let sum = tape.add(m_col, mean)?;
    let (cd, cs) = (tape.cos(diff)?, tape.cos(sum)?);
    let (sd, ss) = (tape.sin(diff)?, tape.sin(sum)?);
    let a = tape.mul(lm, cd)?; // L- cos(mu_i - mu_j)
    let b = tape.mul(lp, cs)?; // L+ cos(mu_i + mu_j)
    let c1 = tape.mul(lp, ss)?; // L+ sin(mu_i + mu_j)
    let c2 = tape.mul(lm, sd)?; // L- sin(mu_i - mu_j)

    let ss_raw = tape.sub(a, b)?;
    let ss_half = tape.scale(ss_raw, 0.5)?;
    let es_es = tape.matmul_tn(es, es)?;
    let cov_ss = tape.sub(ss_half, es_es)?;
    let cc_raw = tape.add(a, b)?;
    let cc_half = tape.scale(cc_raw, 0.5)?;
    let ec_ec = tape.matmul_tn(ec, ec)?;
    let cov_cc = tape.sub(cc_half, ec_ec)?;
    let sc_raw = tape.add(c1, c2)?;
    let sc_half = tape.scale(sc_raw, 0.5)?;
    let es_ec = tape.matmul_tn(es, ec)?;
    let cov_sc = tape.sub(sc_half, es_ec)?;
    let cov_cs = tape.transpose(cov_sc)?;
    let top = tape.hcat(&[cov_ss, cov_sc])?;
    let bottom = tape.hcat(&[cov_cs, cov_cc])?;
    let block = tape.vcat(&[top, bottom])?;
    let mean_block = tape.hcat(&[es, ec])?;
    let c_sin = tape.diag_mat(ec)?;
    let neg_es = tape.neg(es)?;
    let c_cos = tape.diag_mat(neg_es)?;
    let c_block = tape.hcat(&[c_sin, c_cos])?;

    let (mean_out, cov_out, c_out) = if k == 1 {
        (mean_block, block, c_block)
    } else {
        let p = tape.constant(interleave(k));
        let m = tape.matmul(mean_block, p)?;
        let bp = tape.matmul(block, p)?;
        let s = tape.matmul_tn(p, bp)?;
        let c = tape.matmul(c_block, p)?;
        (m, s, c)
    };
    let cov_out = ut::symmetrize(tape, cov_out)?;
    Ok(Moments {
        mean: mean_out,
        cov: cov_out,
        v: c_out,
    })
}
