//! The compiled MuJoCo model of Gymnasium's `Swimmer-v5`
//! (`testdata/gymnasium/swimmer_model.json`) and its smooth dynamics:
//! kinematics, the joint-space mass matrix, the bias (Coriolis and
//! centrifugal) forces and the actuator forces.
//!
//! # The tree
//!
//! Three identical capsules (radius 0.1, length 1, density 1000) in the
//! plane `z = 0`. The torso carries three joints, applied in this order:
//! slider `x` (dof 0), slider `y` (dof 1), hinge `z` at the torso origin
//! (dof 2). The mid link hangs at `(0.5, 0)` of the torso with a hinge
//! (dof 3), the back link at `(-1, 0)` of the mid link with a hinge (dof 4).
//! With the cumulative link angles `phi = (q2, q2 + q3, q2 + q3 + q4)` and
//! `e_k = (cos phi_k, sin phi_k)` the centres of mass are
//!
//! ```text
//! c_b = (q0, q1) + sum_k L[b][k] e_k,   L = [[1, 0, 0], [0.5, -0.5, 0], [0.5, -1, -0.5]]
//! ```
//!
//! (the torso's centre is at `(1, 0)` of its frame, the others at
//! `(-0.5, 0)` of theirs). Hinge `j` (dof `2 + j`) turns bodies `b >= j`
//! about the origin of link `j`, so the translational Jacobian of body `b`
//! has the columns `(1, 0)`, `(0, 1)` and, for `j <= b`,
//! `perp(sum_{k = j..=b} L[b][k] e_k)` with `perp(x, y) = (-y, x)`; its
//! angular Jacobian is 1 on the hinges `j <= b`. Then
//!
//! ```text
//! M = sum_b (m J_b^T J_b + I_zz Jw_b^T Jw_b) + armature * Id
//! c = sum_b m J_b^T a_b,   a_b = -sum_k L[b][k] w_k^2 e_k   (w = d phi / dt)
//! ```
//!
//! which is what MuJoCo's composite-rigid-body and recursive Newton-Euler
//! algorithms compute for this planar tree (the rotational bias vanishes:
//! the angular velocity stays along the principal axis `z`). Gravity acts
//! along `-z`, which no dof can move: its generalised force is exactly 0.

use nalgebra::{Cholesky, Const, SMatrix, SVector, Vector2};

/// Number of position (and velocity) coordinates: `x, y, theta_torso,
/// theta_1, theta_2`.
pub const NQ: usize = 5;

/// Number of actuators (the two hinges between the links).
pub const NU: usize = 2;

/// Body mass in kg (`body_mass`, each capsule: `1000 (pi r^2 L + 4/3 pi r^3)`).
pub const MASS: f64 = 35.604_716_740_684_324;

/// Principal moments of inertia of each body about its centre of mass,
/// in MuJoCo's inertial frame (`body_inertia`): the last axis is the
/// capsule's, the first two are transverse (one is the world `z`).
pub const INERTIA: [f64; 3] = [
    3.917_566_039_026_471_7,
    3.917_566_039_026_471_7,
    0.173_834_793_498_635_23,
];

/// Moment of inertia about the world `z` axis (a transverse axis).
pub const INERTIA_ZZ: f64 = INERTIA[0];

/// Armature added to every diagonal entry of the mass matrix (`dof_armature`).
pub const ARMATURE: f64 = 0.1;

/// Actuator gear: torque = 150 * control (`actuator_gear`).
pub const GEAR: f64 = 150.0;

/// Joint range of the two actuated hinges, +-100 degrees in radians
/// (`jnt_range`).
pub const HINGE_RANGE: [f64; 2] = [-1.745_329_251_994_329_5, 1.745_329_251_994_329_5];

/// Integrator time step in s (`opt.timestep`).
pub const TIMESTEP: f64 = 0.01;

/// Fluid viscosity (`opt.viscosity`).
pub const VISCOSITY: f64 = 0.1;

/// Fluid density (`opt.density`).
pub const DENSITY: f64 = 4000.0;

/// Segment lengths `L[b][k]`: centre of mass of body `b` relative to the
/// torso origin, along the link directions `e_k`.
const SEGMENTS: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.5, -0.5, 0.0], [0.5, -1.0, -0.5]];

/// Position-dependent quantities of one configuration.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Kinematics {
    /// Link directions `e_k = (cos phi_k, sin phi_k)`.
    pub dir: [Vector2<f64>; 3],
    /// Translational Jacobians `J_b` of the three centres of mass (2 x 5;
    /// column `dof` is zero for the hinges beyond `b`).
    pub jac: [Jacobian; 3],
}

/// A vector over the five dofs: positions, velocities, accelerations or
/// generalised forces.
pub(crate) type Dofs = SVector<f64, NQ>;

/// A joint-space matrix: the mass matrix and its constrained variants.
pub(crate) type DofMatrix = SMatrix<f64, NQ, NQ>;

/// The translational Jacobian of a centre of mass (plane velocity per dof).
pub(crate) type Jacobian = SMatrix<f64, 2, NQ>;

impl Kinematics {
    /// Kinematics at the joint positions `q`.
    pub fn new(q: &Dofs) -> Self {
        let phi = [q[2], q[2] + q[3], q[2] + q[3] + q[4]];
        let dir = phi.map(|p| {
            let (s, c) = p.sin_cos();
            Vector2::new(c, s)
        });
        let mut jac = [Jacobian::zeros(); 3];
        for (b, jb) in jac.iter_mut().enumerate() {
            jb[(0, 0)] = 1.0;
            jb[(1, 1)] = 1.0;
            // Lever arm from the anchor of hinge j to the centre of body b,
            // accumulated from the outermost segment inwards.
            let mut arm = Vector2::zeros();
            for j in (0..=b).rev() {
                arm += dir[j] * SEGMENTS[b][j];
                jb.set_column(2 + j, &Vector2::new(-arm.y, arm.x));
            }
        }
        Self { dir, jac }
    }

    /// Linear velocity `J_b v` of the centre of body `b` for the joint
    /// velocities `v`.
    #[inline]
    pub fn com_velocity(&self, b: usize, v: &Dofs) -> Vector2<f64> {
        self.jac[b] * v
    }

    /// Map a force `f` at the centre of body `b` and a torque `tau` about
    /// `z` to generalised forces, added to `qfrc` (`J_b^T f + Jw_b^T tau`).
    #[inline]
    pub fn apply_force(&self, b: usize, f: Vector2<f64>, tau: f64, qfrc: &mut Dofs) {
        *qfrc += self.jac[b].tr_mul(&f);
        qfrc.rows_mut(2, b + 1).add_scalar_mut(tau);
    }

    /// The joint-space mass matrix (symmetric positive definite),
    /// `sum_b (m J_b^T J_b + I_zz Jw_b^T Jw_b) + armature * Id`.
    pub fn mass_matrix(&self) -> DofMatrix {
        let mut m = DofMatrix::from_diagonal_element(ARMATURE);
        for (b, jb) in self.jac.iter().enumerate() {
            m += jb.tr_mul(jb) * MASS;
            // Rotational part: 1 on the hinges 2..=2+b.
            m.view_mut((2, 2), (b + 1, b + 1)).add_scalar_mut(INERTIA_ZZ);
        }
        m
    }

    /// Bias forces `c(q, v)` (Coriolis and centrifugal; `M qacc + c = tau`).
    pub fn bias(&self, v: &Dofs) -> Dofs {
        let w = [v[2], v[2] + v[3], v[2] + v[3] + v[4]];
        let mut c = Dofs::zeros();
        for b in 0..3 {
            let mut acc = Vector2::zeros();
            for k in 0..=b {
                acc += self.dir[k] * (-SEGMENTS[b][k] * w[k] * w[k]);
            }
            self.apply_force(b, acc * MASS, 0.0, &mut c);
        }
        c
    }
}

/// A joint-space matrix without a Cholesky factor: a pivot is not positive.
/// The swimmer's matrices are positive definite at every finite state, so
/// this means that the simulation left the finite numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct NotPositiveDefinite {
    /// Which matrix (`"mass matrix"`, ...).
    pub what: &'static str,
}

/// The Cholesky factorisation `m = L L^T` of the joint-space matrix `what`.
pub(crate) fn cholesky(m: &DofMatrix, what: &'static str) -> Result<Cholesky<f64, Const<NQ>>, NotPositiveDefinite> {
    Cholesky::new(*m).ok_or(NotPositiveDefinite { what })
}

/// `dof_invweight0`: the diagonal of `M^-1` at the reference configuration
/// `q = 0`, MuJoCo's scale of the constraint regularisation.
pub(crate) fn inverse_weights_at_rest() -> Result<Dofs, NotPositiveDefinite> {
    let m = Kinematics::new(&Dofs::zeros()).mass_matrix();
    Ok(cholesky(&m, "mass matrix at rest")?.inverse().diagonal())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn compiled_constants_follow_from_the_geometry() {
        // Capsule of radius 0.1 and length 1 at density 1000.
        let (r, len, rho) = (0.1, 1.0, 1000.0);
        let mass = rho * (PI * r * r * len + 4.0 / 3.0 * PI * r * r * r);
        assert!((mass - MASS).abs() < 1e-12 * MASS);
        // Axial moment: cylinder m r^2 / 2 plus a sphere's 2/5 m r^2.
        let axial = rho * PI * r * r * len * r * r / 2.0 + rho * 4.0 / 3.0 * PI * r.powi(3) * 0.4 * r * r;
        assert!((axial - INERTIA[2]).abs() < 1e-12);
        assert!((HINGE_RANGE[1] - 100f64.to_radians()).abs() < 1e-15);
    }

    #[test]
    fn inverse_weights_match_the_compiled_model() {
        // `dof_invweight0` printed by MuJoCo 4.0.1 for this model.
        let mujoco = [0.0093533, 0.13620963, 0.15282483, 0.38529334, 0.39333367];
        let ours = inverse_weights_at_rest().unwrap();
        for (a, b) in ours.iter().zip(mujoco) {
            assert!((a - b).abs() < 1e-8, "{a} vs {b}");
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let q = Dofs::new(0.3, -0.2, 0.7, -1.1, 0.4);
        let k = Kinematics::new(&q);
        let com = |q: &Dofs, b: usize| -> [f64; 2] {
            let phi = [q[2], q[2] + q[3], q[2] + q[3] + q[4]];
            let mut c = [q[0], q[1]];
            for j in 0..3 {
                c[0] += SEGMENTS[b][j] * phi[j].cos();
                c[1] += SEGMENTS[b][j] * phi[j].sin();
            }
            c
        };
        let h = 1e-6;
        for b in 0..3 {
            for dof in 0..NQ {
                let (mut qp, mut qm) = (q, q);
                qp[dof] += h;
                qm[dof] -= h;
                let (p, m) = (com(&qp, b), com(&qm, b));
                for axis in 0..2 {
                    let fd = (p[axis] - m[axis]) / (2.0 * h);
                    assert!((fd - k.jac[b][(axis, dof)]).abs() < 1e-8, "b {b} dof {dof}");
                }
            }
        }
    }

    #[test]
    fn bias_is_the_velocity_derivative_of_the_jacobian() {
        // c = sum_b m J_b^T (dJ_b/dt v): compare with a central difference
        // of J(q + t v) v along the motion.
        let q = Dofs::new(0.1, 0.2, -0.4, 0.9, -0.6);
        let v = Dofs::new(0.5, -0.3, 1.2, -2.0, 0.7);
        let k = Kinematics::new(&q);
        let h = 1e-6;
        let shifted = |s: f64| Kinematics::new(&(q + v * s));
        let (kp, km) = (shifted(h), shifted(-h));
        let mut expected = Dofs::zeros();
        for b in 0..3 {
            let acc = (kp.com_velocity(b, &v) - km.com_velocity(b, &v)) / (2.0 * h);
            k.apply_force(b, acc * MASS, 0.0, &mut expected);
        }
        let c = k.bias(&v);
        for i in 0..NQ {
            assert!((c[i] - expected[i]).abs() < 1e-6, "{i}: {} vs {}", c[i], expected[i]);
        }
    }

    #[test]
    fn mass_matrix_is_symmetric_and_solves() {
        let m = Kinematics::new(&Dofs::new(0.0, 0.0, 0.3, 0.5, -0.2)).mass_matrix();
        assert_eq!(m, m.transpose());
        let b = Dofs::new(1.0, -2.0, 0.5, 3.0, -1.0);
        let x = cholesky(&m, "mass matrix").unwrap().solve(&b);
        assert!((m * x - b).amax() < 1e-10);
        let nan = Kinematics::new(&Dofs::repeat(f64::NAN)).mass_matrix();
        assert_eq!(
            cholesky(&nan, "mass matrix").err(),
            Some(NotPositiveDefinite { what: "mass matrix" })
        );
        assert!(cholesky(&DofMatrix::zeros(), "zero").is_err());
    }
}
