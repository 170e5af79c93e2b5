//! The moment-matching core shared by the GP model ([`crate::gp_moments`])
//! and the RBF policy ([`crate::rbf_moments`]): a weighted sum of SE
//! kernels at a Gaussian input, maths.md 6, recorded with matrix operations
//! (a fixed handful of nodes per output and per output pair).
//!
//! For `x~ ~ N(mu, Sigma)` (`1 x E`, `E x E`), training inputs `X`
//! (`n x E`, rows `x_i`), `nu_i = x_i - mu`, per output `a` the inverse
//! squared lengthscales `1 / l_a^2`, `log sf2_a` and weights `beta_a`:
//!
//! ```text
//! B_a   = I + Lambda_a^-1/2 Sigma Lambda_a^-1/2,   t_i = B_a^-1 Lambda_a^-1/2 nu_i
//! q_ai  = sf2_a |B_a|^-1/2 exp(-1/2 nu_i^T Lambda_a^-1/2 t_i)
//!       = sf2_a |Sigma Lambda_a^-1 + I|^-1/2 exp(-1/2 nu_i^T (Sigma + Lambda_a)^-1 nu_i)
//! mu_a  = beta_a^T q_a
//! V_a   = sum_i beta_ai q_ai Lambda_a^-1/2 t_i = sum_i beta_ai q_ai (Sigma + Lambda_a)^-1 nu_i
//! ```
//!
//! and per pair `(a, b)`, with `P = Lambda_a^-1 + Lambda_b^-1`,
//! `R' = I + P^1/2 Sigma P^1/2` (`|R'| = |R_ab|`, eigenvalues `>= 1`, so its
//! Cholesky is always well conditioned) and
//! `M = P^-1/2 R'^-1 P^1/2 Sigma P^1/2 P^-1/2 = R_ab^-1 Sigma`:
//!
//! ```text
//! log Q_ij = log sf2_a + log sf2_b - 1/2 log|R'|
//!            + k_ai + k_bj + 1/2 z_ij^T M z_ij,     z_ij = Lambda_a^-1 nu_i + Lambda_b^-1 nu_j
//! S_ab     = beta_a^T Q beta_b - delta_ab tr(Ky_a^-1 Q_aa) + delta_ab c_a - mu_a mu_b
//! ```
//!
//! (`k_ai = -1/2 nu_i^T Lambda_a^-1 nu_i`), where `c_a` is `sf2_a` for the
//! GP and `1e-6` for the policy. Each `S_ab` (its `E x E` algebra and the
//! `n x n` contraction) is one fused node ([`crate::pair`]). `Sigma` may be singular (a deterministic policy
//! makes the joint state-action covariance so): nothing here inverts it.

use std::sync::Arc;

use ad_core::{Mat, Tape, Var};

use crate::error::{MmError, Result};
use crate::pair::{pair_sum, pair_sum_sym};

/// The moments of `f(x~)` for a Gaussian input `x~ ~ N(mu, Sigma)`:
/// mean, covariance and the input-output covariance in PILCO's
/// `Sigma^-1`-premultiplied form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Moments {
    /// `E[f]`, `1 x D`.
    pub mean: Var,
    /// `cov[f]`, `D x D`, exactly symmetric.
    pub cov: Var,
    /// `V = Sigma^-1 cov(x~, f)`, `E x D`: the input-output covariance is
    /// `Sigma V`.
    pub v: Var,
}

/// A weighted sum of SE kernels per output, on the tape.
pub(crate) struct SeParts<'a> {
    /// `X`, `n x E`.
    pub x: Var,
    /// `1 / l_a^2`, `1 x E` each.
    pub inv_l2: &'a [Var],
    /// `beta_a`, `n x 1` each.
    pub beta: &'a [Var],
    /// `log sf2_a`.
    pub log_sf2: &'a [f64],
    /// `Ky_a^-1` for the variance term (`None`: no variance term).
    pub ky_inv: Option<&'a [Arc<Mat<f64>>]>,
    /// `c_a`, added to the diagonal of the covariance.
    pub cov_diag: &'a [f64],
    /// Added to the mean (a constant prior mean), if any.
    pub mean_offset: Option<&'a [f64]>,
}

/// Moment matching of the weighted SE sums of `parts` at `N(mean, cov)`
/// (module docs).
pub(crate) fn se_moments(tape: &mut Tape, parts: &SeParts<'_>, mean: Var, cov: Var) -> Result<Moments> {
    let e = tape.shape(parts.x)?.1;
    let d = parts.beta.len();
    let ms = tape.shape(mean)?;
    if ms != (1, e) {
        return Err(MmError::shape("input mean", format!("1 x {e}"), ms));
    }
    let cs = tape.shape(cov)?;
    if cs != (e, e) {
        return Err(MmError::shape("input covariance", format!("{e} x {e}"), cs));
    }
    if d == 0 || parts.inv_l2.len() != d || parts.log_sf2.len() != d || parts.cov_diag.len() != d {
        return Err(MmError::shape(
            "per-output parts",
            format!("{d} outputs throughout"),
            (parts.inv_l2.len(), parts.log_sf2.len()),
        ));
    }
    let eye = tape.constant(Mat::identity(e, e));
    let nu = tape.sub(parts.x, mean)?;

    // Means and V, and per output the scaled inputs A_a and log-kernels k_a.
    let mut mus = Vec::with_capacity(d);
    let mut vs = Vec::with_capacity(d);
    let mut scaled = Vec::with_capacity(d);
    let mut logk = Vec::with_capacity(d);
    for a in 0..d {
        let il = tape.sqrt(parts.inv_l2[a])?;
        let i_n = tape.mul(nu, il)?;
        let outer = tape.matmul_tn(il, il)?;
        let bs = tape.mul(cov, outer)?;
        let bm = tape.add(bs, eye)?;
        let lb = tape.cholesky(bm)?;
        let i_nt = tape.transpose(i_n)?;
        let t_t = tape.chol_solve(lb, i_nt)?;
        let prod = tape.mul(i_nt, t_t)?;
        let quad = tape.sum_rows(prod)?;
        let ld = tape.logdet_chol(lb)?;
        let half_ld = tape.scale(ld, -0.5)?;
        let lc = tape.shift(half_ld, parts.log_sf2[a])?;
        let half_quad = tape.scale(quad, -0.5)?;
        let lq = tape.add(half_quad, lc)?;
        let q = tape.exp(lq)?;
        let beta_row = tape.transpose(parts.beta[a])?;
        let lbv = tape.mul(q, beta_row)?;
        mus.push(tape.sum(lbv)?);
        let tv = tape.matmul_nt(t_t, lbv)?;
        let il_col = tape.transpose(il)?;
        vs.push(tape.mul(tv, il_col)?);
        scaled.push(tape.mul(i_n, il)?);
        let sq = tape.square(i_n)?;
        let ssq = tape.sum_cols(sq)?;
        logk.push(tape.scale(ssq, -0.5)?);
    }
    let mean_raw = if d == 1 { mus[0] } else { tape.hcat(&mus)? };
    let v = if d == 1 { vs[0] } else { tape.hcat(&vs)? };

    // Covariance, one fused node per pair a <= b.
    let mut entries = vec![None; d * d];
    for a in 0..d {
        for b in a..d {
            let lsf = parts.log_sf2[a] + parts.log_sf2[b];
            let sab = if a == b {
                let kinv = parts.ky_inv.map(|k| k[a].clone());
                pair_sum_sym(tape, scaled[a], logk[a], cov, parts.inv_l2[a], parts.beta[a], lsf, kinv)?
            } else {
                pair_sum(
                    tape,
                    scaled[a],
                    scaled[b],
                    logk[a],
                    logk[b],
                    cov,
                    parts.inv_l2[a],
                    parts.inv_l2[b],
                    parts.beta[a],
                    parts.beta[b],
                    lsf,
                )?
            };
            entries[a * d + b] = Some(sab);
            entries[b * d + a] = Some(sab);
        }
    }
    let entries: Vec<Var> = entries.into_iter().map(|x| x.expect("every pair is filled")).collect();
    let sraw = if d == 1 {
        entries[0]
    } else {
        let rows: Vec<Var> = entries
            .chunks(d)
            .map(|row| tape.hcat(row))
            .collect::<ad_core::Result<_>>()?;
        tape.vcat(&rows)?
    };
    let mm = tape.matmul_tn(mean_raw, mean_raw)?;
    let centred = tape.sub(sraw, mm)?;
    let diag = tape.constant(Mat::from_fn(d, d, |i, j| if i == j { parts.cov_diag[i] } else { 0.0 }));
    let cov_out = tape.add(centred, diag)?;
    let mean_out = match parts.mean_offset {
        Some(off) if off.iter().any(|&m| m != 0.0) => {
            let row = tape.constant(Mat::from_fn(1, d, |_, j| off[j]));
            tape.add(mean_raw, row)?
        }
        _ => mean_raw,
    };
    Ok(Moments {
        mean: mean_out,
        cov: cov_out,
        v,
    })
}
