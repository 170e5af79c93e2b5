//! The gradient of the GP log marginal likelihood
//! `-1/2 y^T Ky^-1 y - 1/2 log|Ky|` with respect to the SE-ARD
//! lengthscales, the signal variance and the noise variance, through the
//! tape's generic ops, against the closed form of thesis
//! eq. (2-52): `d/dtheta = 1/2 tr((alpha alpha^T - Ky^-1) dKy/dtheta)`.

use ad_core::testing::{composed_nlml, random_matrix, rng};
use ad_core::{Mat, Result, Tape, Var};
use faer::linalg::solvers::DenseSolveCore;
use rand::RngExt;

struct Problem {
    x: Mat<f64>,
    y: Mat<f64>,
    lengthscales: Vec<f64>,
    sf2: f64,
    sn2: f64,
}

fn problem(seed: u64, n: usize, d: usize) -> Problem {
    let mut r = rng(seed);
    let x = random_matrix(&mut r, n, d) * 2.0;
    let y = random_matrix(&mut r, n, 1);
    let lengthscales = (0..d).map(|_| r.random_range(0.5..2.0)).collect();
    Problem {
        x,
        y,
        lengthscales,
        sf2: r.random_range(0.5..2.0),
        sn2: r.random_range(0.01..0.2),
    }
}

/// `Ky` on the tape from the natural hyperparameters.
fn ky(t: &mut Tape, x: Var, l: Var, sf2: Var, sn2: Var, n: usize) -> Result<Var> {
    let one = t.scalar(1.0);
    let l2 = t.square(l)?;
    let inv = t.div(one, l2)?;
    let d2 = t.sqdist(x, x, Some(inv))?;
    let e = t.scale(d2, -0.5)?;
    let k = t.exp(e)?;
    let k = t.mul(k, sf2)?;
    let eye = t.constant(Mat::identity(n, n));
    let noise = t.mul(eye, sn2)?;
    t.add(k, noise)
}

/// Returns `(lml, d/dl, d/dsf2, d/dsn2)` from the tape.
fn tape_gradient(p: &Problem) -> (f64, Vec<f64>, f64, f64) {
    let n = p.x.nrows();
    let d = p.x.ncols();
    let mut t = Tape::new();
    let x = t.constant(p.x.clone());
    let y = t.constant(p.y.clone());
    let l = t.param_slice(1, d, &p.lengthscales).unwrap();
    let sf2 = t.param_scalar(p.sf2);
    let sn2 = t.param_scalar(p.sn2);
    let kyv = ky(&mut t, x, l, sf2, sn2, n).unwrap();
    let nlml = composed_nlml(&mut t, kyv, y).unwrap();
    let c = t
        .shift(nlml, -0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln())
        .unwrap();
    let lml = t.neg(c).unwrap();
    t.backward(lml).unwrap();
    let mut gl = vec![0.0; d];
    t.grad_into(l, &mut gl).unwrap();
    (
        t.scalar_value(lml).unwrap(),
        gl,
        t.grad(sf2).unwrap()[(0, 0)],
        t.grad(sn2).unwrap()[(0, 0)],
    )
}

/// Thesis eq. (2-52), with an explicit inverse (fine in a test).
fn closed_form(p: &Problem) -> (f64, Vec<f64>, f64, f64) {
    let (n, d) = (p.x.nrows(), p.x.ncols());
    let kf = Mat::from_fn(n, n, |i, j| {
        let s: f64 = (0..d)
            .map(|k| ((p.x[(i, k)] - p.x[(j, k)]) / p.lengthscales[k]).powi(2))
            .sum();
        p.sf2 * (-0.5 * s).exp()
    });
    let kyv = &kf + Mat::<f64>::identity(n, n) * p.sn2;
    let llt = kyv.llt(faer::Side::Lower).expect("SPD");
    let inv = llt.inverse();
    let alpha = &inv * &p.y;
    let logdet: f64 = 2.0 * (0..n).map(|i| llt.L()[(i, i)].ln()).sum::<f64>();
    let lml = -0.5 * (p.y.transpose() * &alpha)[(0, 0)] - 0.5 * logdet;
    let w = &alpha * alpha.transpose() - &inv; // alpha alpha^T - Ky^-1
    let half_tr = |dk: &Mat<f64>| {
        0.5 * (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .map(|(i, j)| w[(i, j)] * dk[(j, i)])
            .sum::<f64>()
    };
    let gl = (0..d)
        .map(|k| {
            let lk = p.lengthscales[k];
            let dk = Mat::from_fn(n, n, |i, j| {
                kf[(i, j)] * (p.x[(i, k)] - p.x[(j, k)]).powi(2) / lk.powi(3)
            });
            half_tr(&dk)
        })
        .collect();
    let gsf2 = half_tr(&(&kf * (1.0 / p.sf2)));
    let gsn2 = half_tr(&Mat::<f64>::identity(n, n));
    (lml, gl, gsf2, gsn2)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

#[test]
fn lml_gradient_matches_thesis_eq_2_52() {
    for (seed, n, d) in [(1, 15, 3), (2, 40, 1), (3, 25, 5), (4, 60, 3)] {
        let p = problem(seed, n, d);
        let (lml, gl, gsf2, gsn2) = closed_form(&p);
        let (tl, tgl, tsf2, tsn2) = tape_gradient(&p);
        assert!(rel(tl, lml) < 1e-10, "lml {tl} vs {lml}");
        for k in 0..d {
            assert!(rel(tgl[k], gl[k]) < 1e-8, "dl[{k}] {} vs {}", tgl[k], gl[k]);
        }
        assert!(rel(tsf2, gsf2) < 1e-8, "dsf2 {tsf2} vs {gsf2}");
        assert!(rel(tsn2, gsn2) < 1e-8, "dsn2 {tsn2} vs {gsn2}");
    }
}
