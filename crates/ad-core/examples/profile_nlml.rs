//! Stage timings of the fused marginal likelihood (a profiling aid): the
//! fused SE-ARD kernel, `add_diag`, the fused likelihood, the backward
//! pass, beside a plain Cholesky and the inverse from its factor.
//!
//! `cargo run --release -p ad-core --example profile_nlml -- 1000`
use std::time::Instant;

use ad_core::Tape;
use ad_core::testing::{random_matrix, rng, thread_cpu_time};

fn main() -> Result<(), ad_core::AdError> {
    let n: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1000);
    let reps = 5;
    let mut r = rng(1);
    let x = random_matrix(&mut r, n, 3) * 3.0;
    let y = random_matrix(&mut r, n, 1);
    let mut t = Tape::new();
    let names = ["se_ard_kernel", "add_diag", "nlml", "backward"];
    let mut best = [f64::INFINITY; 4];
    for _ in 0..reps {
        t.clear();
        let xv = t.constant_ref(x.as_ref());
        let yv = t.constant_ref(y.as_ref());
        let ls = t.param_slice(1, 3, &[0.8, 1.2, 1.0])?;
        let sf2 = t.param_scalar(1.5);
        let sn2 = t.param_scalar(0.05);
        let mut lap = [Instant::now(); 5];
        let k = t.se_ard_kernel(xv, xv, ls, sf2)?;
        lap[1] = Instant::now();
        let ky = t.add_diag(k, sn2)?;
        lap[2] = Instant::now();
        let nl = t.neg_log_marginal_likelihood(ky, yv)?;
        lap[3] = Instant::now();
        t.backward(nl)?;
        lap[4] = Instant::now();
        for s in 0..4 {
            best[s] = best[s].min((lap[s + 1] - lap[s]).as_secs_f64() * 1e3);
        }
    }
    for (name, ms) in names.iter().zip(best) {
        println!("{name:>14}: {ms:8.3} ms (best of {reps})");
    }
    let spd = ad_core::testing::random_spd(&mut r, n, 1.0);
    let mut l = ad_core::Mat::zeros(n, n);
    let mut s = ad_core::linalg::Scratch::default();
    let mut inv = ad_core::Mat::zeros(n, n);
    let (mut chol, mut invt) = (f64::INFINITY, f64::INFINITY);
    let cpu0 = thread_cpu_time();
    for _ in 0..reps {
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
        chol = chol.min((t1 - t0).as_secs_f64() * 1e3);
        invt = invt.min((t2 - t1).as_secs_f64() * 1e3);
    }
    println!("cholesky_into: {chol:8.3} ms, cholesky_inverse_into: {invt:8.3} ms (best of {reps})");
    if let (Some(a), Some(b)) = (cpu0, thread_cpu_time()) {
        println!("(CPU time of the last loop: {:.1} ms)", (b - a).as_secs_f64() * 1e3);
    }
    Ok(())
}
