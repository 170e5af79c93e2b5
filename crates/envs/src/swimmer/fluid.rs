//! MuJoCo's inertia-box fluid model (MuJoCo documentation, Computation,
//! "Fluid forces", "Inertia model"), the only passive force of the swimmer.
//!
//! Each body is replaced by the uniform box with its mass and principal
//! moments `I_0, I_1, I_2`, of sides
//!
//! ```text
//! b_i = sqrt(6 (I_j + I_k - I_i) / m)       ({i, j, k} = {0, 1, 2})
//! ```
//!
//! For the swimmer's capsules `b_0 = b_1 ~ 0.171` (across) and
//! `b_2 ~ 1.136` (along the capsule). With the body's linear velocity `v`
//! at its centre of mass and angular velocity `w`, both in the box frame,
//! viscosity `beta` and density `rho`, the force and torque on the body are
//!
//! ```text
//! d      = (b_0 + b_1 + b_2) / 3                         (sphere diameter)
//! f_i    = -3 pi d beta v_i - 1/2 rho b_j b_k |v_i| v_i
//! tau_i  = -pi d^3 beta w_i - rho b_i (b_j^4 + b_k^4) / 64 |w_i| w_i
//! ```
//!
//! (Stokes drag on the equivalent sphere, then quadratic drag on the box's
//! cross sections and the moment of the quadratic drag over each face),
//! applied at the centre of mass. The wind is zero.
//!
//! In the plane: the capsule's axis is the box axis 2, the in-plane normal
//! and the world `z` are the (equal) axes 0 and 1, and the only angular
//! velocity is about `z`. The out-of-plane components are zero, so the
//! model reduces to an axial force, a normal force and a torque about `z`.

use nalgebra::Vector2;

use super::model::{DENSITY, Dofs, INERTIA, Kinematics, MASS, VISCOSITY};

/// Coefficients of the inertia-box model for the swimmer's bodies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct InertiaBox {
    /// Linear viscous coefficient `3 pi d beta`.
    linear_viscous: f64,
    /// Angular viscous coefficient `pi d^3 beta`.
    angular_viscous: f64,
    /// Quadratic drag along the capsule axis: `1/2 rho b_0 b_1`.
    axial_drag: f64,
    /// Quadratic drag across the capsule, in the plane (box axis 1):
    /// `1/2 rho b_0 b_2`.
    normal_drag: f64,
    /// Quadratic angular drag about `z`: `rho b_0 (b_1^4 + b_2^4) / 64`.
    angular_drag: f64,
}

impl InertiaBox {
    /// The model for the swimmer's capsules in its fluid (viscosity 0.1,
    /// density 4000).
    pub fn swimmer() -> Self {
        Self::new(INERTIA, MASS, VISCOSITY, DENSITY)
    }

    /// The model of a body of the given principal moments and mass in a
    /// fluid of the given viscosity and density. The body's axis 2 is taken
    /// to lie along the capsule and axis 0 along the world `z`.
    pub fn new(inertia: [f64; 3], mass: f64, viscosity: f64, density: f64) -> Self {
        // As MuJoCo: sqrt(max(mjMINVAL, I_j + I_k - I_i) / m * 6).
        let side =
            |i: usize, j: usize, k: usize| ((inertia[j] + inertia[k] - inertia[i]).max(1e-15) / mass * 6.0).sqrt();
        let b = [side(0, 1, 2), side(1, 0, 2), side(2, 0, 1)];
        let diam = (b[0] + b[1] + b[2]) / 3.0;
        let pi = std::f64::consts::PI;
        let pow4 = |x: f64| x * x * x * x;
        Self {
            linear_viscous: 3.0 * pi * diam * viscosity,
            angular_viscous: pi * diam * diam * diam * viscosity,
            axial_drag: 0.5 * density * b[0] * b[1],
            normal_drag: 0.5 * density * b[0] * b[2],
            angular_drag: density * b[0] * (pow4(b[1]) + pow4(b[2])) / 64.0,
        }
    }

    /// Add the fluid's generalised forces at joint velocities `v` (with the
    /// kinematics of the current positions) to `qfrc`.
    pub fn add_forces(&self, kin: &Kinematics, v: &Dofs, qfrc: &mut Dofs) {
        let w = [v[2], v[2] + v[3], v[2] + v[3] + v[4]];
        for b in 0..3 {
            let vel = kin.com_velocity(b, v);
            // The capsule's axis and its in-plane normal.
            let u = kin.dir[b];
            let n = Vector2::new(-u.y, u.x);
            let vu = vel.dot(&u);
            let vn = vel.dot(&n);
            let fu = -self.linear_viscous * vu - self.axial_drag * vu.abs() * vu;
            let fn_ = -self.linear_viscous * vn - self.normal_drag * vn.abs() * vn;
            let tau = -self.angular_viscous * w[b] - self.angular_drag * w[b].abs() * w[b];
            kin.apply_force(b, u * fu + n * fn_, tau, qfrc);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_of_the_capsules() {
        let fluid = InertiaBox::swimmer();
        // b_0 = b_1 = sqrt(6 I_2 / m), b_2 = sqrt(6 (2 I_0 - I_2) / m).
        let a = (6.0 * INERTIA[2] / MASS).sqrt();
        let c = (6.0 * (2.0 * INERTIA[0] - INERTIA[2]) / MASS).sqrt();
        assert!((a - 0.171155).abs() < 1e-5 && (c - 1.136248).abs() < 1e-5, "{a} {c}");
        assert!((fluid.axial_drag - 2000.0 * a * a).abs() < 1e-9);
        assert!((fluid.normal_drag - 2000.0 * a * c).abs() < 1e-9);
    }

    #[test]
    fn forces_oppose_the_motion() {
        // Power of the fluid forces is never positive.
        let fluid = InertiaBox::swimmer();
        let q = Dofs::new(0.2, -0.1, 0.5, -0.8, 1.1);
        let kin = Kinematics::new(&q);
        for v in [
            Dofs::new(1.0, 0.0, 0.0, 0.0, 0.0),
            Dofs::new(0.0, -2.0, 0.3, 0.0, 0.0),
            Dofs::new(0.4, 0.1, -1.0, 2.0, -3.0),
        ] {
            let mut f = Dofs::zeros();
            fluid.add_forces(&kin, &v, &mut f);
            let power = f.dot(&v);
            assert!(power < 0.0, "{power}");
        }
        let mut f = Dofs::zeros();
        fluid.add_forces(&kin, &Dofs::zeros(), &mut f);
        assert_eq!(f, Dofs::zeros());
    }
}
