//! Forward dynamics (`qacc` of a state and a control) and MuJoCo's RK4
//! integrator.

use super::fluid::InertiaBox;
use super::limits::{LimitRow, SoftLimits, constrained_acceleration};
use super::model::{Dofs, GEAR, Kinematics, NU, NotPositiveDefinite, cholesky};

/// MuJoCo's Butcher tableau for `mjINT_RK4` (classical RK4):
/// stage `i` evaluates at `X0 + h sum_j A[i-1][j] F_j`.
const RK4_A: [[f64; 3]; 3] = [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]];

/// Weights of the four stages.
const RK4_B: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];

/// Everything that maps a state and a control to an acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Dynamics {
    fluid: InertiaBox,
    limits: SoftLimits,
}

impl Dynamics {
    /// The compiled swimmer.
    pub fn swimmer() -> Self {
        Self {
            fluid: InertiaBox::swimmer(),
            limits: SoftLimits::mujoco_default(),
        }
    }

    /// `qacc` at positions `q`, velocities `v` and controls `ctrl` (already
    /// clipped to the control range), and whether a joint limit was active.
    ///
    /// `qfrc_smooth = gear * ctrl + qfrc_fluid - c(q, v)`, then the
    /// constrained solve of [`limits`](super::limits).
    pub fn acceleration(&self, q: &Dofs, v: &Dofs, ctrl: &[f64; NU]) -> Result<(Dofs, bool), NotPositiveDefinite> {
        let kin = Kinematics::new(q);
        let m = kin.mass_matrix();
        let mut qfrc = Dofs::zeros();
        self.fluid.add_forces(&kin, v, &mut qfrc);
        qfrc -= kin.bias(v);
        qfrc[3] += GEAR * ctrl[0];
        qfrc[4] += GEAR * ctrl[1];
        let a0 = cholesky(&m, "mass matrix")?.solve(&qfrc);
        let mut rows = [LimitRow {
            dof: 0,
            sign: 0.0,
            aref: 0.0,
            d: 0.0,
        }; 4];
        let n = self.limits.active_rows(q, v, &mut rows)?;
        if n == 0 {
            Ok((a0, false))
        } else {
            Ok((constrained_acceleration(&m, &qfrc, &a0, &rows[..n])?, true))
        }
    }

    /// One `mjINT_RK4` step of size `h` from `(q, v)`, in MuJoCo's order of
    /// operations (`mj_RK4`: stage states `X_i = X_0 + h sum_j A_ij F_j`,
    /// then `qvel += h sum_j B_j qacc_j`, `qpos += h sum_j B_j qvel_j`).
    /// Returns whether a limit was active at any stage; on an error `(q, v)`
    /// are left as they were.
    pub fn rk4_step(&self, q: &mut Dofs, v: &mut Dofs, ctrl: &[f64; NU], h: f64) -> Result<bool, NotPositiveDefinite> {
        let (q0, v0) = (*q, *v);
        // F_i = (qvel_i, qacc_i).
        let mut fq = [Dofs::zeros(); 4];
        let mut fv = [Dofs::zeros(); 4];
        let (a, mut limited) = self.acceleration(&q0, &v0, ctrl)?;
        fq[0] = v0;
        fv[0] = a;
        for i in 1..4 {
            let mut dq = Dofs::zeros();
            let mut dv = Dofs::zeros();
            for j in 0..i {
                let c = RK4_A[i - 1][j];
                dq += fq[j] * c;
                dv += fv[j] * c;
            }
            let qi = q0 + dq * h;
            let vi = v0 + dv * h;
            let (a, l) = self.acceleration(&qi, &vi, ctrl)?;
            limited |= l;
            fq[i] = vi;
            fv[i] = a;
        }
        let mut dq = Dofs::zeros();
        let mut dv = Dofs::zeros();
        for j in 0..4 {
            dq += fq[j] * RK4_B[j];
            dv += fv[j] * RK4_B[j];
        }
        *v = v0 + dv * h;
        *q = q0 + dq * h;
        Ok(limited)
    }
}
