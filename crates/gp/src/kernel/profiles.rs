//! The correlation profiles of the kernels: `r(t)` and `dr/dt` as functions
//! of the scaled squared distance `t = sum_k (p_k - q_k)^2 / l_k^2`.
//!
//! | kernel | `r(t)` | `dr/dt` |
//! | --- | --- | --- |
//! | SE | `exp(-t/2)` | `-r/2` |
//! | Matérn 3/2, `s = sqrt(3 t)` | `(1 + s) exp(-s)` | `-(3/2) exp(-s)` |
//! | Matérn 5/2, `s = sqrt(5 t)` | `(1 + s + s^2/3) exp(-s)` | `-(5/6) (1 + s) exp(-s)` |
//!
//! The Matérn slopes with respect to `t` are finite at `t = 0` (their slopes
//! with respect to the distance `sqrt(t)` vanish there), which is why the
//! kernels are differentiated through `t` and never through a square root.
//!
//! The exponential is the workspace's vectorisable one, [`ad_core::vexp::exp`]
//! (its accuracy and range are documented there).

use ad_core::vexp::exp;

/// SE: `exp(-t/2)`.
#[inline]
pub(crate) fn se(t: f64) -> f64 {
    exp(-0.5 * t)
}

/// SE slope given the value.
#[inline]
pub(crate) fn se_slope(_t: f64, r: f64) -> f64 {
    -0.5 * r
}

/// Matérn 3/2.
#[inline]
pub(crate) fn matern32(t: f64) -> f64 {
    let s = (3.0 * t).sqrt();
    (1.0 + s) * exp(-s)
}

/// Matérn 3/2 slope given the value: `exp(-s) = r / (1 + s)`.
#[inline]
pub(crate) fn matern32_slope(t: f64, r: f64) -> f64 {
    let s = (3.0 * t).sqrt();
    -1.5 * r / (1.0 + s)
}

/// Matérn 5/2.
#[inline]
pub(crate) fn matern52(t: f64) -> f64 {
    let s = (5.0 * t).sqrt();
    (1.0 + s + s * s / 3.0) * exp(-s)
}

/// Matérn 5/2 slope given the value: `exp(-s) = r / (1 + s + s^2/3)`.
#[inline]
pub(crate) fn matern52_slope(t: f64, r: f64) -> f64 {
    let s = (5.0 * t).sqrt();
    -(5.0 / 6.0) * (1.0 + s) * r / (1.0 + s + s * s / 3.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(f: fn(f64) -> f64, slope: fn(f64, f64) -> f64) {
        for &t in &[1e-3, 0.1, 0.7, 2.0, 9.0] {
            let h = 1e-6 * t;
            let fd = (f(t + h) - f(t - h)) / (2.0 * h);
            let an = slope(t, f(t));
            assert!((fd - an).abs() <= 1e-7 * an.abs().max(1e-3), "t = {t}: {fd} vs {an}");
        }
        assert_eq!(f(0.0), 1.0);
        assert!(slope(0.0, 1.0).is_finite());
    }

    #[test]
    fn slopes_match_finite_differences() {
        check(se, se_slope);
        check(matern32, matern32_slope);
        check(matern52, matern52_slope);
    }
}
