//! Deep-kernel training steps against GPyTorch's (`testdata/
//! peer_timings.md`): one full-batch step (objective, gradient, Adam
//! update) at `n = 400` and `n = 2000`, one mini-batch epoch (batch 64) at
//! `n = 2000`, with the peer's network `3-32-64-16-3` (batch norm, ReLU) and
//! an SE-ARD kernel on `E = 3` inputs. For reference: `gp`'s fused marginal
//! likelihood alone (forward and backward) at the same sizes, the floor of a
//! full-batch step, and eval-mode predictions at 1000 points. Without the
//! CPU clock, also the full-batch step at `n = 2000` with the backward's
//! inverse split over two threads (`TrainConfig::two_threads`).
//!
//! `cargo bench -p dkl --bench dkl`. With `DKL_BENCH_CLOCK=cpu` the time
//! measured is the benchmark thread's CPU time (the scheduler's run time of
//! `/proc/thread-self/schedstat`, in nanoseconds) instead of the wall
//! clock: on a machine shared with other jobs that is closer to the time
//! the work itself needs (it still includes slowdowns from jobs on the
//! other core: shared caches, memory bandwidth).

use std::hint::black_box;
use std::time::Duration;

use ad_core::Tape;
use ad_core::testing::{random_matrix, rng};
use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, criterion_group, criterion_main};
use dkl::{DklConfig, DklGp, DklTrainer};
use faer::Mat;
use gp::{GpVars, KernelKind, MarginalLikelihood, Predictive, VarianceKind};

fn cpu_clock() -> bool {
    std::env::var("DKL_BENCH_CLOCK").is_ok_and(|v| v == "cpu")
}

/// CPU time of this thread so far: the scheduler's run time in
/// nanoseconds (first field of `/proc/thread-self/schedstat`).
fn thread_cpu_time() -> Duration {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").expect("/proc/thread-self/schedstat");
    let ns: u64 = s
        .split_whitespace()
        .next()
        .expect("schedstat format")
        .parse()
        .expect("schedstat run time");
    Duration::from_nanos(ns)
}

/// Benchmarks `f` with the wall clock or the thread's CPU time.
fn run<R>(g: &mut BenchmarkGroup<'_, WallTime>, id: BenchmarkId, mut f: impl FnMut() -> R) {
    if cpu_clock() {
        g.bench_function(id, |b| {
            b.iter_custom(|iters| {
                let t0 = thread_cpu_time();
                for _ in 0..iters {
                    black_box(f());
                }
                thread_cpu_time() - t0
            })
        });
    } else {
        g.bench_function(id, |b| b.iter(|| black_box(f())));
    }
}

/// `n` inputs in `[-2, 2]^3` and a smooth noisy target.
fn data(n: usize) -> (Mat<f64>, Mat<f64>) {
    let mut r = rng(n as u64);
    let x = random_matrix(&mut r, n, 3) * 2.0;
    let noise = random_matrix(&mut r, n, 1);
    let y = Mat::from_fn(n, 1, |i, _| {
        x[(i, 0)].sin() * x[(i, 1)] + 0.5 * x[(i, 2)] + 0.05 * noise[(i, 0)]
    });
    (x, y)
}

/// A model and a trainer a few steps into training (warm buffers).
fn model(n: usize, full_batch: bool) -> (DklGp, DklTrainer) {
    model_threads(n, full_batch, false)
}

fn model_threads(n: usize, full_batch: bool, two_threads: bool) -> (DklGp, DklTrainer) {
    let (x, y) = data(n);
    let mut c = DklConfig::default();
    c.training.full_batch = full_batch;
    c.training.two_threads = two_threads;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let mut t = DklTrainer::new(&mut m).unwrap();
    let rows: Vec<usize> = (0..n).collect();
    for _ in 0..2 {
        t.step(&mut m, &rows).unwrap();
    }
    (m, t)
}

fn configure(g: &mut BenchmarkGroup<'_, WallTime>, n: usize) {
    if n >= 2000 {
        g.sample_size(10).measurement_time(Duration::from_secs(8));
        g.warm_up_time(Duration::from_secs(2));
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("dkl_full_batch_step");
    for n in [400usize, 2000] {
        configure(&mut g, n);
        let (mut m, mut t) = model(n, true);
        let rows: Vec<usize> = (0..n).collect();
        run(&mut g, BenchmarkId::from_parameter(n), || {
            t.step(&mut m, &rows).unwrap()
        });
    }
    // The thread-CPU clock cannot see a second thread: wall clock only.
    if !cpu_clock() {
        let n = 2000;
        let (mut m, mut t) = model_threads(n, true, true);
        let rows: Vec<usize> = (0..n).collect();
        run(&mut g, BenchmarkId::new("two_threads", n), || {
            t.step(&mut m, &rows).unwrap()
        });
    }
    g.finish();

    let mut g = c.benchmark_group("dkl_minibatch_epoch_b64");
    let n = 2000;
    configure(&mut g, n);
    let (mut m, mut t) = model(n, false);
    run(&mut g, BenchmarkId::from_parameter(n), || t.epoch(&mut m).unwrap());
    g.finish();

    let mut g = c.benchmark_group("gp_nlml_forward_backward");
    for n in [400usize, 2000] {
        configure(&mut g, n);
        let (x, y) = data(n);
        let mut tape = Tape::new();
        let mll = MarginalLikelihood::new();
        run(&mut g, BenchmarkId::from_parameter(n), || {
            tape.clear();
            let xv = tape.param_ref(x.as_ref());
            let yv = tape.constant_ref(y.as_ref());
            let vars = GpVars {
                lengthscales: tape.param_slice(1, 3, &[1.0, 1.2, 0.8]).unwrap(),
                signal_variance: tape.param_scalar(1.0),
                noise_variance: tape.param_scalar(0.05),
            };
            let v = mll
                .neg_log_marginal_likelihood(&mut tape, &KernelKind::SquaredExponential, xv, yv, &vars)
                .unwrap();
            tape.backward(v).unwrap();
            tape.scalar_value(v).unwrap()
        });
    }
    g.finish();

    let mut g = c.benchmark_group("dkl_predict_1000_points");
    let (m, _) = model(400, true);
    let (xt, _) = data(1000);
    m.predict(xt.as_ref(), VarianceKind::Latent).unwrap();
    run(&mut g, BenchmarkId::from_parameter(400), || {
        m.predict(xt.as_ref(), VarianceKind::Latent).unwrap()
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
