//! `W = (L L^T)^-1` (lower triangle) from a lower Cholesky factor `L`, on one
//! thread or split over two.
//!
//! Two steps, `2 n^3 / 3` flops together: `Z = L^-1` (triangular inverse),
//! then `W = Z^T Z` (triangular product). With `L = [[L11, 0], [L21, L22]]`
//! in halves, both steps split into two independent halves of equal work:
//!
//! - `Z11 = L11^-1` and `Z22 = L22^-1`; then `Z21 = -L22^-1 (L21 Z11)`, the
//!   product split by rows and the solve by columns;
//! - `W11 = Z11^T Z11 + Z21^T Z21` on one side, `W21 = Z22^T Z21` and
//!   `W22 = Z22^T Z22` on the other.
//!
//! Each half runs faer's sequential kernels; the halves run on the rayon
//! pool (`rayon::join`), so nested use from parallel training is safe.

use faer::linalg::matmul::triangular::{BlockStructure, matmul as tri_matmul};
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Accum, MatMut, MatRef, Par};

/// Below this size the split does not pay for itself.
pub(crate) const PARALLEL_MIN: usize = 512;

/// Whether an `n x n` inverse should be split over two threads.
pub(crate) fn use_two_threads(n: usize) -> bool {
    n >= PARALLEL_MIN && rayon::current_num_threads() > 1
}

/// `z <- L^-1` (lower triangle written).
pub(crate) fn invert_lower(z: MatMut<'_, f64>, l: MatRef<'_, f64>, two: bool) {
    let n = l.nrows();
    if !two || n < 4 {
        invert_lower_triangular(z, l, Par::Seq);
        return;
    }
    let h = n / 2;
    let (l11, _, l21, l22) = l.split_at(h, h);
    let (mut z11, _, mut z21, mut z22) = z.split_at_mut(h, h);
    rayon::join(
        || invert_lower_triangular(z11.as_mut(), l11, Par::Seq),
        || invert_lower_triangular(z22.as_mut(), l22, Par::Seq),
    );
    let z11 = z11.as_ref();
    // Z21 = -(L21 Z11), by rows.
    let r = (n - h) / 2;
    {
        let (za, zb) = z21.as_mut().split_at_row_mut(r);
        let (la, lb) = l21.split_at_row(r);
        let product = |dst: MatMut<'_, f64>, src: MatRef<'_, f64>| {
            tri_matmul(
                dst,
                BlockStructure::Rectangular,
                Accum::Replace,
                src,
                BlockStructure::Rectangular,
                z11,
                BlockStructure::TriangularLower,
                -1.0,
                Par::Seq,
            )
        };
        rayon::join(|| product(za, la), || product(zb, lb));
    }
    // Z21 <- L22^-1 Z21, by columns.
    let (za, zb) = z21.split_at_col_mut(h / 2);
    rayon::join(
        || solve_lower_triangular_in_place(l22, za, Par::Seq),
        || solve_lower_triangular_in_place(l22, zb, Par::Seq),
    );
}

/// `w <- Z^T Z` (lower triangle written) for a lower-triangular `z`.
pub(crate) fn lauum_lower(w: MatMut<'_, f64>, z: MatRef<'_, f64>, two: bool) {
    let n = z.nrows();
    if !two || n < 4 {
        tri_matmul(
            w,
            BlockStructure::TriangularLower,
            Accum::Replace,
            z.transpose(),
            BlockStructure::TriangularUpper,
            z,
            BlockStructure::TriangularLower,
            1.0,
            Par::Seq,
        );
        return;
    }
    let h = n / 2;
    let (z11, _, z21, z22) = z.split_at(h, h);
    let (mut w11, _, w21, w22) = w.split_at_mut(h, h);
    rayon::join(
        || {
            tri_matmul(
                w11.as_mut(),
                BlockStructure::TriangularLower,
                Accum::Replace,
                z11.transpose(),
                BlockStructure::TriangularUpper,
                z11,
                BlockStructure::TriangularLower,
                1.0,
                Par::Seq,
            );
            tri_matmul(
                w11,
                BlockStructure::TriangularLower,
                Accum::Add,
                z21.transpose(),
                BlockStructure::Rectangular,
                z21,
                BlockStructure::Rectangular,
                1.0,
                Par::Seq,
            );
        },
        || {
            tri_matmul(
                w21,
                BlockStructure::Rectangular,
                Accum::Replace,
                z22.transpose(),
                BlockStructure::TriangularUpper,
                z21,
                BlockStructure::Rectangular,
                1.0,
                Par::Seq,
            );
            tri_matmul(
                w22,
                BlockStructure::TriangularLower,
                Accum::Replace,
                z22.transpose(),
                BlockStructure::TriangularUpper,
                z22,
                BlockStructure::TriangularLower,
                1.0,
                Par::Seq,
            );
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    #[test]
    fn split_inverse_equals_the_sequential_one() {
        for n in [5, 9, 600] {
            let a = Mat::from_fn(n, n, |i, j| {
                let d = i as f64 - j as f64;
                (-(d * d) / (0.1 * n as f64 * n as f64)).exp() + if i == j { 0.5 } else { 0.0 }
            });
            let l = a.llt(faer::Side::Lower).unwrap().L().to_owned();
            let mut out = [Mat::<f64>::zeros(n, n), Mat::<f64>::zeros(n, n)];
            for (two, w) in [false, true].into_iter().zip(out.iter_mut()) {
                let mut z = Mat::zeros(n, n);
                invert_lower(z.as_mut(), l.as_ref(), two);
                lauum_lower(w.as_mut(), z.as_ref(), two);
            }
            // And W A = I.
            let mut w = out[1].clone();
            for j in 0..n {
                for i in 0..j {
                    w[(i, j)] = w[(j, i)];
                }
            }
            let eye = &w * &a;
            for j in 0..n {
                for i in j..n {
                    let (s, p) = (out[0][(i, j)], out[1][(i, j)]);
                    assert!((s - p).abs() <= 1e-10 * s.abs().max(1.0), "n={n} ({i},{j})");
                    let e = if i == j { 1.0 } else { 0.0 };
                    assert!((eye[(i, j)] - e).abs() < 1e-8, "n={n}");
                }
            }
        }
    }
}
