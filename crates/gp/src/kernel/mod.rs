//! Stationary ARD kernels: SE, Matérn 3/2 and Matérn 5/2 (maths.md section 2).
//!
//! Every kernel here has the form
//!
//! `k(p, q) = sf2 * r(t)`, `t = sum_k (p_k - q_k)^2 / l_k^2`
//!
//! with ARD lengthscales `l` (one per input dimension), signal variance
//! `sf2` and a unit-variance correlation profile `r` ([`Kernel::correlation`]).
//! A [`Kernel`] is evaluated in two ways:
//!
//! - on the `ad-core` tape, [`Kernel::matrix`]: one fused node for
//!   `k(A, B)` whose gradient reaches both row sets and the hyperparameters
//!   (the deep kernel puts a network in front of `A` and `B`; propagation
//!   differentiates predictions with respect to test inputs);
//! - off the tape, [`Kernel::matrix_into`], for predictions and posteriors.
//!
//! The backward pass of the tape node, with cotangent `G` (`n x m`) and
//! `T_ij = G_ij sf2 r'(t_ij)`:
//!
//! - `dA_ik = 2 / l_k^2 sum_j T_ij (A_ik - B_jk)`, `dB_jk = -2 / l_k^2 sum_i T_ij (A_ik - B_jk)`
//! - `dl_k = -2 / l_k^3 sum_ij T_ij (A_ik - B_jk)^2`
//! - `dsf2 = sum_ij G_ij r(t_ij)`

pub(crate) mod dense;
pub(crate) mod op;
mod profiles;

use ad_core::{Tape, Var};
use faer::{MatMut, MatRef};
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// The hyperparameters of a kernel as nodes of a tape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KernelVars {
    /// ARD lengthscales `l`, a `1 x d` row (natural, positive values).
    pub lengthscales: Var,
    /// Signal variance `sf2`, `1 x 1`.
    pub signal_variance: Var,
}

/// A stationary ARD kernel `k(p, q) = sf2 r(sum_k (p_k - q_k)^2 / l_k^2)`.
///
/// Implementors give the profile `r` and its slope; evaluation on and off
/// the tape comes with the trait. The kernels of this crate are the variants
/// of [`KernelKind`]; the trait is what [`crate::MarginalLikelihood`] and
/// [`crate::Posterior`] are generic over.
pub trait Kernel: Clone + Send + Sync + std::fmt::Debug + 'static {
    /// A short name for messages (`"se"`, `"matern32"`, `"matern52"`).
    fn name(&self) -> &'static str;

    /// The unit-variance correlation `r(t)` at scaled squared distance
    /// `t >= 0`; `r(0) = 1`.
    fn correlation(&self, t: f64) -> f64;

    /// `dr/dt` at `t`, given `r = correlation(t)` (so implementations can
    /// avoid a second exponential). Must be finite at `t = 0`.
    fn correlation_slope(&self, t: f64, r: f64) -> f64;

    /// The built-in kind this kernel is, if it is one (lets the fused
    /// loops pick a specialised copy); `None` for kernels defined elsewhere.
    fn kind(&self) -> Option<KernelKind> {
        None
    }

    /// The covariance matrix `k(A, B)` (`n x m`) between the rows of `a`
    /// (`n x d`) and `b` (`m x d`) as one node of `tape`. Gradients flow to
    /// `a`, `b` and both hyperparameters, whichever of them are parameters;
    /// `a` and `b` may be the same variable.
    fn matrix(&self, tape: &mut Tape, a: Var, b: Var, hypers: KernelVars) -> Result<Var> {
        op::cross_covariance(tape, self.clone(), a, b, hypers)
    }

    /// `k(A, B)` written into `out` (`n x m`), off the tape.
    ///
    /// # Panics
    ///
    /// If the shapes of `out`, `a`, `b` and `lengthscales` do not fit; the
    /// checked entry points ([`crate::Posterior`], the models) validate
    /// shapes first.
    fn matrix_into(
        &self,
        out: MatMut<'_, f64>,
        a: MatRef<'_, f64>,
        b: MatRef<'_, f64>,
        lengthscales: &[f64],
        signal_variance: f64,
    ) {
        let inv = dense::inverse_squares(lengthscales);
        dense::cross_into(self, out, a, b, &inv, signal_variance);
    }
}

/// The kernels of this crate, as a config chooses them.
///
/// In files: `"se"` (squared exponential with ARD lengthscales, the kernel of
/// maths.md section 2 and of moment matching), `"matern32"`, `"matern52"` (ARD
/// Matérn kernels, alternatives for UT propagation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum KernelKind {
    /// `sf2 exp(-t / 2)`.
    #[default]
    #[serde(rename = "se")]
    SquaredExponential,
    /// `sf2 (1 + sqrt(3 t)) exp(-sqrt(3 t))`.
    #[serde(rename = "matern32")]
    Matern32,
    /// `sf2 (1 + sqrt(5 t) + 5 t / 3) exp(-sqrt(5 t))`.
    #[serde(rename = "matern52")]
    Matern52,
}

impl Kernel for KernelKind {
    fn kind(&self) -> Option<KernelKind> {
        Some(*self)
    }

    fn name(&self) -> &'static str {
        match self {
            KernelKind::SquaredExponential => "se",
            KernelKind::Matern32 => "matern32",
            KernelKind::Matern52 => "matern52",
        }
    }

    #[inline]
    fn correlation(&self, t: f64) -> f64 {
        match self {
            KernelKind::SquaredExponential => profiles::se(t),
            KernelKind::Matern32 => profiles::matern32(t),
            KernelKind::Matern52 => profiles::matern52(t),
        }
    }

    #[inline]
    fn correlation_slope(&self, t: f64, r: f64) -> f64 {
        match self {
            KernelKind::SquaredExponential => profiles::se_slope(t, r),
            KernelKind::Matern32 => profiles::matern32_slope(t, r),
            KernelKind::Matern52 => profiles::matern52_slope(t, r),
        }
    }
}

impl std::fmt::Display for KernelKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The built-in profiles as zero-sized kernels, so that the hot loops of the
/// fused marginal likelihood are compiled once per profile (no branch on the
/// kernel kind per matrix entry).
pub(crate) mod fixed {
    use super::{Kernel, profiles};

    macro_rules! profile_kernel {
        ($name:ident, $label:literal, $r:path, $slope:path) => {
            #[derive(Debug, Clone)]
            pub(crate) struct $name;
            impl Kernel for $name {
                fn name(&self) -> &'static str {
                    $label
                }
                #[inline(always)]
                fn correlation(&self, t: f64) -> f64 {
                    $r(t)
                }
                #[inline(always)]
                fn correlation_slope(&self, t: f64, r: f64) -> f64 {
                    $slope(t, r)
                }
            }
        };
    }

    profile_kernel!(Se, "se", profiles::se, profiles::se_slope);
    profile_kernel!(M32, "matern32", profiles::matern32, profiles::matern32_slope);
    profile_kernel!(M52, "matern52", profiles::matern52, profiles::matern52_slope);
}

/// Runs `$body` with `$k` bound to a zero-sized kernel of the same profile
/// when `$kernel` is a [`KernelKind`], or to `$kernel` itself otherwise.
macro_rules! with_profile {
    ($kernel:expr, |$k:ident| $body:expr) => {{
        match $crate::kernel::Kernel::kind(&$kernel) {
            Some($crate::kernel::KernelKind::SquaredExponential) => {
                let $k = &$crate::kernel::fixed::Se;
                $body
            }
            Some($crate::kernel::KernelKind::Matern32) => {
                let $k = &$crate::kernel::fixed::M32;
                $body
            }
            Some($crate::kernel::KernelKind::Matern52) => {
                let $k = &$crate::kernel::fixed::M52;
                $body
            }
            None => {
                let $k = &$kernel;
                $body
            }
        }
    }};
}
pub(crate) use with_profile;
