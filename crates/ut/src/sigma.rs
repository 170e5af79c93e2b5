//! Scaled sigma points and their weights (maths.md section 4, Wan & van der
//! Merwe).
//!
//! For `z ~ N(mu, P)` in `R^N`:
//!
//! ```text
//! lambda = alpha^2 (N + kappa) - N
//! chi_0 = mu,  chi_i = mu + c_i,  chi_{i+N} = mu - c_i,   c_i = column i of chol((N + lambda) P)
//! Wm_0 = lambda / (N + lambda),  Wc_0 = Wm_0 + (1 - alpha^2 + beta)
//! Wm_i = Wc_i = 1 / (2 (N + lambda)),  i = 1..2N
//! ```
//!
//! The sigma points are the rows of one `(2N + 1) x N` matrix on the tape:
//! drawing them adds two nodes (the Cholesky factor, with the tape's jitter
//! policy, and the fused point matrix) whatever `N` is, and two more (the
//! constant `R` and `L R`) when a caller turns them by a rotation.

use std::sync::Arc;

use ad_core::{Mat, Tape, Var};
use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::belief::gaussian_dim;
use crate::error::{Result, UtError};
use crate::ops;
use crate::symmetric::symmetric_nodes;

/// The three parameters of the scaled unscented transform.
///
/// Defaults `alpha = 1`, `beta = 0`, `kappa = 0`: `lambda = 0`, so the
/// central point has weight 0 and all weights are non-negative, which keeps
/// every predicted covariance positive semi-definite. The thesis's
/// suggestions (`beta = 2` for Gaussians, `kappa = 3 - N`) are available by
/// setting the fields; a negative `Wc_0` can then make a covariance
/// indefinite, which a rollout reports as an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UtParams {
    /// Spread of the points around the mean (`alpha > 0`).
    pub alpha: f64,
    /// Prior knowledge of the distribution; enters only `Wc_0`.
    pub beta: f64,
    /// Secondary scaling; `N + kappa` must be positive.
    pub kappa: f64,
}

impl Default for UtParams {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 0.0,
            kappa: 0.0,
        }
    }
}

impl UtParams {
    /// Parameters from their three values.
    pub const fn new(alpha: f64, beta: f64, kappa: f64) -> Self {
        Self { alpha, beta, kappa }
    }

    /// `lambda = alpha^2 (N + kappa) - N`.
    pub fn lambda(&self, dim: usize) -> f64 {
        self.alpha * self.alpha * (dim as f64 + self.kappa) - dim as f64
    }

    /// Checks that the values are finite and `alpha != 0` (what can be
    /// checked without the dimension); `stage` names them in the error.
    pub fn validate(&self, stage: &'static str) -> Result<()> {
        if !(self.alpha.is_finite() && self.beta.is_finite() && self.kappa.is_finite()) || self.alpha == 0.0 {
            return Err(UtError::InvalidConfig {
                name: "ut parameters",
                reason: format!(
                    "{stage} stage: alpha = {}, beta = {}, kappa = {} must be finite with alpha != 0",
                    self.alpha, self.beta, self.kappa
                ),
            });
        }
        Ok(())
    }

    /// The weights for an `N`-dimensional Gaussian; an error when
    /// `N + lambda <= 0`.
    pub fn weights(&self, dim: usize, stage: &'static str) -> Result<SigmaWeights> {
        self.validate(stage)?;
        let n = dim as f64;
        let lambda = self.lambda(dim);
        let spread = n + lambda;
        if !(spread > 0.0 && spread.is_finite()) || dim == 0 {
            return Err(UtError::InvalidParams {
                stage,
                alpha: self.alpha,
                kappa: self.kappa,
                dim,
                spread,
            });
        }
        let wi = 1.0 / (2.0 * spread);
        let w0 = lambda / spread;
        let c0 = w0 + (1.0 - self.alpha * self.alpha + self.beta);
        // Collected straight into the shared slices: one allocation each.
        let first_then = |w: f64| (0..2 * dim + 1).map(move |i| if i == 0 { w } else { wi });
        Ok(SigmaWeights {
            dim,
            spread,
            mean: first_then(w0).collect(),
            cov: first_then(c0).collect(),
        })
    }
}

/// Sigma-point weights for one dimension (shared, cheap to clone).
#[derive(Debug, Clone, PartialEq)]
pub struct SigmaWeights {
    dim: usize,
    spread: f64,
    mean: Arc<[f64]>,
    cov: Arc<[f64]>,
}

impl SigmaWeights {
    /// Dimension `N` of the Gaussian.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of points: `2N + 1` for the unscented set, `q^N` for the
    /// Gauss-Hermite rule, `2 pairs` for a random symmetric set.
    pub fn count(&self) -> usize {
        self.mean.len()
    }

    /// `N + lambda`, the factor under the square root of the spread (1 for
    /// a Gauss-Hermite rule, whose nodes carry their own spread).
    pub fn spread(&self) -> f64 {
        self.spread
    }

    /// The mean weights `Wm_0..Wm_2N` (they sum to 1).
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The covariance weights `Wc_0..Wc_2N`.
    pub fn cov(&self) -> &[f64] {
        &self.cov
    }
}

/// Which points a transform draws from a Gaussian.
///
/// The unscented set's `2N + 1` points match the first two moments and are
/// cheap; through a strongly nonlinear map (a closed loop whose policy
/// changes steeply across the belief) they can lose the spread in a
/// direction. The Gauss-Hermite product rule integrates exactly every
/// polynomial of degree up to `2q - 1` in each coordinate, at the price of
/// `q^N` points. Both are fixed: an optimiser that shapes a policy through
/// them can fit it to where the points lie. The random symmetric set is
/// drawn afresh by the caller ([`PointDraw::Gaussian`]) and carries the
/// Gaussian's first two moments exactly at every draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PointSet {
    /// The scaled unscented transform's sigma points with the stage's
    /// [`UtParams`] (maths.md 4). The default.
    #[default]
    Unscented,
    /// The Gauss-Hermite product rule with `points_per_dim` (3 or 5) nodes
    /// per dimension, `mu + L xi` for the nodes `xi` of `N(0, I)` and
    /// `P = L L^T`; all weights positive. The stage's [`UtParams`] are not
    /// used.
    GaussHermite {
        /// Nodes per dimension: 3 (exact to degree 5) or 5 (degree 9).
        points_per_dim: usize,
    },
    /// `2 pairs` points `mu + L xi` from `pairs` draws of `N(0, I)` that
    /// the caller makes at every evaluation ([`PointDraw::Gaussian`]),
    /// made antithetic and whitened (`symmetric_nodes`: the nodes' mean
    /// is 0 and their second moment exactly `I`); equal weights
    /// `1 / (2 pairs)`. Exact for the mean of every polynomial of degree up
    /// to 3 at every draw; beyond that the points' radii and directions are
    /// random. `pairs` must be at least `N`; at `pairs = N` every draw is
    /// the cubature rule `+- sqrt(N)` turned, so more pairs than dimensions
    /// are what randomises the radii. The stage's [`UtParams`] are not used.
    RandomSymmetric {
        /// Number of draws of `N(0, I)`, each giving a pair `+-xi`.
        pairs: usize,
    },
}

/// What a caller draws at random for one evaluation of a stage's points.
#[derive(Debug, Clone, Copy)]
pub enum PointDraw<'a> {
    /// An orthogonal `N x N` matrix `R` turning the unscented set or a
    /// Gauss-Hermite rule: the points come from the square root `L R`.
    Rotation(MatRef<'a, f64>),
    /// `pairs x N` draws of `N(0, I)` for [`PointSet::RandomSymmetric`].
    Gaussian(MatRef<'a, f64>),
}

/// Largest number of points a Gauss-Hermite rule may draw (`q^N`).
pub const MAX_GAUSS_HERMITE_POINTS: usize = 100_000;

impl PointSet {
    /// Checks the values that can be checked without the dimension.
    pub fn validate(&self, stage: &'static str) -> Result<()> {
        match self {
            PointSet::Unscented => Ok(()),
            PointSet::GaussHermite { points_per_dim: 3 | 5 } => Ok(()),
            PointSet::GaussHermite { points_per_dim } => Err(UtError::InvalidConfig {
                name: "points",
                reason: format!(
                    "{stage} stage: a Gauss-Hermite rule has 3 or 5 points per dimension, not {points_per_dim}"
                ),
            }),
            PointSet::RandomSymmetric {
                pairs: 1..=MAX_RANDOM_PAIRS,
            } => Ok(()),
            PointSet::RandomSymmetric { pairs } => Err(UtError::InvalidConfig {
                name: "points",
                reason: format!(
                    "{stage} stage: random symmetric points need 1 to {MAX_RANDOM_PAIRS} pairs (at least the \
                     Gaussian's dimension), not {pairs}"
                ),
            }),
        }
    }

    /// Whether the points are random, so that every evaluation needs a
    /// [`PointDraw::Gaussian`] from the caller.
    pub fn is_random(&self) -> bool {
        matches!(self, PointSet::RandomSymmetric { .. })
    }
}

/// Largest number of pairs a random symmetric set may draw.
pub const MAX_RANDOM_PAIRS: usize = 10_000;

/// Nodes and weights of the probabilists' Gauss-Hermite rule for `N(0, 1)`
/// with `q` (3 or 5, checked by the caller) points: `sum_i w_i f(x_i) =
/// E[f(x)]` exactly for polynomials of degree up to `2 q - 1`.
fn hermite_rule(q: usize) -> (&'static [f64], &'static [f64]) {
    const X3: [f64; 3] = [-1.732_050_807_568_877_2, 0.0, 1.732_050_807_568_877_2];
    const W3: [f64; 3] = [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0];
    const X5: [f64; 5] = [
        -2.856_970_013_872_805_7,
        -1.355_626_179_974_266,
        0.0,
        1.355_626_179_974_266,
        2.856_970_013_872_805_7,
    ];
    const W5: [f64; 5] = [
        0.011_257_411_327_720_69,
        0.222_075_922_005_612_6,
        0.533_333_333_333_333_3,
        0.222_075_922_005_612_6,
        0.011_257_411_327_720_69,
    ];
    if q == 3 { (&X3, &W3) } else { (&X5, &W5) }
}

/// The Gauss-Hermite product rule for `N(0, I)` in `dim` dimensions with
/// `points_per_dim` (3 or 5) nodes per dimension: the `q^N x N` nodes (row
/// `r`: the base-`q` digits of `r`, first coordinate fastest) and their
/// positive weights, which sum to 1; exact for every polynomial of degree up
/// to `2 q - 1` in each coordinate. `mu + xi L^T` carries the nodes `xi` to
/// `N(mu, L L^T)`. Errors (naming `stage`): another count per dimension, no
/// dimension, or more than [`MAX_GAUSS_HERMITE_POINTS`] points.
pub fn gauss_hermite_nodes(points_per_dim: usize, dim: usize, stage: &'static str) -> Result<(Mat<f64>, Vec<f64>)> {
    let (q, n) = (points_per_dim, dim);
    PointSet::GaussHermite { points_per_dim: q }.validate(stage)?;
    if n == 0 {
        return Err(UtError::Shape {
            what: "mean of the Gaussian",
            expected: "at least one dimension".into(),
            got: (1, 0),
        });
    }
    let fits = u32::try_from(n)
        .ok()
        .and_then(|e| q.checked_pow(e))
        .is_some_and(|k| k <= MAX_GAUSS_HERMITE_POINTS);
    if !fits {
        return Err(UtError::InvalidConfig {
            name: "points",
            reason: format!(
                "{stage} stage: a Gauss-Hermite rule with {q} points per dimension in {n} dimensions \
                 needs more than {MAX_GAUSS_HERMITE_POINTS} points"
            ),
        });
    }
    let (x, w) = hermite_rule(q);
    let k = q.pow(n as u32);
    let digit = |r: usize, j: usize| (r / q.pow(j as u32)) % q;
    let nodes = Mat::from_fn(k, n, |r, j| x[digit(r, j)]);
    let weights = (0..k).map(|r| (0..n).map(|j| w[digit(r, j)]).product()).collect();
    Ok((nodes, weights))
}

/// How far from orthogonal a rotation may be: `max |R R^T - I| <= ROTATION_TOLERANCE`.
pub const ROTATION_TOLERANCE: f64 = 1e-10;

/// The rotation of a fixed point set's draw: none, or `R`; an error
/// (naming `stage`) for a Gaussian draw, which only a random set takes.
fn fixed_rotation<'a>(
    set: &PointSet,
    draw: Option<PointDraw<'a>>,
    stage: &'static str,
) -> Result<Option<MatRef<'a, f64>>> {
    match draw {
        None => Ok(None),
        Some(PointDraw::Rotation(r)) => Ok(Some(r)),
        Some(PointDraw::Gaussian(_)) => Err(UtError::InvalidConfig {
            name: "points",
            reason: format!("{stage} stage: a draw of N(0, I) was given for the fixed points {set:?}"),
        }),
    }
}

/// The Cholesky factor `L` of `cov` (the tape's jitter policy) and the
/// square root the points are drawn from: `L`, or `L R` for a rotation
/// `R` (checked: `N x N`, orthogonal to [`ROTATION_TOLERANCE`]).
fn square_root(
    tape: &mut Tape,
    cov: Var,
    n: usize,
    rotation: Option<MatRef<'_, f64>>,
    stage: &'static str,
) -> Result<(Var, Var)> {
    let chol = tape.cholesky(cov)?;
    let Some(r) = rotation else {
        return Ok((chol, chol));
    };
    if (r.nrows(), r.ncols()) != (n, n) {
        return Err(UtError::Shape {
            what: "rotation of the sigma points",
            expected: format!("{n} x {n} (the {stage} stage's Gaussian)"),
            got: (r.nrows(), r.ncols()),
        });
    }
    let worst = (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| {
            let dot: f64 = (0..n).map(|k| r[(i, k)] * r[(j, k)]).sum();
            (dot - if i == j { 1.0 } else { 0.0 }).abs()
        })
        .fold(0.0, f64::max);
    if !(worst <= ROTATION_TOLERANCE) {
        return Err(UtError::InvalidConfig {
            name: "rotation",
            reason: format!(
                "{stage} stage: the rotation of the sigma points is not orthogonal (max |R R^T - I| = {worst:e}, \
                 at most {ROTATION_TOLERANCE:e})"
            ),
        });
    }
    let r = tape.constant(r.to_owned());
    let root = tape.matmul(chol, r)?;
    Ok((chol, root))
}

/// The sigma points of `N(mu, P)` on a tape, with what the moments need.
#[derive(Debug, Clone)]
pub struct SigmaPoints {
    /// The points, one a row: for the unscented set `(2N + 1) x N` with
    /// `chi_0 = mu` first, then `mu + c_i`, then `mu - c_i`; for a
    /// Gauss-Hermite rule `q^N x N`.
    pub points: Var,
    /// The `1 x N` mean `mu` they were drawn from.
    pub mean: Var,
    /// The lower Cholesky factor of `P` (unscaled; with a rotation `R` the
    /// points come from `chol R`).
    pub chol: Var,
    /// The weights.
    pub weights: SigmaWeights,
}

impl SigmaPoints {
    /// Draws the points of `N(mean, cov)`: `mean` is `1 x N`, `cov` is
    /// `N x N` and symmetric (only its lower triangle is read, and its
    /// gradient is the symmetric one, valid along symmetric perturbations).
    /// The factorisation follows the tape's jitter policy (maths.md section 2).
    pub fn new(tape: &mut Tape, mean: Var, cov: Var, params: &UtParams, stage: &'static str) -> Result<Self> {
        Self::unscented(tape, mean, cov, params, None, stage)
    }

    /// The points of `set`: [`new`](Self::new) for the unscented set,
    /// [`gauss_hermite`](Self::gauss_hermite) for a Gauss-Hermite rule,
    /// `mu + xi L^T` for the nodes `xi` of a random symmetric set's draw.
    /// With `draw = Some(PointDraw::Rotation(R))` (an orthogonal `N x N`
    /// matrix, a constant) the unscented set or the Gauss-Hermite rule is
    /// drawn from the square root `L R` of the covariance instead of its
    /// Cholesky factor `L`: the same mean and covariance (and, for the
    /// Gauss-Hermite rule, the same exactness), turned. Callers that draw a
    /// fresh `R` at every evaluation keep an optimiser from fitting the
    /// policy to one orientation of the few points. A random symmetric set
    /// needs `draw = Some(PointDraw::Gaussian(Z))` (`pairs x N`) and takes
    /// nothing else; the fixed sets take no Gaussian draw.
    pub fn of_set(
        tape: &mut Tape,
        mean: Var,
        cov: Var,
        set: &PointSet,
        params: &UtParams,
        draw: Option<PointDraw<'_>>,
        stage: &'static str,
    ) -> Result<Self> {
        match *set {
            PointSet::Unscented => Self::unscented(tape, mean, cov, params, fixed_rotation(set, draw, stage)?, stage),
            PointSet::GaussHermite { points_per_dim } => Self::rule(
                tape,
                mean,
                cov,
                points_per_dim,
                fixed_rotation(set, draw, stage)?,
                stage,
            ),
            PointSet::RandomSymmetric { pairs } => match draw {
                Some(PointDraw::Gaussian(z)) => Self::random_symmetric(tape, mean, cov, pairs, z, stage),
                _ => Err(UtError::InvalidConfig {
                    name: "points",
                    reason: format!(
                        "{stage} stage: random symmetric points need a draw of N(0, I) at every evaluation \
                         (they are neither fixed nor turned)"
                    ),
                }),
            },
        }
    }

    /// The Gauss-Hermite product rule's points of `N(mean, cov)` with `q`
    /// (3 or 5) nodes per dimension: `mu + xi L^T` for the nodes `xi` of
    /// `N(0, I)` (two tape nodes after the Cholesky factor, which follows
    /// the tape's jitter policy). Shapes as for [`new`](Self::new).
    pub fn gauss_hermite(tape: &mut Tape, mean: Var, cov: Var, q: usize, stage: &'static str) -> Result<Self> {
        Self::rule(tape, mean, cov, q, None, stage)
    }

    fn unscented(
        tape: &mut Tape,
        mean: Var,
        cov: Var,
        params: &UtParams,
        rotation: Option<MatRef<'_, f64>>,
        stage: &'static str,
    ) -> Result<Self> {
        let n = gaussian_dim(tape, mean, cov, ("mean of the Gaussian", "covariance of the Gaussian"))?;
        let weights = params.weights(n, stage)?;
        let (chol, root) = square_root(tape, cov, n, rotation, stage)?;
        let points = ops::sigma_points(tape, mean, root, weights.spread().sqrt())?;
        Ok(Self {
            points,
            mean,
            chol,
            weights,
        })
    }

    fn rule(
        tape: &mut Tape,
        mean: Var,
        cov: Var,
        q: usize,
        rotation: Option<MatRef<'_, f64>>,
        stage: &'static str,
    ) -> Result<Self> {
        PointSet::GaussHermite { points_per_dim: q }.validate(stage)?;
        let n = gaussian_dim(tape, mean, cov, ("mean of the Gaussian", "covariance of the Gaussian"))?;
        let (nodes, w) = gauss_hermite_nodes(q, n, stage)?;
        let w: Arc<[f64]> = w.into();
        let (chol, root) = square_root(tape, cov, n, rotation, stage)?;
        Self::from_nodes(tape, mean, chol, root, nodes, w)
    }

    /// The points `mu + xi root^T` of the standard nodes `xi` (one a row)
    /// with their weights `w` (mean and covariance alike).
    fn from_nodes(tape: &mut Tape, mean: Var, chol: Var, root: Var, nodes: Mat<f64>, w: Arc<[f64]>) -> Result<Self> {
        let dim = nodes.ncols();
        let xi = tape.constant(nodes);
        let spread = tape.matmul_nt(xi, root)?;
        let points = tape.add(spread, mean)?;
        Ok(Self {
            points,
            mean,
            chol,
            weights: SigmaWeights {
                dim,
                spread: 1.0,
                mean: w.clone(),
                cov: w,
            },
        })
    }

    /// The random symmetric set's points of `N(mean, cov)` from the draws
    /// `gaussian` (`pairs x N`).
    fn random_symmetric(
        tape: &mut Tape,
        mean: Var,
        cov: Var,
        pairs: usize,
        gaussian: MatRef<'_, f64>,
        stage: &'static str,
    ) -> Result<Self> {
        PointSet::RandomSymmetric { pairs }.validate(stage)?;
        let n = gaussian_dim(tape, mean, cov, ("mean of the Gaussian", "covariance of the Gaussian"))?;
        if (gaussian.nrows(), gaussian.ncols()) != (pairs, n) {
            return Err(UtError::Shape {
                what: "draws of the random symmetric points",
                expected: format!("{pairs} x {n} (pairs x the {stage} stage's dimension)"),
                got: (gaussian.nrows(), gaussian.ncols()),
            });
        }
        let nodes = symmetric_nodes(gaussian, stage)?;
        let w: Arc<[f64]> = vec![1.0 / nodes.nrows() as f64; nodes.nrows()].into();
        let chol = tape.cholesky(cov)?;
        Self::from_nodes(tape, mean, chol, chol, nodes, w)
    }

    /// Number of points (`2N + 1` for the unscented set, `q^N` for a
    /// Gauss-Hermite rule, `2 pairs` for a random symmetric set).
    pub fn count(&self) -> usize {
        self.weights.count()
    }

    /// `sum_i Wm_i y_i` for transformed points `y` (`(2N + 1) x M`): `1 x M`.
    pub fn weighted_mean(&self, tape: &mut Tape, y: Var) -> Result<Var> {
        ops::weighted_mean(tape, y, &self.weights.mean)
    }

    /// `sum_i Wc_i (y_i - m)^T (y_i - m)`: `M x M`, exactly symmetric.
    pub fn covariance(&self, tape: &mut Tape, y: Var, m: Var) -> Result<Var> {
        ops::weighted_cov(tape, y, m, &self.weights.cov)
    }

    /// `sum_i Wc_i (chi_i - mu)^T (y_i - m)`: `N x M`, the cross-covariance
    /// `cov(z, y)` (not `P^-1` times it).
    pub fn cross_covariance(&self, tape: &mut Tape, y: Var, m: Var) -> Result<Var> {
        ops::weighted_cross_cov(tape, self.points, self.mean, y, m, &self.weights.cov)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Gaussian on a tape and its Gauss-Hermite points' values.
    fn points(q: usize, m: &[f64], p: &Mat<f64>) -> (Mat<f64>, Vec<f64>) {
        let mut tape = Tape::new();
        let n = m.len();
        let mean = tape.constant(Mat::from_fn(1, n, |_, j| m[j]));
        let cov = tape.constant(p.clone());
        let sp = SigmaPoints::gauss_hermite(&mut tape, mean, cov, q, "test").unwrap();
        (tape.value(sp.points).unwrap().to_owned(), sp.weights.mean().to_vec())
    }

    #[test]
    fn gauss_hermite_points_carry_the_gaussian_s_moments() {
        let m = [0.3, -1.0];
        let p = Mat::from_fn(2, 2, |i, j| [[0.5, 0.2], [0.2, 0.3]][i][j]);
        for q in [3, 5] {
            let (x, w) = points(q, &m, &p);
            assert_eq!(x.nrows(), q * q);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            assert!(w.iter().all(|&w| w > 0.0));
            assert_moments(&x, &w, &m, &p, 1e-14, &format!("q {q}"));
            // Fourth central moment of the first coordinate: 3 P_00^2 (exact for both rules).
            let k: f64 = (0..x.nrows()).map(|r| w[r] * (x[(r, 0)] - m[0]).powi(4)).sum();
            assert!((k - 3.0 * p[(0, 0)].powi(2)).abs() < 1e-13, "q {q} E[x^4] = {k}");
        }
    }

    /// Asserts that the weighted points `x` (weights `w`) have mean `m` and
    /// covariance `p` to `tol`; `what` names the case.
    fn assert_moments(x: &Mat<f64>, w: &[f64], m: &[f64], p: &Mat<f64>, tol: f64, what: &str) {
        for a in 0..m.len() {
            let mean: f64 = (0..x.nrows()).map(|i| w[i] * x[(i, a)]).sum();
            assert!((mean - m[a]).abs() < tol, "{what}: mean[{a}] = {mean}");
            for b in 0..m.len() {
                let cov: f64 = (0..x.nrows())
                    .map(|i| w[i] * (x[(i, a)] - m[a]) * (x[(i, b)] - m[b]))
                    .sum();
                assert!((cov - p[(a, b)]).abs() < tol, "{what}: cov[{a}][{b}] = {cov}");
            }
        }
    }

    /// The points of `set` for `N(m, p)`, turned by `rotation`.
    fn turned(
        set: PointSet,
        m: &[f64],
        p: &Mat<f64>,
        rotation: Option<MatRef<'_, f64>>,
    ) -> Result<(Mat<f64>, Vec<f64>)> {
        let mut tape = Tape::new();
        let n = m.len();
        let mean = tape.constant(Mat::from_fn(1, n, |_, j| m[j]));
        let cov = tape.constant(p.clone());
        let draw = rotation.map(PointDraw::Rotation);
        let sp = SigmaPoints::of_set(&mut tape, mean, cov, &set, &UtParams::default(), draw, "model")?;
        Ok((tape.value(sp.points)?.to_owned(), sp.weights.cov().to_vec()))
    }

    /// The random symmetric points of `N(m, p)` from the draws `z`.
    fn random(pairs: usize, m: &[f64], p: &Mat<f64>, z: Option<&Mat<f64>>) -> Result<(Mat<f64>, Vec<f64>)> {
        let mut tape = Tape::new();
        let n = m.len();
        let mean = tape.constant(Mat::from_fn(1, n, |_, j| m[j]));
        let cov = tape.constant(p.clone());
        let set = PointSet::RandomSymmetric { pairs };
        let draw = z.map(|z| PointDraw::Gaussian(z.as_ref()));
        let sp = SigmaPoints::of_set(&mut tape, mean, cov, &set, &UtParams::default(), draw, "model")?;
        Ok((tape.value(sp.points)?.to_owned(), sp.weights.mean().to_vec()))
    }

    #[test]
    fn random_symmetric_points_carry_the_gaussian_s_moments_at_every_draw() {
        let m = [0.3, -1.0, 0.5];
        let p = Mat::from_fn(3, 3, |i, j| [[0.5, 0.2, 0.0], [0.2, 0.3, 0.1], [0.0, 0.1, 0.4]][i][j]);
        for (pairs, shift) in [(3, 0.0), (5, 0.4), (5, 1.3)] {
            let z = Mat::from_fn(pairs, 3, |i, j| {
                crate::symmetric::tests::draws(pairs, 3)[(i, j)] + shift
            });
            let (x, w) = random(pairs, &m, &p, Some(&z)).unwrap();
            assert_eq!(x.nrows(), 2 * pairs);
            assert!(w.iter().all(|&w| (w - 0.5 / pairs as f64).abs() < 1e-16));
            assert_moments(&x, &w, &m, &p, 1e-13, &format!("{pairs} pairs"));
        }
    }

    #[test]
    fn random_symmetric_points_need_their_draw() {
        let m = [0.0, 0.0];
        let p = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 0.0 });
        let err = random(3, &m, &p, None).unwrap_err();
        assert!(err.to_string().contains("need a draw of N(0, I)"), "{err}");
        let z = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 0.5 });
        let err = random(3, &m, &p, Some(&z)).unwrap_err();
        assert!(
            err.to_string().contains("3 x 2 (pairs x the model stage's dimension)"),
            "{err}"
        );
        let err = random(0, &m, &p, Some(&z)).unwrap_err();
        assert!(err.to_string().contains("need 1 to 10000 pairs"), "{err}");
        // A fixed set refuses a Gaussian draw, a random set a rotation.
        let mut tape = Tape::new();
        let mean = tape.constant(Mat::zeros(1, 2));
        let cov = tape.constant(p.clone());
        let err = SigmaPoints::of_set(
            &mut tape,
            mean,
            cov,
            &PointSet::Unscented,
            &UtParams::default(),
            Some(PointDraw::Gaussian(z.as_ref())),
            "model",
        )
        .unwrap_err();
        assert!(err.to_string().contains("was given for the fixed points"), "{err}");
        let set = PointSet::RandomSymmetric { pairs: 2 };
        let draw = Some(PointDraw::Rotation(p.as_ref()));
        let err = SigmaPoints::of_set(&mut tape, mean, cov, &set, &UtParams::default(), draw, "model").unwrap_err();
        assert!(err.to_string().contains("neither fixed nor turned"), "{err}");
    }

    #[test]
    fn turned_points_keep_the_gaussian_s_moments_and_move() {
        let m = [0.3, -1.0, 0.5];
        let p = Mat::from_fn(3, 3, |i, j| [[0.5, 0.2, 0.0], [0.2, 0.3, 0.1], [0.0, 0.1, 0.4]][i][j]);
        let (c, s) = ((0.4f64).cos(), (0.4f64).sin());
        let r = Mat::from_fn(3, 3, |i, j| [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]][i][j]);
        for set in [PointSet::Unscented, PointSet::GaussHermite { points_per_dim: 3 }] {
            let (plain, _) = turned(set, &m, &p, None).unwrap();
            let (x, w) = turned(set, &m, &p, Some(r.as_ref())).unwrap();
            let moved = (0..x.nrows()).any(|i| (0..3).any(|j| (x[(i, j)] - plain[(i, j)]).abs() > 1e-3));
            assert!(moved, "{set:?}: the rotation left the points where they were");
            assert_moments(&x, &w, &m, &p, 1e-14, &format!("{set:?}"));
        }
    }

    #[test]
    fn bad_rotations_are_named() {
        let m = [0.0, 0.0];
        let p = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 0.0 });
        let skew = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 0.1 });
        let err = turned(PointSet::Unscented, &m, &p, Some(skew.as_ref())).unwrap_err();
        assert!(
            err.to_string()
                .contains("model stage: the rotation of the sigma points is not orthogonal"),
            "{err}"
        );
        let big = Mat::from_fn(3, 3, |i, j| if i == j { 1.0 } else { 0.0 });
        let err = turned(PointSet::GaussHermite { points_per_dim: 3 }, &m, &p, Some(big.as_ref())).unwrap_err();
        assert!(err.to_string().contains("rotation of the sigma points"), "{err}");
        assert!(err.to_string().contains("2 x 2"), "{err}");
    }

    #[test]
    fn the_rules_have_the_standard_normal_moments() {
        // E[x^k] of N(0, 1) for k = 0..8: exact to degree 5 (3 points) and 9 (5 points).
        let want = [1.0, 0.0, 1.0, 0.0, 3.0, 0.0, 15.0, 0.0, 105.0];
        for (q, degree) in [(3, 5), (5, 8)] {
            let (x, w) = hermite_rule(q);
            for (k, m) in want.iter().enumerate().take(degree + 1) {
                let got: f64 = x.iter().zip(w).map(|(x, w)| w * x.powi(k as i32)).sum();
                assert!((got - m).abs() < 1e-11, "q = {q}: E[x^{k}] = {got}");
            }
        }
        assert!(
            gauss_hermite_nodes(4, 1, "test")
                .unwrap_err()
                .to_string()
                .contains("3 or 5 points")
        );
        // The product rule in 1 dimension is the rule itself.
        let (nodes, w) = gauss_hermite_nodes(3, 1, "test").unwrap();
        assert_eq!(w, hermite_rule(3).1);
        assert!((0..3).all(|r| nodes[(r, 0)] == hermite_rule(3).0[r]));
    }

    #[test]
    fn bad_gauss_hermite_settings_are_named() {
        let err = PointSet::GaussHermite { points_per_dim: 4 }
            .validate("model")
            .unwrap_err();
        assert!(err.to_string().contains("3 or 5 points per dimension"), "{err}");
        let mut tape = Tape::new();
        let n = 8;
        let mean = tape.constant(Mat::zeros(1, n));
        let cov = tape.constant(Mat::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.0 }));
        let err = SigmaPoints::gauss_hermite(&mut tape, mean, cov, 5, "model").unwrap_err();
        assert!(err.to_string().contains("more than 100000 points"), "{err}");
        let row = tape.constant(Mat::zeros(2, 2));
        assert!(SigmaPoints::gauss_hermite(&mut tape, row, cov, 3, "model").is_err());
    }

    #[test]
    fn point_sets_are_tagged_by_kind() {
        let p: PointSet = serde_json::from_str(r#"{"kind": "gauss_hermite", "points_per_dim": 3}"#).unwrap();
        assert_eq!(p, PointSet::GaussHermite { points_per_dim: 3 });
        let p: PointSet = serde_json::from_str(r#"{"kind": "unscented"}"#).unwrap();
        assert_eq!(p, PointSet::Unscented);
        let p: PointSet = serde_json::from_str(r#"{"kind": "random_symmetric", "pairs": 4}"#).unwrap();
        assert_eq!(p, PointSet::RandomSymmetric { pairs: 4 });
        assert!(p.is_random() && !PointSet::Unscented.is_random());
        assert!(serde_json::from_str::<PointSet>(r#"{"kind": "gauss_hermite", "points": 3}"#).is_err());
    }
}
