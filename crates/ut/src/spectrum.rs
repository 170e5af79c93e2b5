//! Off-tape checks of a predicted covariance: finiteness, positive
//! semi-definiteness and the condition number (thesis section 4-3), from the
//! eigenvalues of the symmetric matrix (faer's self-adjoint eigensolver).

use faer::{MatRef, Side};

use crate::error::{Result, UtError};

/// The smallest and largest eigenvalue and the condition number of a
/// symmetric covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spectrum {
    /// Smallest eigenvalue.
    pub min: f64,
    /// Largest eigenvalue.
    pub max: f64,
    /// `max / min` (2-norm condition number); infinite when `min <= 0`.
    pub condition_number: f64,
}

/// Checks the belief at `step` (`x_step`): every entry finite and the
/// covariance positive semi-definite, i.e. its smallest eigenvalue is at
/// least `-tolerance * max(|largest|, 1e-300)`. Returns the spectrum.
pub fn check_belief(step: usize, mean: MatRef<'_, f64>, cov: MatRef<'_, f64>, tolerance: f64) -> Result<Spectrum> {
    if !ad_core::linalg::all_finite(mean) {
        return Err(UtError::NonFinite { step, what: "mean" });
    }
    if !ad_core::linalg::all_finite(cov) {
        return Err(UtError::NonFinite {
            step,
            what: "covariance",
        });
    }
    let s = spectrum(cov).map_err(|_| UtError::NonFinite {
        step,
        what: "covariance (eigensolver did not converge)",
    })?;
    if s.min < -tolerance * s.max.abs().max(1e-300) {
        return Err(UtError::NotPsd {
            step,
            min_eigenvalue: s.min,
            max_eigenvalue: s.max,
        });
    }
    Ok(s)
}

/// The spectrum of a symmetric matrix (its lower triangle is read).
pub fn spectrum(cov: MatRef<'_, f64>) -> std::result::Result<Spectrum, faer::linalg::evd::EvdError> {
    let n = cov.nrows();
    if n == 0 {
        return Ok(Spectrum {
            min: 0.0,
            max: 0.0,
            condition_number: f64::NAN,
        });
    }
    let (min, max) = match n {
        1 => (cov[(0, 0)], cov[(0, 0)]),
        // Closed form for 2 x 2 (mean of the diagonal plus or minus the
        // hypotenuse), without the eigensolver's workspace.
        2 => {
            let (a, b, c) = (cov[(0, 0)], cov[(1, 0)], cov[(1, 1)]);
            let mid = 0.5 * (a + c);
            let r = (0.5 * (a - c)).hypot(b);
            (mid - r, mid + r)
        }
        _ => {
            let ev = cov.self_adjoint_eigenvalues(Side::Lower)?;
            (ev[0], ev[n - 1])
        }
    };
    let condition_number = if min > 0.0 { max / min } else { f64::INFINITY };
    Ok(Spectrum {
        min,
        max,
        condition_number,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_2x2_matches_the_eigensolver() {
        for (a, b, c) in [(1.0, 0.3, 2.0), (1e-3, 0.0, 1e-3), (4.0, -1.9, 1.0), (1e-8, 1e-9, 5.0)] {
            let s = faer::mat![[a, b], [b, c]];
            let got = spectrum(s.as_ref()).unwrap();
            let ev = s.self_adjoint_eigenvalues(Side::Lower).unwrap();
            let scale = ev[1].abs();
            assert!(
                (got.min - ev[0]).abs() <= 1e-15 * scale,
                "{a} {b} {c}: {} vs {}",
                got.min,
                ev[0]
            );
            assert!(
                (got.max - ev[1]).abs() <= 1e-15 * scale,
                "{a} {b} {c}: {} vs {}",
                got.max,
                ev[1]
            );
        }
    }
}
