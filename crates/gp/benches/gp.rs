//! Benchmarks of the `gp` crate (results and ratios in `docs/performance.md`).
//!
//! - `objective_gradient/{seq,two_threads}/n`: one training-objective
//!   evaluation, negative log marginal likelihood plus its gradient with
//!   respect to the 5 hyperparameters of an SE-ARD GP with 3 inputs, exactly
//!   as the optimiser runs it (one reused tape, one reused fused node), on
//!   one thread or with the backward's inverse split over two;
//! - `cholesky/n`: a plain faer Cholesky of the same `n x n` kernel matrix
//!   (`cholesky_in_place`, the copy of the input not timed), the yardstick;
//! - `predict_1000/n`: mean and latent variance at 1000 test points from a
//!   cached posterior;
//! - `predict_tape_7x2/400`: what one propagation step asks of a model: mean
//!   and variance of 2 outputs at 7 sigma points on the tape, and the
//!   backward pass to the sigma points.
//!
//! Every benchmark runs twice: with criterion's wall clock (`wall/...`) and
//! with the CPU time of the benchmark thread (`cpu/...`, read from
//! `/proc/thread-self/schedstat`, so time taken by other processes on a
//! shared machine is not counted; single-threaded code only).
//!
//! Run: `cargo bench -p gp`.

use std::hint::black_box;
use std::time::Duration;

use ad_core::Tape;
use ad_core::linalg::Scratch;
use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{BatchSize, BenchmarkGroup, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use faer::linalg::cholesky::llt;
use faer::{Mat, Par};
use gp::{
    ExactGp, GpConfig, GpVars, Hyperparameters, Kernel, KernelKind, MarginalLikelihood, MultiOutputGp, Predictive,
    VarianceKind,
};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

const SIZES: [usize; 3] = [400, 2000, 5000];
const D: usize = 3;

fn data(n: usize, seed: u64) -> (Mat<f64>, Mat<f64>) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let x = Mat::from_fn(n, D, |_, _| rng.random_range(-2.0..2.0f64));
    let y = Mat::from_fn(n, 1, |i, _| {
        (x[(i, 0)] * 1.3).sin() + 0.5 * x[(i, 1)] * x[(i, 2)] + 0.1 * rng.random_range(-1.0..1.0)
    });
    (x, y)
}

fn hypers() -> Hyperparameters {
    Hyperparameters::new(vec![0.9, 1.4, 2.1], 1.2, 0.05)
}

/// CPU time of the calling thread in nanoseconds (Linux).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .expect("/proc/thread-self/schedstat is readable (Linux)")
}

/// Criterion measurement: CPU time of the benchmark thread.
struct ThreadCpu;

struct NanosFormatter;

impl NanosFormatter {
    fn unit(typical: f64) -> (f64, &'static str) {
        if typical < 1e3 {
            (1.0, "ns")
        } else if typical < 1e6 {
            (1e-3, "µs")
        } else if typical < 1e9 {
            (1e-6, "ms")
        } else {
            (1e-9, "s")
        }
    }
}

impl ValueFormatter for NanosFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (f, unit) = Self::unit(typical);
        values.iter_mut().for_each(|v| *v *= f);
        unit
    }

    fn scale_throughputs(&self, _: f64, _: &Throughput, values: &mut [f64]) -> &'static str {
        values.iter_mut().for_each(|v| *v = 1e9 / *v);
        "elem/s"
    }

    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

impl Measurement for ThreadCpu {
    type Intermediate = u64;
    type Value = u64;

    fn start(&self) -> u64 {
        thread_cpu_ns()
    }

    fn end(&self, i: u64) -> u64 {
        thread_cpu_ns().saturating_sub(i)
    }

    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }

    fn zero(&self) -> u64 {
        0
    }

    fn to_f64(&self, v: &u64) -> f64 {
        *v as f64
    }

    fn formatter(&self) -> &dyn ValueFormatter {
        &NanosFormatter
    }
}

fn tune<M: Measurement>(c: &mut BenchmarkGroup<'_, M>, n: usize) {
    if n >= 2000 {
        c.sample_size(10);
        c.warm_up_time(Duration::from_millis(if n >= 5000 { 100 } else { 500 }));
        c.measurement_time(Duration::from_secs(if n >= 5000 { 25 } else { 5 }));
    } else {
        c.sample_size(30);
        c.warm_up_time(Duration::from_millis(500));
        c.measurement_time(Duration::from_secs(3));
    }
}

fn objective_gradient<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let mut g = c.benchmark_group(format!("{clock}/objective_gradient"));
    // The thread-CPU clock cannot see a second thread: there, one thread only.
    let variants: &[(&str, bool)] = if clock == "cpu" {
        &[("seq", false)]
    } else {
        &[("seq", false), ("two_threads", true)]
    };
    for n in SIZES {
        tune(&mut g, n);
        let (x, y) = data(n, n as u64);
        let h = hypers();
        let kernel = KernelKind::SquaredExponential;
        for &(name, two) in variants {
            let mut tape = Tape::new();
            let mll = MarginalLikelihood::new().with_two_threads(two);
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    tape.clear();
                    let xv = tape.constant_ref(x.as_ref());
                    let yv = tape.constant_ref(y.as_ref());
                    let vars = GpVars {
                        lengthscales: tape.param_slice(1, D, &h.lengthscales).unwrap(),
                        signal_variance: tape.param_scalar(h.signal_variance),
                        noise_variance: tape.param_scalar(h.noise_variance),
                    };
                    let v = mll
                        .neg_log_marginal_likelihood(&mut tape, &kernel, xv, yv, &vars)
                        .unwrap();
                    tape.backward(v).unwrap();
                    black_box(tape.grad(vars.lengthscales).unwrap()[(0, 0)])
                });
            });
        }
    }
    g.finish();
}

fn cholesky<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let mut g = c.benchmark_group(format!("{clock}/cholesky"));
    for n in SIZES {
        tune(&mut g, n);
        let (x, _) = data(n, n as u64);
        let h = hypers();
        let mut ky = Mat::zeros(n, n);
        KernelKind::SquaredExponential.matrix_into(
            ky.as_mut(),
            x.as_ref(),
            x.as_ref(),
            &h.lengthscales,
            h.signal_variance,
        );
        for i in 0..n {
            ky[(i, i)] += h.noise_variance;
        }
        let mut scratch = Scratch::default();
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched_ref(
                || ky.clone(),
                |a| {
                    let req = llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default());
                    llt::factor::cholesky_in_place(
                        a.as_mut(),
                        Default::default(),
                        Par::Seq,
                        scratch.stack(req),
                        Default::default(),
                    )
                    .unwrap();
                    black_box(a[(n - 1, n - 1)])
                },
                BatchSize::PerIteration,
            );
        });
    }
    g.finish();
}

fn predict<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let mut g = c.benchmark_group(format!("{clock}/predict_1000"));
    for n in SIZES {
        tune(&mut g, n);
        let (x, y) = data(n, n as u64);
        let mut gp = ExactGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
        gp.set_hyperparameters(hypers()).unwrap();
        gp.posterior().unwrap();
        let (test, _) = data(1000, 7);
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| black_box(gp.predict(test.as_ref(), VarianceKind::Latent).unwrap()));
        });
    }
    g.finish();
}

fn predict_tape<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    let mut g = c.benchmark_group(format!("{clock}/predict_tape_7x2"));
    let n = 400;
    let (x, y1) = data(n, 1);
    let y = Mat::from_fn(n, 2, |i, a| if a == 0 { y1[(i, 0)] } else { x[(i, 0)].cos() });
    let mut model = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    for a in 0..2 {
        model.output_mut(a).set_hyperparameters(hypers()).unwrap();
    }
    model.posteriors().unwrap();
    let (sigma, _) = data(7, 3);
    let mut tape = Tape::new();
    g.bench_function(BenchmarkId::from_parameter(n), |b| {
        b.iter(|| {
            tape.clear();
            let xs = tape.param(sigma.clone());
            let p = model.predict_on_tape(&mut tape, xs, VarianceKind::Latent).unwrap();
            let both = tape.hcat(&[p.mean, p.variance]).unwrap();
            let s = tape.sum(both).unwrap();
            tape.backward(s).unwrap();
            black_box(tape.grad(xs).unwrap()[(0, 0)])
        });
    });
    g.finish();
}

fn all<M: Measurement>(c: &mut Criterion<M>, clock: &str) {
    cholesky(c, clock);
    objective_gradient(c, clock);
    predict(c, clock);
    predict_tape(c, clock);
}

fn wall(c: &mut Criterion<WallTime>) {
    all(c, "wall");
}

fn cpu(c: &mut Criterion<ThreadCpu>) {
    all(c, "cpu");
}

criterion_group!(wall_clock, wall);
criterion_group! {
    name = thread_cpu;
    config = Criterion::default().with_measurement(ThreadCpu);
    targets = cpu
}
criterion_main!(wall_clock, thread_cpu);
