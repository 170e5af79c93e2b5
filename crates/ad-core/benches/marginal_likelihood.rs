//! Forward and forward+backward of the GP negative log marginal likelihood
//! (SE-ARD kernel, 3 inputs) on the tape, beside a plain faer Cholesky of the
//! same size, through generic ops only (`square`, `div`, `sqdist`, `scale`,
//! `exp`, `mul`, `add_diag`, `cholesky`, `chol_solve`, `dot`, `logdet_chol`):
//! the cost of the tape against the factorisation it wraps. The fused
//! likelihood of the `gp` crate has its own benchmark (`cargo bench -p gp`).
//!
//! `cargo bench -p ad-core --bench marginal_likelihood`; with
//! `AD_BENCH_CLOCK=cpu` the benchmark thread's CPU time is measured instead
//! of the wall clock (for machines shared with other jobs).

use std::hint::black_box;

use ad_core::testing::{composed_nlml, random_matrix, rng};
use ad_core::{Mat, Tape, Var};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use faer::Par;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;

struct Data {
    x: Mat<f64>,
    y: Mat<f64>,
    theta: [f64; 5], // 3 lengthscales, sf2, sn2
}

fn data(n: usize) -> Data {
    let mut r = rng(n as u64);
    Data {
        x: random_matrix(&mut r, n, 3) * 3.0,
        y: random_matrix(&mut r, n, 1),
        theta: [0.8, 1.2, 1.0, 1.5, 0.05],
    }
}

/// Builds `Ky` on the tape from generic ops.
fn ky_composed(t: &mut Tape, d: &Data) -> Var {
    let x = t.constant_ref(d.x.as_ref());
    let ls = t.param_slice(1, 3, &d.theta[..3]).unwrap();
    let sf2 = t.param_scalar(d.theta[3]);
    let sn2 = t.param_scalar(d.theta[4]);
    let one = t.scalar(1.0);
    let l2 = t.square(ls).unwrap();
    let inv = t.div(one, l2).unwrap();
    let d2 = t.sqdist(x, x, Some(inv)).unwrap();
    let e = t.scale(d2, -0.5).unwrap();
    let k = t.exp(e).unwrap();
    let k = t.mul(k, sf2).unwrap();
    t.add_diag(k, sn2).unwrap()
}

fn composed(t: &mut Tape, d: &Data, backward: bool) -> f64 {
    t.clear();
    let kyv = ky_composed(t, d);
    let y = t.constant_ref(d.y.as_ref());
    let s = composed_nlml(t, kyv, y).unwrap();
    if backward {
        t.backward(s).unwrap();
    }
    t.scalar_value(s).unwrap()
}

fn cpu_clock() -> bool {
    std::env::var("AD_BENCH_CLOCK").is_ok_and(|v| v == "cpu")
}

/// Times `f` by the wall clock or, with `AD_BENCH_CLOCK=cpu`, by thread CPU time.
fn timed<R>(b: &mut criterion::Bencher<'_>, mut f: impl FnMut() -> R) {
    if cpu_clock() {
        b.iter_custom(|iters| {
            let t0 = ad_core::testing::thread_cpu_time().unwrap_or_default();
            for _ in 0..iters {
                black_box(f());
            }
            ad_core::testing::thread_cpu_time().unwrap_or_default() - t0
        });
    } else {
        b.iter(|| black_box(f()));
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("nlml");
    for n in [100usize, 400, 1000, 2000] {
        let d = data(n);
        if cpu_clock() {
            group
                .sampling_mode(criterion::SamplingMode::Flat)
                .sample_size(10)
                .measurement_time(std::time::Duration::from_secs(if n >= 1000 { 20 } else { 8 }));
        } else if n >= 1000 {
            group.sample_size(10);
        } else {
            group.sample_size(30);
        }
        let mut t = Tape::new();
        let kyv = ky_composed(&mut t, &d);
        let kym = t.value(kyv).unwrap().to_owned();
        let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
            n,
            Par::Seq,
            Default::default(),
        ));
        // The copy of the matrix is timed too (cost O(n^2) against O(n^3)),
        // so that the CPU-clock mode can time it like the others.
        let mut a = kym.clone();
        group.bench_with_input(BenchmarkId::new("faer_cholesky", n), &n, |b, _| {
            timed(b, || {
                a.copy_from(&kym);
                llt::factor::cholesky_in_place(
                    a.as_mut(),
                    Default::default(),
                    Par::Seq,
                    MemStack::new(&mut mem),
                    Default::default(),
                )
                .unwrap();
                a[(n - 1, n - 1)]
            })
        });
        let mut t = Tape::new();
        group.bench_with_input(BenchmarkId::new("composed_forward", n), &n, |b, _| {
            timed(b, || composed(&mut t, &d, false))
        });
        group.bench_with_input(BenchmarkId::new("composed_forward_backward", n), &n, |b, _| {
            timed(b, || composed(&mut t, &d, true))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
