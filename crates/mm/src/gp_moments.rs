//! Moment matching of the SE-GP dynamics model at a Gaussian input
//! (maths.md 6), on the tape.
//!
//! For `x~ ~ N(mu, Sigma)` (`E`-dimensional) and the independent SE-GPs of
//! an [`SeGpModel`](crate::SeGpModel) (outputs `a = 1..D`):
//!
//! ```text
//! mu_a = m0_a + beta_a^T q_a
//! S_ab = beta_a^T Q_ab beta_b - (mu_a - m0_a)(mu_b - m0_b) + delta_ab (sf2_a - tr(Ky_a^-1 Q_aa))
//! V_a  = Sigma^-1 cov(x~, Delta_a) = sum_i beta_ai q_ai (Sigma + Lambda_a)^-1 nu_i
//! ```
//!
//! with `q_a` and `Q_ab` as in [`crate::moments`]. These are the exact
//! mean and covariance of the GP's predictive distribution marginalised
//! over the input: `E[m(x~)]` and `cov[m(x~)] + E[diag v(x~)]` (law of total
//! variance; `v` the latent variance). The noise variance is not added
//! (the latent-function convention of the PILCO peers).

use crate::error::Result;
use crate::model::SeGpTape;
use crate::moments::{Moments, SeParts, se_moments};
use ad_core::{Tape, Var};

/// The moments of the model's prediction at `x~ ~ N(mean, cov)` (`1 x E`,
/// `E x E` on the tape): mean `1 x D`, covariance `D x D`, `V` `E x D`
/// (module docs).
///
/// ```
/// use mm::{SeGpModel, gp_moments};
/// let x = faer::mat![[0.0, 0.1], [0.5, -0.2], [1.0, 0.3]];
/// let y = faer::mat![[0.1], [0.3], [-0.2]];
/// let model = SeGpModel::new(x.as_ref(), y.as_ref(), faer::mat![[1.0, 0.8]].as_ref(), &[1.0], &[0.01])?;
/// let mut tape = ad_core::Tape::new();
/// let gp = model.on_tape(&mut tape);
/// let m = tape.constant(faer::mat![[0.4, 0.0]]);
/// let s = tape.constant(faer::mat![[0.1, 0.0], [0.0, 0.05]]);
/// let out = gp_moments(&mut tape, &gp, m, s)?;
/// assert_eq!(tape.shape(out.v)?, (2, 1));
/// assert!(tape.value(out.cov)?[(0, 0)] > 0.0);
/// # Ok::<(), mm::MmError>(())
/// ```
pub fn gp_moments(tape: &mut Tape, gp: &SeGpTape, mean: Var, cov: Var) -> Result<Moments> {
    let parts = SeParts {
        x: gp.x,
        inv_l2: &gp.inv_l2,
        beta: &gp.beta,
        log_sf2: &gp.log_sf2,
        ky_inv: Some(&gp.ky_inv),
        cov_diag: &gp.signal_variance,
        mean_offset: Some(&gp.prior_mean),
    };
    se_moments(tape, &parts, mean, cov)
}
