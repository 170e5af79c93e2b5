//! A growing joint Gaussian `z ~ N(mean, cov)` on the tape: the state, then
//! derived variables appended one block at a time (angles as `(sin, cos)`,
//! the action), as PILCO's `propagate` builds it.
//!
//! Appending `y = g(z_idx)` with moments `(M_y, S_y, C)`, where
//! `C = S_idx^-1 cov(z_idx, y)` (the PILCO convention of every moment
//! function in this crate), gives
//!
//! ```text
//! cov(z, y) = S[:, idx] C,      mean' = [mean, M_y],
//! cov'      = [[cov, S[:, idx] C], [(S[:, idx] C)^T, S_y]]
//! ```
//!
//! `cov(z_j, y) = cov(z_j, z_idx) S_idx^-1 cov(z_idx, y)` is exact for a
//! jointly Gaussian `z` (`E[z_j | z_idx]` is linear in `z_idx`), so the only
//! approximation is treating `(z, y)` as Gaussian afterwards. With
//! `z = x`, `idx` all of it and `y` the action this is maths.md 6's
//! `S~ = [[S_x, S_x C_xu], [(S_x C_xu)^T, S_u]]`.

use std::ops::Range;

use ad_core::{Mat, Tape, Var};
use ut::Belief;

use crate::error::{MmError, Result};
use crate::moments::Moments;

/// A joint Gaussian on the tape (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Joint {
    /// The mean, `1 x K`.
    pub mean: Var,
    /// The covariance, `K x K`, exactly symmetric.
    pub cov: Var,
    dim: usize,
}

/// How a list of indices is read from a `K`-vector.
enum Pick {
    /// All of it, in order.
    All,
    /// A contiguous range.
    Range(usize, usize),
    /// Anything else: a `K x k` selection matrix.
    Select(Mat<f64>),
}

fn pick(idx: &[usize], k: usize) -> Result<Pick> {
    if idx.is_empty() {
        return Err(MmError::invalid("index list", "it is empty"));
    }
    if let Some(&bad) = idx.iter().find(|&&i| i >= k) {
        return Err(MmError::invalid(
            "index list",
            format!("index {bad} is out of range for dimension {k}"),
        ));
    }
    let contiguous = idx.windows(2).all(|w| w[1] == w[0] + 1);
    Ok(if contiguous && idx[0] == 0 && idx.len() == k {
        Pick::All
    } else if contiguous {
        Pick::Range(idx[0], idx.len())
    } else {
        Pick::Select(Mat::from_fn(k, idx.len(), |r, c| if idx[c] == r { 1.0 } else { 0.0 }))
    })
}

impl Joint {
    /// The joint of a state belief alone.
    pub fn new(tape: &Tape, belief: &Belief) -> Result<Self> {
        let dim = belief.dim(tape)?;
        Ok(Self {
            mean: belief.mean,
            cov: belief.cov,
            dim,
        })
    }

    /// The dimension `K`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The marginal `(mean[idx], cov[idx, idx])`.
    pub fn marginal(&self, tape: &mut Tape, idx: &[usize]) -> Result<(Var, Var)> {
        Ok(match pick(idx, self.dim)? {
            Pick::All => (self.mean, self.cov),
            Pick::Range(r0, k) => (tape.block(self.mean, 0, r0, 1, k)?, tape.block(self.cov, r0, r0, k, k)?),
            Pick::Select(p) => {
                let p = tape.constant(p);
                let m = tape.matmul(self.mean, p)?;
                let sp = tape.matmul(self.cov, p)?;
                let s = tape.matmul_tn(p, sp)?;
                (m, ut::symmetrize(tape, s)?)
            }
        })
    }

    /// `cov[rows, idx] C`: the covariance of `z_rows` with a `y` whose
    /// `C = cov[idx, idx]^-1 cov(z_idx, y)` is given (`k x m`).
    pub fn cross(&self, tape: &mut Tape, rows: Range<usize>, idx: &[usize], c: Var) -> Result<Var> {
        if rows.end > self.dim || rows.is_empty() {
            return Err(MmError::invalid(
                "row range",
                format!("{rows:?} for dimension {}", self.dim),
            ));
        }
        let nr = rows.end - rows.start;
        let s_rows = match pick(idx, self.dim)? {
            Pick::All if nr == self.dim => self.cov,
            Pick::All => tape.block(self.cov, rows.start, 0, nr, self.dim)?,
            Pick::Range(c0, k) => tape.block(self.cov, rows.start, c0, nr, k)?,
            Pick::Select(p) => {
                let p = tape.constant(p);
                let band = if nr == self.dim {
                    self.cov
                } else {
                    tape.block(self.cov, rows.start, 0, nr, self.dim)?
                };
                tape.matmul(band, p)?
            }
        };
        let (ck, _) = tape.shape(c)?;
        if ck != idx.len() {
            return Err(MmError::shape(
                "input-output matrix C",
                format!("{} rows (one per input)", idx.len()),
                tape.shape(c)?,
            ));
        }
        Ok(tape.matmul(s_rows, c)?)
    }

    /// Appends `y` with moments `m` computed from `z_idx` (module docs).
    pub fn append(&self, tape: &mut Tape, idx: &[usize], m: &Moments) -> Result<Self> {
        let (_, ky) = tape.shape(m.mean)?;
        if tape.shape(m.cov)? != (ky, ky) {
            return Err(MmError::shape(
                "appended covariance",
                format!("{ky} x {ky}"),
                tape.shape(m.cov)?,
            ));
        }
        if tape.shape(m.v)? != (idx.len(), ky) {
            return Err(MmError::shape(
                "appended C",
                format!("{} x {ky}", idx.len()),
                tape.shape(m.v)?,
            ));
        }
        let q = self.cross(tape, 0..self.dim, idx, m.v)?;
        let qt = tape.transpose(q)?;
        let mean = tape.hcat(&[self.mean, m.mean])?;
        let top = tape.hcat(&[self.cov, q])?;
        let bottom = tape.hcat(&[qt, m.cov])?;
        let cov = tape.vcat(&[top, bottom])?;
        Ok(Self {
            mean,
            cov,
            dim: self.dim + ky,
        })
    }
}

/// Checks off the tape that a covariance is finite and
/// positive semi-definite to `tolerance` (smallest eigenvalue at least
/// `-tolerance * max(|largest|, 1e-300)`), naming `stage` otherwise.
pub fn check_psd(tape: &Tape, cov: Var, stage: &'static str, tolerance: f64) -> Result<()> {
    let s = tape.value(cov)?;
    if !ad_core::linalg::all_finite(s) {
        return Err(MmError::NonFinite { stage });
    }
    let spec = ut::spectrum::spectrum(s).map_err(|_| MmError::NonFinite { stage })?;
    if spec.min < -tolerance * spec.max.abs().max(1e-300) {
        return Err(MmError::NotPsd {
            stage,
            min_eigenvalue: spec.min,
            max_eigenvalue: spec.max,
        });
    }
    Ok(())
}
