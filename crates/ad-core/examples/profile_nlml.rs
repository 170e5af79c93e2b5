//! Stage timings of the fused marginal likelihood (a profiling aid): the
//! fused SE-ARD kernel, `add_diag`, the fused likelihood and the backward
//! pass, beside faer's Cholesky, triangular inverse and triangular product
//! (the two halves of the inverse from the factor). Each figure is the
//! fastest of the repetitions (wall clock), which is the least disturbed on
//! a loaded machine.
//!
//! `cargo run --release -p ad-core --example profile_nlml -- 1000 [reps]`
use std::time::Instant;

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape};
use faer::Par;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::triangular::{BlockStructure, matmul};

fn main() -> Result<(), ad_core::AdError> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let reps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(10);
    let mut r = rng(1);
    let x = random_matrix(&mut r, n, 3) * 3.0;
    let y = random_matrix(&mut r, n, 1);
    let mut t = Tape::new();
    let names = [
        "se_ard_kernel",
        "add_diag",
        "nlml forward",
        "backward",
        "faer cholesky",
        "tri inverse",
        "tri product",
    ];
    let mut best = [f64::INFINITY; 7];
    let mut ky = Mat::<f64>::zeros(n, n);
    let mut l = Mat::<f64>::zeros(n, n);
    let mut z = Mat::<f64>::zeros(n, n);
    let mut w = Mat::<f64>::zeros(n, n);
    let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        Default::default(),
    ));
    for _ in 0..reps {
        t.clear();
        let xv = t.constant_ref(x.as_ref());
        let yv = t.constant_ref(y.as_ref());
        let ls = t.param_slice(1, 3, &[0.8, 1.2, 1.0])?;
        let sf2 = t.param_scalar(1.5);
        let sn2 = t.param_scalar(0.05);
        let mut lap = [Instant::now(); 8];
        let k = t.se_ard_kernel(xv, xv, ls, sf2)?;
        lap[1] = Instant::now();
        let kyv = t.add_diag(k, sn2)?;
        lap[2] = Instant::now();
        let nl = t.neg_log_marginal_likelihood(kyv, yv)?;
        lap[3] = Instant::now();
        t.backward(nl)?;
        lap[4] = Instant::now();
        let mut ms: Vec<f64> = lap
            .windows(2)
            .take(4)
            .map(|p| (p[1] - p[0]).as_secs_f64() * 1e3)
            .collect();
        ky.copy_from(t.value(kyv)?);
        l.copy_from(&ky);
        lap[4] = Instant::now();
        llt::factor::cholesky_in_place(
            l.as_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .map_err(|_| ad_core::AdError::Singular { op: "profile" })?;
        lap[5] = Instant::now();
        faer::linalg::triangular_inverse::invert_lower_triangular(z.as_mut(), l.as_ref(), Par::Seq);
        lap[6] = Instant::now();
        matmul(
            w.as_mut(),
            BlockStructure::TriangularLower,
            faer::Accum::Replace,
            z.as_ref().transpose(),
            BlockStructure::TriangularUpper,
            z.as_ref(),
            BlockStructure::TriangularLower,
            1.0,
            Par::Seq,
        );
        lap[7] = Instant::now();
        ms.extend(lap[4..].windows(2).map(|p| (p[1] - p[0]).as_secs_f64() * 1e3));
        for (b, m) in best.iter_mut().zip(ms) {
            *b = b.min(m);
        }
    }
    // The backward pass split by node: the likelihood alone (Ky a leaf),
    // with add_diag (K a leaf), and the whole chain (as above).
    let mut best_bwd = [f64::INFINITY; 2];
    let kmat = {
        t.clear();
        let xv = t.constant_ref(x.as_ref());
        let ls = t.param_slice(1, 3, &[0.8, 1.2, 1.0])?;
        let sf2 = t.param_scalar(1.5);
        let k = t.se_ard_kernel(xv, xv, ls, sf2)?;
        t.value(k)?.to_owned()
    };
    for _ in 0..reps {
        for (which, b) in best_bwd.iter_mut().enumerate() {
            t.clear();
            let yv = t.constant_ref(y.as_ref());
            let sn2 = t.param_scalar(0.05);
            let kv = t.param_ref(kmat.as_ref());
            let kyv = if which == 0 {
                ky.copy_from(&kmat);
                for i in 0..n {
                    ky[(i, i)] += 0.05;
                }
                t.param_ref(ky.as_ref())
            } else {
                t.add_diag(kv, sn2)?
            };
            let nl = t.neg_log_marginal_likelihood(kyv, yv)?;
            let t0 = Instant::now();
            t.backward(nl)?;
            *b = b.min(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let chol = best[4];
    println!(
        "backward of the likelihood node alone {:.3} ms ({:.2} Choleskys), with add_diag {:.3} ms ({:.2})",
        best_bwd[0],
        best_bwd[0] / chol,
        best_bwd[1],
        best_bwd[1] / chol
    );
    println!("n = {n}, fastest of {reps}:");
    for (name, ms) in names.iter().zip(best) {
        println!("{name:>14}: {ms:9.3} ms  {:5.2} Choleskys", ms / chol);
    }
    let total: f64 = best[..4].iter().sum();
    println!(
        "{:>14}: {total:9.3} ms  {:5.2} Choleskys",
        "fused fwd+bwd",
        total / chol
    );
    Ok(())
}
