//! The fused Gaussian expectation of an exponential of a quadratic, the one
//! node behind every expected reward (SPEC section 7).
//!
//! For `x ~ N(m, S)` and components `(W_k, t_k)` (symmetric PSD `W_k`):
//!
//! ```text
//! q(x) = -1/2 sum_k (x - t_k)^T W_k (x - t_k)
//! A = sum_k W_k,  b = sum_k W_k t_k,  c0 = sum_k t_k^T W_k t_k
//! B = I + S A,    g = b - A m,        v = B^-T g
//! E0 = E[exp q(x)] = |B|^-1/2 exp( 1/2 g^T S v - 1/2 (m^T A m - 2 b^T m + c0) )
//! ```
//!
//! With one component this is `E[r] = |I + S W|^-1/2 exp(-1/2 (m - t)^T W
//! (I + S W)^-1 (m - t))`; with the component twice it is `E[r^2]`
//! (`W -> 2W`); with two different components it is `E[r_j r_k]`. An
//! optional linear factor gives `E[(a^T x + c) exp q(x)] = E0 h` with
//! `h = a^T (m + S v) + c` (the tilted mean is `m + S v`).
//!
//! Value and gradient are computed together in the forward pass (one LU of
//! `B`, `O(k^3)` on the `k` dimensions the components touch) and the node
//! stores the gradient; the backward pass only scales it:
//!
//! ```text
//! dE0/dm = E0 v
//! dE0/dS = E0/2 (v v^T - A B^-1)            (A B^-1 = (B^-T A)^T is symmetric)
//! w = B^-T a,  dh/dm = w,  dh/dS = sym(w v^T)
//! dE/dm = E0 (h v + w),    dE/dS = h dE0/dS + E0 sym(w v^T)
//! ```
//!
//! Only the symmetric part of `S` is read, so the gradient with respect to
//! `S` is symmetric and exact along any perturbation.

use ad_core::linalg::SmallLu;
use ad_core::{AdError, CustomOp, Mat, Tape, Var};
use faer::{MatMut, MatRef};

use crate::error::Result;

/// One quadratic component `(W, t)` restricted to nothing: full `D x D`.
pub(crate) struct Component<'a> {
    pub(crate) weight: MatRef<'a, f64>,
    pub(crate) target: &'a [f64],
}

struct GaussExpOp {
    /// `d value / d m`, `1 x D`.
    grad_m: Mat<f64>,
    /// `d value / d S`, `D x D`.
    grad_s: Mat<f64>,
}

impl CustomOp for GaussExpOp {
    fn name(&self) -> &'static str {
        "expected_exponential_reward"
    }

    fn backward(
        &self,
        _inputs: &[MatRef<'_, f64>],
        _output: MatRef<'_, f64>,
        g: MatRef<'_, f64>,
        grads: &mut [Option<MatMut<'_, f64>>],
    ) -> ad_core::Result<()> {
        let s = g[(0, 0)];
        if let Some(gm) = grads[0].as_mut() {
            for j in 0..gm.ncols() {
                gm[(0, j)] += s * self.grad_m[(0, j)];
            }
        }
        if let Some(gs) = grads[1].as_mut() {
            for j in 0..gs.ncols() {
                for i in 0..gs.nrows() {
                    gs[(i, j)] += s * self.grad_s[(i, j)];
                }
            }
        }
        Ok(())
    }
}

/// `E[(a^T x + c) exp q(x)]` (or `E[exp q(x)]` without `linear`) under
/// `N(mean, cov)`, one node (module docs).
pub(crate) fn gauss_exp(
    tape: &mut Tape,
    mean: Var,
    cov: Var,
    comps: &[Component<'_>],
    linear: Option<(&[f64], f64)>,
) -> Result<Var> {
    let needs_grad = tape.requires_grad(mean)? || tape.requires_grad(cov)?;
    let (value, grad_m, grad_s) = {
        let (m, s) = (tape.value(mean)?, tape.value(cov)?);
        evaluate(m, s, comps, linear, needs_grad)?
    };
    let mut out = Mat::<f64>::zeros(1, 1);
    out[(0, 0)] = value;
    Ok(tape.custom(&[mean, cov], out, Box::new(GaussExpOp { grad_m, grad_s }))?)
}

/// The dimensions any component or the linear factor touches.
fn active_dims(d: usize, comps: &[Component<'_>], linear: Option<(&[f64], f64)>) -> Vec<usize> {
    (0..d)
        .filter(|&i| {
            comps
                .iter()
                .any(|c| (0..d).any(|j| c.weight[(i, j)] != 0.0 || c.weight[(j, i)] != 0.0))
                || linear.is_some_and(|(a, _)| a[i] != 0.0)
        })
        .collect()
}

/// Value, `d/dm` and `d/dS` (zeros when `needs_grad` is false).
fn evaluate(
    m_full: MatRef<'_, f64>,
    s_full: MatRef<'_, f64>,
    comps: &[Component<'_>],
    linear: Option<(&[f64], f64)>,
    needs_grad: bool,
) -> Result<(f64, Mat<f64>, Mat<f64>)> {
    let d = m_full.ncols();
    let idx = active_dims(d, comps, linear);
    let k = idx.len();
    // Restrict everything to the active dimensions.
    let m = Mat::from_fn(k, 1, |i, _| m_full[(0, idx[i])]);
    let s = Mat::from_fn(k, k, |i, j| 0.5 * (s_full[(idx[i], idx[j])] + s_full[(idx[j], idx[i])]));
    let mut a = Mat::<f64>::zeros(k, k);
    let mut b = Mat::<f64>::zeros(k, 1);
    let mut c0 = 0.0;
    for c in comps {
        let w = Mat::from_fn(k, k, |i, j| {
            0.5 * (c.weight[(idx[i], idx[j])] + c.weight[(idx[j], idx[i])])
        });
        let t = Mat::from_fn(k, 1, |i, _| c.target[idx[i]]);
        let wt = &w * &t;
        a += &w;
        b += &wt;
        c0 += (t.transpose() * &wt)[(0, 0)];
    }
    let bmat = Mat::<f64>::identity(k, k) + &s * &a;
    let lu = SmallLu::new(bmat.as_ref());
    let det = lu.det();
    if !(det > 0.0 && det.is_finite()) {
        return Err(AdError::NonFinite {
            op: "expected_exponential_reward",
            what: "|I + S W|^-1/2 (the determinant is not positive: is S positive semi-definite?)",
        }
        .into());
    }
    let g = &b - &a * &m;
    let mut v = g.clone();
    lu.solve_transpose_in_place(&mut v)?;
    let sv = &s * &v;
    let quad = 0.5 * (g.transpose() * &sv)[(0, 0)]
        - 0.5 * ((m.transpose() * &a * &m)[(0, 0)] - 2.0 * (b.transpose() * &m)[(0, 0)] + c0);
    let e0 = det.powf(-0.5) * quad.exp();
    let (h, w) = match linear {
        Some((av, c)) => {
            let acol = Mat::from_fn(k, 1, |i, _| av[idx[i]]);
            let h = (acol.transpose() * (&m + &sv))[(0, 0)] + c;
            let mut w = acol;
            lu.solve_transpose_in_place(&mut w)?;
            (h, Some(w))
        }
        None => (1.0, None),
    };
    let value = e0 * h;
    if !value.is_finite() {
        return Err(AdError::NonFinite {
            op: "expected_exponential_reward",
            what: "the expected reward",
        }
        .into());
    }
    let mut grad_m = Mat::<f64>::zeros(1, d);
    let mut grad_s = Mat::<f64>::zeros(d, d);
    if needs_grad {
        // B^-T A, whose transpose is A B^-1.
        let mut bta = a.clone();
        lu.solve_transpose_in_place(&mut bta)?;
        for i in 0..k {
            let mut gm = h * v[(i, 0)];
            if let Some(w) = &w {
                gm += w[(i, 0)];
            }
            grad_m[(0, idx[i])] = e0 * gm;
            for j in 0..k {
                let ab = 0.5 * (bta[(i, j)] + bta[(j, i)]);
                let mut gs = h * 0.5 * (v[(i, 0)] * v[(j, 0)] - ab);
                if let Some(w) = &w {
                    gs += 0.5 * (w[(i, 0)] * v[(j, 0)] + v[(i, 0)] * w[(j, 0)]);
                }
                grad_s[(idx[i], idx[j])] = e0 * gs;
            }
        }
    }
    Ok((value, grad_m, grad_s))
}
