//! The fused Gaussian expectation of an exponential of a quadratic, the one
//! node behind every expected reward (maths.md section 7).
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
//! `B` with partial pivoting, `O(k^3)` on the `k` dimensions the components touch) and the node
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

use ad_core::linalg::Scratch;
use ad_core::{AdError, CustomBackward, CustomOp, Mat, Tape, Var};
use faer::dyn_stack::StackReq;
use faer::linalg::lu::partial_pivoting::{factor, solve};
use faer::{MatRef, Par};

use crate::error::Result;

/// One quadratic component `(W, t)` restricted to nothing: full `D x D`.
pub(crate) struct Component<'a> {
    pub(crate) weight: MatRef<'a, f64>,
    pub(crate) target: &'a [f64],
}

/// The node saves `d value / d m` (`1 x D`) and `d value / d S` (`D x D`).
struct GaussExpOp;

impl CustomOp for GaussExpOp {
    fn name(&self) -> &'static str {
        "expected_exponential_reward"
    }

    fn backward(&self, ctx: &mut CustomBackward<'_>, saved: &mut [Mat<f64>]) -> ad_core::Result<()> {
        let [grad_m, grad_s] = saved else {
            return Err(AdError::LengthMismatch {
                what: "saved gradients of the expected reward",
                expected: 2,
                got: saved.len(),
            });
        };
        let s = ctx.grad_output()[(0, 0)];
        if let Some(mut gm) = ctx.grad(0) {
            for j in 0..gm.ncols() {
                gm[(0, j)] += s * grad_m[(0, j)];
            }
        }
        if let Some(mut gs) = ctx.grad(1) {
            for j in 0..gs.ncols() {
                for i in 0..gs.nrows() {
                    gs[(i, j)] += s * grad_s[(i, j)];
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
    tape.custom(GaussExpOp, [mean, cov], |f| {
        let needs_grad = f.inputs().any_requires_grad();
        let (value, grad_m, grad_s) = evaluate(f.input(0), f.input(1), comps, linear, needs_grad, f.scratch())?;
        if needs_grad {
            f.save(grad_m);
            f.save(grad_s);
        }
        let mut out = f.take(1, 1);
        out[(0, 0)] = value;
        Ok(out)
    })
}

/// Workspace of the LU of `B` (`k x k`, partial pivoting, faer) and of its
/// transpose solves with up to `k` right-hand sides: the two permutation
/// arrays, then faer's own.
fn lu_scratch(k: usize) -> StackReq {
    StackReq::all_of(&[
        StackReq::new::<usize>(k),
        StackReq::new::<usize>(k),
        StackReq::any_of(&[
            factor::lu_in_place_scratch::<usize, f64>(k, k, Par::Seq, Default::default()),
            solve::solve_transpose_in_place_scratch::<usize, f64>(k, k.max(2), Par::Seq),
        ]),
    ])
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
    scratch: &mut Scratch,
) -> Result<(f64, Mat<f64>, Mat<f64>)> {
    // The `k x k` algebra on plain row-major buffers (`k` is a handful of
    // dimensions), faer matrices only where the LU needs them: a call makes
    // a few small allocations instead of one per intermediate product.
    let d = m_full.ncols();
    let idx = active_dims(d, comps, linear);
    let k = idx.len();
    let m: Vec<f64> = idx.iter().map(|&i| m_full[(0, i)]).collect();
    let mut s = vec![0.0; k * k];
    for i in 0..k {
        for j in 0..k {
            s[i * k + j] = 0.5 * (s_full[(idx[i], idx[j])] + s_full[(idx[j], idx[i])]);
        }
    }
    let mut a = vec![0.0; k * k];
    let mut b = vec![0.0; k];
    let mut c0 = 0.0;
    for c in comps {
        for i in 0..k {
            // (W t)_i with the symmetric part of W.
            let mut wt = 0.0;
            for j in 0..k {
                let w = 0.5 * (c.weight[(idx[i], idx[j])] + c.weight[(idx[j], idx[i])]);
                a[i * k + j] += w;
                wt += w * c.target[idx[j]];
            }
            b[i] += wt;
            c0 += c.target[idx[i]] * wt;
        }
    }
    let row_dot = |x: &[f64], i: usize, y: &[f64]| -> f64 { (0..k).map(|l| x[i * k + l] * y[l]).sum() };
    let mut lu = Mat::from_fn(k, k, |i, j| {
        let sa: f64 = (0..k).map(|l| s[i * k + l] * a[l * k + j]).sum();
        if i == j { 1.0 + sa } else { sa }
    });
    let stack = scratch.stack(lu_scratch(k));
    let (mut perm_fwd, stack) = stack.make_with(k, |_| 0usize);
    let (mut perm_inv, stack) = stack.make_with(k, |_| 0usize);
    let (info, perm) = factor::lu_in_place(
        lu.as_mut(),
        &mut perm_fwd,
        &mut perm_inv,
        Par::Seq,
        stack,
        Default::default(),
    );
    let sign = if info.transposition_count % 2 == 0 { 1.0 } else { -1.0 };
    let det = (0..k).fold(sign, |d, i| d * lu[(i, i)]);
    if !(det > 0.0 && det.is_finite()) {
        return Err(AdError::NonFinite {
            op: "expected_exponential_reward",
            what: "|I + S W|^-1/2 (the determinant is not positive: is S positive semi-definite?)",
        }
        .into());
    }
    // g = b - A m, and one solve B^T [v | w] = [g | a] (w only with the
    // linear factor).
    let g: Vec<f64> = (0..k).map(|i| b[i] - row_dot(&a, i, &m)).collect();
    let mut rhs = Mat::from_fn(k, if linear.is_some() { 2 } else { 1 }, |i, c| {
        if c == 0 {
            g[i]
        } else {
            linear.map_or(0.0, |(av, _)| av[idx[i]])
        }
    });
    solve::solve_transpose_in_place(lu.as_ref(), lu.as_ref(), perm, rhs.as_mut(), Par::Seq, stack);
    let v: Vec<f64> = (0..k).map(|i| rhs[(i, 0)]).collect();
    let sv: Vec<f64> = (0..k).map(|i| row_dot(&s, i, &v)).collect();
    let g_sv: f64 = (0..k).map(|i| g[i] * sv[i]).sum();
    let mam: f64 = (0..k).map(|i| m[i] * row_dot(&a, i, &m)).sum();
    let bm: f64 = (0..k).map(|i| b[i] * m[i]).sum();
    let quad = 0.5 * g_sv - 0.5 * (mam - 2.0 * bm + c0);
    let e0 = det.powf(-0.5) * quad.exp();
    let (h, w) = match linear {
        Some((av, c)) => {
            let h = (0..k).map(|i| av[idx[i]] * (m[i] + sv[i])).sum::<f64>() + c;
            (h, Some((0..k).map(|i| rhs[(i, 1)]).collect::<Vec<f64>>()))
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
        let mut bta = Mat::from_fn(k, k, |i, j| a[i * k + j]);
        solve::solve_transpose_in_place(lu.as_ref(), lu.as_ref(), perm, bta.as_mut(), Par::Seq, stack);
        for i in 0..k {
            let mut gm = h * v[i];
            if let Some(w) = &w {
                gm += w[i];
            }
            grad_m[(0, idx[i])] = e0 * gm;
            for j in 0..k {
                let ab = 0.5 * (bta[(i, j)] + bta[(j, i)]);
                let mut gs = h * 0.5 * (v[i] * v[j] - ab);
                if let Some(w) = &w {
                    gs += 0.5 * (w[i] * v[j] + v[i] * w[j]);
                }
                grad_s[(idx[i], idx[j])] = e0 * gs;
            }
        }
    }
    Ok((value, grad_m, grad_s))
}
