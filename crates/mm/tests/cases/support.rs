//! Shared test helpers: reading the reference files, relative errors, a
//! Box-Muller normal sampler and random models and policies.
#![allow(dead_code)]

use ad_core::Mat;
use faer::MatRef;
use rand::{Rng, RngExt};
use serde_json::Value;

/// The directory of the GPflow PILCO reference files.
pub const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../testdata/pilco_gpflow/");

/// The `cases` of a reference file.
pub fn cases(file: &str) -> Vec<Value> {
    let path = format!("{REFERENCE}{file}");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let v: Value = serde_json::from_str(&text).expect("valid JSON");
    v["cases"].as_array().expect("a list of cases").clone()
}

/// A number.
pub fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// A flat list of numbers.
pub fn vector(v: &Value) -> Vec<f64> {
    v.as_array().expect("a list").iter().map(num).collect()
}

/// A matrix from a nested list (rows); a flat list is one row.
pub fn mat(v: &Value) -> Mat<f64> {
    let rows = v.as_array().expect("a list");
    if rows.first().is_some_and(|r| r.is_number()) {
        let r = vector(v);
        return Mat::from_fn(1, r.len(), |_, j| r[j]);
    }
    let data: Vec<Vec<f64>> = rows.iter().map(vector).collect();
    let c = data.first().map_or(0, |r| r.len());
    Mat::from_fn(data.len(), c, |i, j| data[i][j])
}

/// The two relative errors of `a` against a reference `b`: normwise
/// `max_ij |a - b| / max_ij |b|` (the one the parity tests assert), and
/// elementwise `max_ij |a - b| / max(|b_ij|, 1e-12 max |b|)` (reported).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RelErr {
    /// Normwise.
    pub norm: f64,
    /// Elementwise.
    pub elem: f64,
}

impl RelErr {
    /// The larger of two errors, component by component.
    pub fn max(self, o: Self) -> Self {
        Self {
            norm: self.norm.max(o.norm),
            elem: self.elem.max(o.elem),
        }
    }
}

impl std::fmt::Display for RelErr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.1e} ({:.1e} elementwise)", self.norm, self.elem)
    }
}

/// Both relative errors of `a` against `b` (see [`RelErr`]).
pub fn rel_errs(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> RelErr {
    assert_eq!((a.nrows(), a.ncols()), (b.nrows(), b.ncols()), "shapes differ");
    let mut scale = 0.0f64;
    let mut diff = 0.0f64;
    for i in 0..b.nrows() {
        for j in 0..b.ncols() {
            scale = scale.max(b[(i, j)].abs());
            diff = diff.max((a[(i, j)] - b[(i, j)]).abs());
        }
    }
    let floor = (1e-12 * scale).max(1e-300);
    let mut elem = 0.0f64;
    for i in 0..b.nrows() {
        for j in 0..b.ncols() {
            elem = elem.max((a[(i, j)] - b[(i, j)]).abs() / b[(i, j)].abs().max(floor));
        }
    }
    RelErr {
        norm: diff / scale.max(1e-300),
        elem,
    }
}

/// The elementwise relative error of `a` against `b` ([`RelErr::elem`]).
pub fn rel_err(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
    rel_errs(a, b).elem
}

/// Both relative errors of two scalars (they coincide).
pub fn rel_errs_scalar(a: f64, b: f64) -> RelErr {
    let e = rel_err_scalar(a, b);
    RelErr { norm: e, elem: e }
}

/// Relative error of two scalars.
pub fn rel_err_scalar(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// One standard normal draw (Box-Muller, the cosine half).
pub fn normal(r: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - r.random_range(0.0..1.0);
    let u2: f64 = r.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A uniform draw in `[lo, hi)`.
pub fn uniform(r: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    r.random_range(lo..hi)
}

/// `n` draws of `N(m, S)`, one a row.
pub fn mvn_samples(r: &mut impl Rng, m: MatRef<'_, f64>, s: MatRef<'_, f64>, n: usize) -> Mat<f64> {
    let d = m.ncols();
    let l = s.llt(faer::Side::Lower).expect("SPD covariance").L().to_owned();
    let mut z = vec![0.0; d];
    let mut out = Mat::<f64>::zeros(n, d);
    for i in 0..n {
        for zj in z.iter_mut() {
            *zj = normal(r);
        }
        for a in 0..d {
            let mut v = m[(0, a)];
            for b in 0..=a {
                v += l[(a, b)] * z[b];
            }
            out[(i, a)] = v;
        }
    }
    out
}

/// A random SE-GP model of `d` outputs on `e` inputs from `n` points of a
/// smooth function with a little noise; hyperparameters drawn in
/// moderate ranges.
pub fn random_model(r: &mut impl Rng, n: usize, e: usize, d: usize) -> mm::SeGpModel {
    let x = Mat::from_fn(n, e, |_, _| uniform(r, -2.0, 2.0));
    let w = Mat::from_fn(e, d, |_, _| uniform(r, -1.0, 1.0));
    let y = Mat::from_fn(n, d, |i, a| {
        let s: f64 = (0..e).map(|k| x[(i, k)] * w[(k, a)]).sum();
        0.5 * s.sin() + 0.05 * normal(r)
    });
    let ls = Mat::from_fn(d, e, |_, _| uniform(r, 0.6, 2.0));
    let sf2: Vec<f64> = (0..d).map(|_| uniform(r, 0.1, 1.0)).collect();
    let sn2: Vec<f64> = (0..d).map(|_| uniform(r, 1e-3, 1e-2)).collect();
    mm::SeGpModel::new(x.as_ref(), y.as_ref(), ls.as_ref(), &sf2, &sn2).expect("a valid random model")
}

/// A random RBF policy (`nb` centres in `d` dimensions, `f` controls) with
/// the given squashing and pseudo-targets.
pub fn random_rbf(r: &mut impl Rng, nb: usize, d: usize, f: usize, squash: policies::Squash) -> policies::RbfPolicy {
    let centres = Mat::from_fn(nb, d, |_, _| uniform(r, -1.5, 1.5));
    let targets = Mat::from_fn(nb, f, |_, _| 0.5 * normal(r));
    let ls = Mat::from_fn(f, d, |_, _| uniform(r, 0.7, 2.0));
    let options = policies::RbfOptions {
        squash,
        ..policies::RbfOptions::default()
    };
    policies::RbfPolicy::new(centres, targets, ls.as_ref(), vec![1.0; f], options).expect("a valid random policy")
}

/// A random covariance `B B^T / k + load I` scaled by `scale`.
pub fn random_cov(r: &mut impl Rng, k: usize, scale: f64, load: f64) -> Mat<f64> {
    let b = Mat::from_fn(k, k, |_, _| uniform(r, -1.0, 1.0));
    let mut s = &b * b.transpose() * (scale / k as f64);
    for i in 0..k {
        s[(i, i)] += load;
    }
    ad_core::linalg::symmetrize_in_place(s.as_mut());
    s
}

/// Maps an `mm` result into the `ad-core` result `check_vjp` wants.
pub fn ad<T>(r: mm::Result<T>) -> ad_core::Result<T> {
    r.map_err(|e| match e {
        mm::MmError::Ad(a) => a,
        other => panic!("unexpected mm error in a gradient check: {other}"),
    })
}
