//! Stage timings of the fused marginal likelihood (a profiling aid).
//! `cargo run --release -p ad-core --example profile_nlml -- 1000`
use std::time::Instant;

use ad_core::Tape;
use ad_core::testing::{random_matrix, rng};

fn main() -> Result<(), ad_core::AdError> {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let mut r = rng(1);
    let x = random_matrix(&mut r, n, 3) * 3.0;
    let y = random_matrix(&mut r, n, 1);
    let mut t = Tape::new();
    for rep in 0..3 {
        t.clear();
        let mut last = Instant::now();
        let mut lap = |name: &str| {
            let now = Instant::now();
            if rep == 2 {
                println!("{name:>12}: {:8.3} ms", (now - last).as_secs_f64() * 1e3);
            }
            last = now;
        };
        let xv = t.constant_ref(x.as_ref());
        let yv = t.constant_ref(y.as_ref());
        let ls = t.param_slice(1, 3, &[0.8, 1.2, 1.0])?;
        let sf2 = t.param_scalar(1.5);
        let sn2 = t.param_scalar(0.05);
        let one = t.scalar(1.0);
        let l2 = t.square(ls)?;
        let inv = t.div(one, l2)?;
        lap("setup");
        let d2 = t.sqdist(xv, xv, Some(inv))?;
        lap("sqdist");
        let e = t.scale(d2, -0.5)?;
        lap("scale");
        let k = t.exp(e)?;
        lap("exp");
        let k = t.mul(k, sf2)?;
        lap("mul");
        let ky = t.add_diag(k, sn2)?;
        lap("add_diag");
        let nl = t.neg_log_marginal_likelihood(ky, yv)?;
        lap("nlml");
        t.backward(nl)?;
        lap("backward");
    }
    let spd = ad_core::testing::random_spd(&mut r, n, 1.0);
    let mut l = ad_core::Mat::zeros(n, n);
    let mut s = ad_core::linalg::Scratch::default();
    let mut inv = ad_core::Mat::zeros(n, n);
    for _ in 0..3 {
        let t0 = Instant::now();
        ad_core::linalg::cholesky_into(
            &mut l,
            spd.as_ref(),
            &ad_core::JitterPolicy::default(),
            &mut s,
            faer::Par::Seq,
            "p",
        )?;
        let t1 = Instant::now();
        ad_core::linalg::cholesky_inverse_into(&mut inv, l.as_ref(), &mut s, faer::Par::Seq);
        let t2 = Instant::now();
        let mut li = ad_core::Mat::zeros(n, n);
        faer::linalg::triangular_inverse::invert_lower_triangular(li.as_mut(), l.as_ref(), faer::Par::Seq);
        let t3 = Instant::now();
        println!(
            "chol {:.3} ms, inverse {:.3} ms, tri-inverse {:.3} ms",
            (t1 - t0).as_secs_f64() * 1e3,
            (t2 - t1).as_secs_f64() * 1e3,
            (t3 - t2).as_secs_f64() * 1e3
        );
    }
    Ok(())
}

#[allow(dead_code)]
fn unused() {}
