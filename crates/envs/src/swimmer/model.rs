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
    pub dir: [[f64; 2]; 3],
    /// Translational Jacobians of the three centres of mass, `jac[b][dof]`
    /// is the column for `dof` (zero for hinges beyond `b`).
    pub jac: [[[f64; 2]; NQ]; 3],
}

impl Kinematics {
    /// Kinematics at the joint positions `q`.
    pub fn new(q: &[f64; NQ]) -> Self {
        let phi = [q[2], q[2] + q[3], q[2] + q[3] + q[4]];
        let dir = phi.map(|p| {
            let (s, c) = p.sin_cos();
            [c, s]
        });
        let mut jac = [[[0.0; 2]; NQ]; 3];
        for (b, jb) in jac.iter_mut().enumerate() {
            jb[0] = [1.0, 0.0];
            jb[1] = [0.0, 1.0];
            // Lever arm from the anchor of hinge j to the centre of body b,
            // accumulated from the outermost segment inwards.
            let mut arm = [0.0; 2];
            for j in (0..=b).rev() {
                arm[0] += SEGMENTS[b][j] * dir[j][0];
                arm[1] += SEGMENTS[b][j] * dir[j][1];
                jb[2 + j] = [-arm[1], arm[0]];
            }
        }
        Self { dir, jac }
    }

    /// Linear velocity of the centre of body `b` for the joint velocities `v`.
    #[inline]
    pub fn com_velocity(&self, b: usize, v: &[f64; NQ]) -> [f64; 2] {
        let mut vel = [0.0; 2];
        for (dof, col) in self.jac[b].iter().enumerate() {
            vel[0] += col[0] * v[dof];
            vel[1] += col[1] * v[dof];
        }
        vel
    }

    /// Map a force `f` at the centre of body `b` and a torque `tau` about
    /// `z` to generalised forces, added to `qfrc` (`J_b^T f + Jw_b^T tau`).
    #[inline]
    pub fn apply_force(&self, b: usize, f: [f64; 2], tau: f64, qfrc: &mut [f64; NQ]) {
        for (dof, col) in self.jac[b].iter().enumerate() {
            qfrc[dof] += col[0] * f[0] + col[1] * f[1];
        }
        for dof in 2..=2 + b {
            qfrc[dof] += tau;
        }
    }

    /// The joint-space mass matrix (symmetric positive definite).
    pub fn mass_matrix(&self) -> [[f64; NQ]; NQ] {
        let mut m = [[0.0; NQ]; NQ];
        for i in 0..NQ {
            m[i][i] = ARMATURE;
        }
        for (b, jb) in self.jac.iter().enumerate() {
            for i in 0..NQ {
                for j in 0..=i {
                    let t = MASS * (jb[i][0] * jb[j][0] + jb[i][1] * jb[j][1]);
                    m[i][j] += t;
                }
            }
            // Rotational part: 1 on the hinges 2..=2+b.
            for i in 2..=2 + b {
                for j in 2..=i {
                    m[i][j] += INERTIA_ZZ;
                }
            }
        }
        for i in 0..NQ {
            for j in 0..i {
                m[j][i] = m[i][j];
            }
        }
        m
    }

    /// Bias forces `c(q, v)` (Coriolis and centrifugal; `M qacc + c = tau`).
    pub fn bias(&self, v: &[f64; NQ]) -> [f64; NQ] {
        let w = [v[2], v[2] + v[3], v[2] + v[3] + v[4]];
        let mut c = [0.0; NQ];
        for b in 0..3 {
            let mut acc = [0.0; 2];
            for k in 0..=b {
                let s = -SEGMENTS[b][k] * w[k] * w[k];
                acc[0] += s * self.dir[k][0];
                acc[1] += s * self.dir[k][1];
            }
            self.apply_force(b, [MASS * acc[0], MASS * acc[1]], 0.0, &mut c);
        }
        c
    }
}

/// Cholesky factor `L` (lower, `A = L L^T`) of a symmetric positive-definite
/// matrix, or `None` if a pivot is not positive.
pub(crate) fn cholesky(a: &[[f64; NQ]; NQ]) -> Option<[[f64; NQ]; NQ]> {
    let mut l = [[0.0; NQ]; NQ];
    for i in 0..NQ {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if !(s > 0.0) {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}

/// Solve `L L^T x = b` with the factor from [`cholesky`].
pub(crate) fn cholesky_solve(l: &[[f64; NQ]; NQ], b: &[f64; NQ]) -> [f64; NQ] {
    let mut y = *b;
    for i in 0..NQ {
        for k in 0..i {
            y[i] -= l[i][k] * y[k];
        }
        y[i] /= l[i][i];
    }
    for i in (0..NQ).rev() {
        for k in i + 1..NQ {
            y[i] -= l[k][i] * y[k];
        }
        y[i] /= l[i][i];
    }
    y
}

/// `dof_invweight0`: the diagonal of `M^-1` at the reference configuration
/// `q = 0`, MuJoCo's scale of the constraint regularisation.
pub(crate) fn inverse_weights_at_rest() -> [f64; NQ] {
    let m = Kinematics::new(&[0.0; NQ]).mass_matrix();
    let l = cholesky(&m).unwrap_or([[f64::NAN; NQ]; NQ]);
    std::array::from_fn(|i| {
        let mut e = [0.0; NQ];
        e[i] = 1.0;
        cholesky_solve(&l, &e)[i]
    })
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
        let ours = inverse_weights_at_rest();
        for (a, b) in ours.iter().zip(mujoco) {
            assert!((a - b).abs() < 1e-8, "{a} vs {b}");
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let q = [0.3, -0.2, 0.7, -1.1, 0.4];
        let k = Kinematics::new(&q);
        let com = |q: &[f64; NQ], b: usize| -> [f64; 2] {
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
                    assert!((fd - k.jac[b][dof][axis]).abs() < 1e-8, "b {b} dof {dof}");
                }
            }
        }
    }

    #[test]
    fn bias_is_the_velocity_derivative_of_the_jacobian() {
        // c = sum_b m J_b^T (dJ_b/dt v): compare with a central difference
        // of J(q + t v) v along the motion.
        let q = [0.1, 0.2, -0.4, 0.9, -0.6];
        let v = [0.5, -0.3, 1.2, -2.0, 0.7];
        let k = Kinematics::new(&q);
        let h = 1e-6;
        let shifted = |s: f64| {
            let qs: [f64; NQ] = std::array::from_fn(|i| q[i] + s * v[i]);
            Kinematics::new(&qs)
        };
        let (kp, km) = (shifted(h), shifted(-h));
        let mut expected = [0.0; NQ];
        for b in 0..3 {
            let (vp, vm) = (kp.com_velocity(b, &v), km.com_velocity(b, &v));
            let acc = [(vp[0] - vm[0]) / (2.0 * h), (vp[1] - vm[1]) / (2.0 * h)];
            k.apply_force(b, [MASS * acc[0], MASS * acc[1]], 0.0, &mut expected);
        }
        let c = k.bias(&v);
        for i in 0..NQ {
            assert!((c[i] - expected[i]).abs() < 1e-6, "{i}: {} vs {}", c[i], expected[i]);
        }
    }

    #[test]
    fn cholesky_solves() {
        let m = Kinematics::new(&[0.0, 0.0, 0.3, 0.5, -0.2]).mass_matrix();
        let l = cholesky(&m).unwrap();
        let b = [1.0, -2.0, 0.5, 3.0, -1.0];
        let x = cholesky_solve(&l, &b);
        for i in 0..NQ {
            let r: f64 = (0..NQ).map(|j| m[i][j] * x[j]).sum();
            assert!((r - b[i]).abs() < 1e-10);
        }
        assert!(cholesky(&[[0.0; NQ]; NQ]).is_none());
    }
}
