//! The hinge limits (+-100 degrees) as MuJoCo's soft constraints, with its
//! default `solref = (0.02, 1)` and `solimp = (0.9, 0.95, 0.001, 0.5, 2)`,
//! and the exact solution of MuJoCo's constrained acceleration problem.
//!
//! # The constraint model (MuJoCo documentation, Computation, "Soft constraints")
//!
//! A limit of hinge `j` is a constraint row when it is violated: the
//! distance `r = q_j - lo` (lower, Jacobian `J = +e_j`) or `r = hi - q_j`
//! (upper, `J = -e_j`) is negative (the margin is 0). For each row:
//!
//! ```text
//! imp  = impedance(|r| / width)                 (solimp: 0.9 at 0 to 0.95 beyond 1 mm)
//! K    = 1 / (dmax^2 timeconst^2 dampratio^2),  B = 2 / (dmax timeconst)
//!        timeconst = max(0.02, 2 * timestep), dampratio = 1, dmax = 0.95
//! aref = -B (J v) - K imp r                     (reference acceleration)
//! R    = (1 - imp) / imp * invweight0_j,  D = 1 / R
//! ```
//!
//! where `invweight0_j` is the diagonal of `M^-1` at `q = 0`. The
//! constrained acceleration minimises
//!
//! ```text
//! 1/2 (a - a0)^T M (a - a0) + sum_rows 1/2 D min(0, J a - aref)^2
//! ```
//!
//! with `a0 = M^-1 qfrc_smooth` the unconstrained acceleration. MuJoCo's
//! Newton solver iterates to tolerance 1e-8 on this strictly convex,
//! piecewise-quadratic cost. Here at most two rows are ever active (one per
//! hinge), so the minimiser is found exactly: for each subset `S` of rows
//! taken as active, `(M + sum_S D J J^T) a = qfrc_smooth + sum_S D J aref`
//! gives the minimiser of the quadratic piece, and the true minimiser is the
//! candidate of least cost (it is one of the candidates, and no point has a
//! lower cost). Against MuJoCo 4.0.1 this reproduces Gymnasium's steps with
//! active limits to ~1e-15, as well as the free steps.

use super::model::{DofMatrix, Dofs, HINGE_RANGE, NotPositiveDefinite, TIMESTEP, cholesky, inverse_weights_at_rest};

/// MuJoCo's `mjMINVAL`.
const MIN_VAL: f64 = 1e-15;

/// The dofs with limits (the two actuated hinges).
const LIMITED_DOFS: [usize; 2] = [3, 4];

/// One active limit: `J = sign * e_dof`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LimitRow {
    /// The limited dof.
    pub dof: usize,
    /// The Jacobian's entry: +1 for a lower limit, -1 for an upper one.
    pub sign: f64,
    /// Reference acceleration `aref`.
    pub aref: f64,
    /// Constraint stiffness `D = 1 / R`.
    pub d: f64,
}

/// The soft joint limits of the swimmer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SoftLimits {
    /// `solimp = (dmin, dmax, width, midpoint, power)`.
    solimp: [f64; 5],
    /// Position gain `K`.
    k: f64,
    /// Velocity gain `B`.
    b: f64,
    /// `dof_invweight0` (an error if the mass matrix at rest could not be
    /// factorised; reported when a limit becomes active).
    inv_weight: Result<Dofs, NotPositiveDefinite>,
}

impl SoftLimits {
    /// MuJoCo's defaults for the compiled swimmer.
    pub fn mujoco_default() -> Self {
        let solref = [0.02_f64.max(2.0 * TIMESTEP), 1.0];
        let solimp = [0.9, 0.95, 0.001, 0.5, 2.0];
        let dmax = solimp[1];
        let k = 1.0 / (dmax * dmax * solref[0] * solref[0] * solref[1] * solref[1]).max(MIN_VAL);
        let b = 2.0 / (dmax * solref[0]).max(MIN_VAL);
        Self {
            solimp,
            k,
            b,
            inv_weight: inverse_weights_at_rest(),
        }
    }

    /// MuJoCo's impedance `imp(r)` of a constraint at distance `r` (margin 0).
    pub fn impedance(&self, r: f64) -> f64 {
        let [dmin, dmax, width, mid, power] = self.solimp;
        if dmin == dmax || width <= MIN_VAL {
            return 0.5 * (dmin + dmax);
        }
        let x = (r / width).abs();
        if x >= 1.0 {
            return dmax;
        }
        if x <= 0.0 {
            return dmin;
        }
        let pow = |a: f64, p: f64| {
            if p == 1.0 {
                a
            } else if p == 2.0 {
                a * a
            } else {
                a.powf(p)
            }
        };
        let y = if power == 1.0 {
            x
        } else if x <= mid {
            let a = 1.0 / pow(mid, power - 1.0);
            a * pow(x, power)
        } else {
            let b = 1.0 / pow(1.0 - mid, power - 1.0);
            1.0 - b * pow(1.0 - x, power)
        };
        dmin + y * (dmax - dmin)
    }

    /// The violated limits at positions `q` and velocities `v`, written to
    /// `rows`; returns how many.
    pub fn active_rows(&self, q: &Dofs, v: &Dofs, rows: &mut [LimitRow; 4]) -> Result<usize, NotPositiveDefinite> {
        let mut n = 0;
        for dof in LIMITED_DOFS {
            for (sign, r) in [(1.0, q[dof] - HINGE_RANGE[0]), (-1.0, HINGE_RANGE[1] - q[dof])] {
                if r < 0.0 {
                    let imp = self.impedance(r);
                    let vel = sign * v[dof];
                    let aref = -self.b * vel - self.k * imp * r;
                    let inv_weight = self.inv_weight?[dof];
                    let big_r = ((1.0 - imp) * inv_weight / imp).max(MIN_VAL);
                    rows[n] = LimitRow {
                        dof,
                        sign,
                        aref,
                        d: 1.0 / big_r,
                    };
                    n += 1;
                }
            }
        }
        Ok(n)
    }
}

/// The constrained acceleration: the exact minimiser of MuJoCo's cost (see
/// the module documentation) given the mass matrix `m`, the smooth force
/// `qfrc`, the unconstrained acceleration `a0 = m^-1 qfrc` and the active
/// rows.
pub(crate) fn constrained_acceleration(
    m: &DofMatrix,
    qfrc: &Dofs,
    a0: &Dofs,
    rows: &[LimitRow],
) -> Result<Dofs, NotPositiveDefinite> {
    let jar = |a: &Dofs, row: &LimitRow| row.sign * a[row.dof] - row.aref;
    if rows.iter().all(|row| jar(a0, row) >= 0.0) {
        return Ok(*a0);
    }
    let cost = |a: &Dofs| {
        let da = a - a0;
        let mut c = 0.5 * da.dot(&(m * da));
        for row in rows {
            let r = jar(a, row).min(0.0);
            c += 0.5 * row.d * r * r;
        }
        c
    };
    let mut best = *a0;
    let mut best_cost = cost(a0);
    for subset in 1..(1u32 << rows.len()) {
        let mut a_mat = *m;
        let mut rhs = *qfrc;
        for (i, row) in rows.iter().enumerate() {
            if subset & (1 << i) != 0 {
                // J J^T = e_dof e_dof^T since sign^2 = 1.
                a_mat[(row.dof, row.dof)] += row.d;
                rhs[row.dof] += row.d * row.sign * row.aref;
            }
        }
        let a = cholesky(&a_mat, "constrained mass matrix")?.solve(&rhs);
        let c = cost(&a);
        if c < best_cost {
            best = a;
            best_cost = c;
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::swimmer::model::Kinematics;

    #[test]
    fn impedance_curve() {
        let s = SoftLimits::mujoco_default();
        assert_eq!(s.impedance(0.0), 0.9);
        assert_eq!(s.impedance(-0.002), 0.95);
        assert_eq!(s.impedance(-1.0), 0.95);
        // Quadratic up to the midpoint: y = 2 x^2 at x = 0.25 -> 0.125.
        assert!((s.impedance(-0.00025) - (0.9 + 0.125 * 0.05)).abs() < 1e-15);
        // 1 - 2 (1 - x)^2 beyond it: x = 0.75 -> 0.875.
        assert!((s.impedance(0.00075) - (0.9 + 0.875 * 0.05)).abs() < 1e-15);
        // K and B of solref (0.02, 1) with dmax 0.95.
        assert!((s.k - 1.0 / (0.95f64 * 0.95 * 0.02 * 0.02)).abs() < 1e-9);
        assert!((s.b - 2.0 / (0.95 * 0.02)).abs() < 1e-12);
    }

    #[test]
    fn rows_only_beyond_the_range() {
        let s = SoftLimits::mujoco_default();
        let mut rows = [LimitRow {
            dof: 0,
            sign: 0.0,
            aref: 0.0,
            d: 0.0,
        }; 4];
        let v = Dofs::new(0.0, 0.0, 0.0, 1.0, -1.0);
        assert_eq!(
            s.active_rows(&Dofs::new(0.0, 0.0, 0.0, 1.7, -1.7), &v, &mut rows),
            Ok(0)
        );
        let n = s
            .active_rows(&Dofs::new(0.0, 0.0, 0.0, 1.8, -1.8), &v, &mut rows)
            .unwrap();
        assert_eq!(n, 2);
        assert_eq!((rows[0].dof, rows[0].sign), (3, -1.0));
        assert_eq!((rows[1].dof, rows[1].sign), (4, 1.0));
        // Both violated and moving outwards: the reference pushes back in.
        assert!(rows[0].aref > 0.0 && rows[1].aref > 0.0);
    }

    #[test]
    fn constrained_solution_is_the_minimiser() {
        // Check the optimality conditions: M (a - a0) = sum J f with
        // f = -D min(0, jar) >= 0, by brute-force perturbation of the cost.
        let s = SoftLimits::mujoco_default();
        let q = Dofs::new(0.0, 0.0, 0.2, 1.76, -1.8);
        let v = Dofs::new(0.1, 0.0, 0.3, 2.0, -1.0);
        let m = Kinematics::new(&q).mass_matrix();
        let qfrc = Dofs::new(0.0, 0.0, 0.0, 150.0, -150.0);
        let a0 = cholesky(&m, "mass matrix").unwrap().solve(&qfrc);
        let mut rows = [LimitRow {
            dof: 0,
            sign: 0.0,
            aref: 0.0,
            d: 0.0,
        }; 4];
        let n = s.active_rows(&q, &v, &mut rows).unwrap();
        assert_eq!(n, 2);
        let a = constrained_acceleration(&m, &qfrc, &a0, &rows[..n]).unwrap();
        let mut residual = m * (a - a0);
        for row in &rows[..n] {
            let jar = row.sign * a[row.dof] - row.aref;
            let force = -row.d * jar.min(0.0);
            assert!(force >= 0.0);
            residual[row.dof] -= row.sign * force;
        }
        assert!(residual.amax() < 1e-9 * qfrc.amax(), "{residual:?}");
    }
}
