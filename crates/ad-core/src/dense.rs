//! Column-slice loops for the elementwise kernels: faer stores matrices
//! column by column, so walking contiguous column slices avoids a bounds
//! check and a stride multiply per entry and lets the compiler vectorise.

use faer::Mat;

/// `out = f(x)` entrywise; `out` and `x` have the same shape.
#[inline]
pub(crate) fn map_into(out: &mut Mat<f64>, x: &Mat<f64>, f: impl Fn(f64) -> f64) {
    for j in 0..x.ncols() {
        let (o, xs) = (out.col_as_slice_mut(j), x.col_as_slice(j));
        for (o, &x) in o.iter_mut().zip(xs) {
            *o = f(x);
        }
    }
}

/// `out = f(a, b)` entrywise for equal shapes.
#[inline]
pub(crate) fn zip_into(out: &mut Mat<f64>, a: &Mat<f64>, b: &Mat<f64>, f: impl Fn(f64, f64) -> f64) {
    for j in 0..a.ncols() {
        let (o, a, b) = (out.col_as_slice_mut(j), a.col_as_slice(j), b.col_as_slice(j));
        for ((o, &a), &b) in o.iter_mut().zip(a).zip(b) {
            *o = f(a, b);
        }
    }
}

/// `acc += f(g, x)` entrywise for equal shapes; `acc = f(g, x)` when `fresh`
/// (a gradient slot touched for the first time holds garbage, and writing it
/// directly saves the pass that would zero it).
#[inline]
pub(crate) fn acc_zip(acc: &mut Mat<f64>, fresh: bool, g: &Mat<f64>, x: &Mat<f64>, f: impl Fn(f64, f64) -> f64) {
    if fresh {
        return zip_into(acc, g, x, f);
    }
    for j in 0..g.ncols() {
        let (o, g, x) = (acc.col_as_slice_mut(j), g.col_as_slice(j), x.col_as_slice(j));
        for ((o, &g), &x) in o.iter_mut().zip(g).zip(x) {
            *o += f(g, x);
        }
    }
}

/// `acc += f(g, x, y)` entrywise for equal shapes (`=` when `fresh`).
#[inline]
pub(crate) fn acc_zip3(
    acc: &mut Mat<f64>,
    fresh: bool,
    g: &Mat<f64>,
    x: &Mat<f64>,
    y: &Mat<f64>,
    f: impl Fn(f64, f64, f64) -> f64,
) {
    if fresh {
        for j in 0..g.ncols() {
            let (o, g, x, y) = (
                acc.col_as_slice_mut(j),
                g.col_as_slice(j),
                x.col_as_slice(j),
                y.col_as_slice(j),
            );
            for (((o, &g), &x), &y) in o.iter_mut().zip(g).zip(x).zip(y) {
                *o = f(g, x, y);
            }
        }
        return;
    }
    for j in 0..g.ncols() {
        let (o, g, x, y) = (
            acc.col_as_slice_mut(j),
            g.col_as_slice(j),
            x.col_as_slice(j),
            y.col_as_slice(j),
        );
        for (((o, &g), &x), &y) in o.iter_mut().zip(g).zip(x).zip(y) {
            *o += f(g, x, y);
        }
    }
}

/// `acc += c * g` entrywise for equal shapes (`=` when `fresh`).
#[inline]
pub(crate) fn acc_scaled(acc: &mut Mat<f64>, fresh: bool, g: &Mat<f64>, c: f64) {
    if fresh && c == 1.0 {
        return acc.copy_from(g);
    }
    if fresh {
        return map_into(acc, g, |g| c * g);
    }
    for j in 0..g.ncols() {
        let (o, g) = (acc.col_as_slice_mut(j), g.col_as_slice(j));
        for (o, &g) in o.iter_mut().zip(g) {
            *o += c * g;
        }
    }
}

/// Sum of `f(a, b)` over all entries of two equal shapes.
#[inline]
pub(crate) fn sum_zip(a: &Mat<f64>, b: &Mat<f64>, f: impl Fn(f64, f64) -> f64) -> f64 {
    let mut s = 0.0;
    for j in 0..a.ncols() {
        for (&a, &b) in a.col_as_slice(j).iter().zip(b.col_as_slice(j)) {
            s += f(a, b);
        }
    }
    s
}

/// Sum of all entries.
#[inline]
pub(crate) fn sum(a: &Mat<f64>) -> f64 {
    (0..a.ncols()).map(|j| a.col_as_slice(j).iter().sum::<f64>()).sum()
}
