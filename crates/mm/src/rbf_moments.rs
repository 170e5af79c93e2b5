//! Moment matching of the RBF policy (maths.md 6.1), before squashing.
//!
//! The RBF policy of crate `policies` is the mean of a deterministic GP
//! with unit signal variance through the centres `c_j` (`N_b x D`):
//! `u~_a(x) = sum_j beta_ja exp(-1/2 (x - c_j)^T Lambda_a^-1 (x - c_j))`,
//! `beta_a = (K_a + sn2 I)^-1 y_a` for pseudo-targets `y_a` (GPflow's
//! `sn2 = 1.0000000000000011e-4`, [`policies::GPFLOW_TARGET_NOISE`]) or the
//! weights themselves. At `x ~ N(m, S)` its moments are those of
//! [`crate::moments`] with `sf2 = 1` and the variance term removed:
//!
//! ```text
//! M_a  = beta_a^T q_a
//! S_ab = beta_a^T Q_ab beta_b - M_a M_b + 1e-6 delta_ab
//! V_a  = S^-1 cov(x, u~_a) = sum_j beta_ja q_ja (S + Lambda_a)^-1 (c_j - m)
//! ```
//!
//! The `1e-6` on the diagonal is the peers' regulariser ([`POLICY_COV_JITTER`]).
//! Centres, lengthscales and weights are tape variables
//! ([`policies::RbfPolicy::tape_parts`]), so gradients reach every policy
//! parameter.

use ad_core::{Tape, Var};
use policies::RbfTapeParts;

use crate::error::Result;
use crate::moments::{Moments, SeParts, se_moments};

/// The regulariser added to the diagonal of the RBF policy's predicted
/// covariance, as in both PILCO peers: `1e-6`.
pub const POLICY_COV_JITTER: f64 = 1e-6;

/// The unsquashed moments of the RBF policy at `x ~ N(mean, cov)`
/// (`1 x D`, `D x D`): mean `1 x F`, covariance `F x F`, `V` `D x F`
/// (module docs).
pub fn rbf_moments(tape: &mut Tape, parts: &RbfTapeParts, mean: Var, cov: Var) -> Result<Moments> {
    let f = parts.beta.len();
    let log_sf2 = vec![0.0; f];
    let jitter = vec![POLICY_COV_JITTER; f];
    let se = SeParts {
        x: parts.centres,
        inv_l2: &parts.inv_lengthscales_sq,
        beta: &parts.beta,
        log_sf2: &log_sf2,
        ky_inv: None,
        cov_diag: &jitter,
        mean_offset: None,
    };
    se_moments(tape, &se, mean, cov)
}
