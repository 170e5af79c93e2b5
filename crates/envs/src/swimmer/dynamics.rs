//! Forward dynamics (`qacc` of a state and a control) and MuJoCo's RK4
//! integrator.

use super::fluid::InertiaBox;
use super::limits::{LimitRow, SoftLimits, constrained_acceleration};
use super::model::{GEAR, Kinematics, NQ, NU, cholesky, cholesky_solve};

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
    pub fn acceleration(&self, q: &[f64; NQ], v: &[f64; NQ], ctrl: &[f64; NU]) -> ([f64; NQ], bool) {
        let kin = Kinematics::new(q);
        let m = kin.mass_matrix();
        let bias = kin.bias(v);
        let mut qfrc = [0.0; NQ];
        self.fluid.add_forces(&kin, v, &mut qfrc);
        for i in 0..NQ {
            qfrc[i] -= bias[i];
        }
        qfrc[3] += GEAR * ctrl[0];
        qfrc[4] += GEAR * ctrl[1];
        let Some(l) = cholesky(&m) else {
            return ([f64::NAN; NQ], false);
        };
        let a0 = cholesky_solve(&l, &qfrc);
        let mut rows = [LimitRow {
            dof: 0,
            sign: 0.0,
            aref: 0.0,
            d: 0.0,
        }; 4];
        let n = self.limits.active_rows(q, v, &mut rows);
        if n == 0 {
            (a0, false)
        } else {
            (constrained_acceleration(&m, &qfrc, &a0, &rows[..n]), true)
        }
    }

    /// One `mjINT_RK4` step of size `h` from `(q, v)`, in MuJoCo's order of
    /// operations (`mj_RK4`: stage states `X_i = X_0 + h sum_j A_ij F_j`,
    /// then `qvel += h sum_j B_j qacc_j`, `qpos += h sum_j B_j qvel_j`).
    /// Returns whether a limit was active at any stage.
    pub fn rk4_step(&self, q: &mut [f64; NQ], v: &mut [f64; NQ], ctrl: &[f64; NU], h: f64) -> bool {
        let (q0, v0) = (*q, *v);
        // F_i = (qvel_i, qacc_i).
        let mut fq = [[0.0; NQ]; 4];
        let mut fv = [[0.0; NQ]; 4];
        let (a, mut limited) = self.acceleration(&q0, &v0, ctrl);
        fq[0] = v0;
        fv[0] = a;
        for i in 1..4 {
            let mut dq = [0.0; NQ];
            let mut dv = [0.0; NQ];
            for j in 0..i {
                let c = RK4_A[i - 1][j];
                for k in 0..NQ {
                    dq[k] += c * fq[j][k];
                    dv[k] += c * fv[j][k];
                }
            }
            let qi: [f64; NQ] = std::array::from_fn(|k| q0[k] + h * dq[k]);
            let vi: [f64; NQ] = std::array::from_fn(|k| v0[k] + h * dv[k]);
            let (a, l) = self.acceleration(&qi, &vi, ctrl);
            limited |= l;
            fq[i] = vi;
            fv[i] = a;
        }
        let mut dq = [0.0; NQ];
        let mut dv = [0.0; NQ];
        for j in 0..4 {
            for k in 0..NQ {
                dq[k] += RK4_B[j] * fq[j][k];
                dv[k] += RK4_B[j] * fv[j][k];
            }
        }
        for k in 0..NQ {
            v[k] = v0[k] + h * dv[k];
            q[k] = q0[k] + h * dq[k];
        }
        limited
    }
}
