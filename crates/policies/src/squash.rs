//! Bounding the raw controller output `u~` to the action limits `a_max`.
//!
//! - [`Squash::Tanh`]: `u = a_max tanh(u~ / a_max)` (thesis 3-21), the
//!   choice for propagation by the unscented transform. Its slope at the
//!   origin is 1, so a small `u~` passes unchanged.
//! - [`Squash::Sin`]: `u = a_max sin(u~)` (maths.md 6.2, PILCO's `gSin`), the
//!   choice for moment matching, whose Gaussian moments are known in closed
//!   form.
//! - [`Squash::None`]: `u = u~`; the system clips out-of-range actions.
//!
//! The tape version ([`Squash::apply_tape`]) and the scalar version
//! ([`Squash::apply`]) perform the same floating-point operations in the
//! same order, so the fast path equals the tape to the last bit.

use ad_core::{Tape, Var};
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// How the raw output is bounded to `[-a_max, a_max]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Squash {
    /// `u = a_max tanh(u~ / a_max)` (the default; for the unscented transform).
    #[default]
    Tanh,
    /// `u = a_max sin(u~)` (for moment matching, maths.md 6.2).
    Sin,
    /// No squashing: `u = u~`.
    None,
}

impl Squash {
    /// The squashed value of one control with limit `a_max`.
    #[inline]
    pub fn apply(self, u_tilde: f64, a_max: f64) -> f64 {
        match self {
            // Same order as the tape: div, tanh, then mul(t, a).
            Squash::Tanh => (u_tilde / a_max).tanh() * a_max,
            Squash::Sin => u_tilde.sin() * a_max,
            Squash::None => u_tilde,
        }
    }

    /// Squashes an `n x F` matrix `u_tilde` on the tape; `a_max` is a
    /// `1 x F` constant row, broadcast over the rows.
    pub fn apply_tape(self, tape: &mut Tape, u_tilde: Var, a_max: Var) -> Result<Var> {
        Ok(match self {
            Squash::Tanh => {
                let scaled = tape.div(u_tilde, a_max)?;
                let t = tape.tanh(scaled)?;
                tape.mul(t, a_max)?
            }
            Squash::Sin => {
                let s = tape.sin(u_tilde)?;
                tape.mul(s, a_max)?
            }
            Squash::None => u_tilde,
        })
    }
}
