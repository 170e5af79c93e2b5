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
    let ev = cov.self_adjoint_eigenvalues(Side::Lower)?;
    let (min, max) = (ev[0], ev[n - 1]);
    let condition_number = if min > 0.0 { max / min } else { f64::INFINITY };
    Ok(Spectrum {
        min,
        max,
        condition_number,
    })
}
