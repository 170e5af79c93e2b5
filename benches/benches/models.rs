//! The GP models against the data size, on one data set
//! (`benches::models`: `n` points with 3 inputs, SE-ARD hyperparameters
//! fixed), against GPyTorch's exact and deep-kernel GPs of
//! `testdata/peer_timings.md`.
//!
//! - `cholesky/n`: a plain faer Cholesky of the `n x n` kernel matrix
//!   (`cholesky_in_place`, the copy of the input not timed), the yardstick.
//! - `objective_gradient/{seq,two_threads}/n`: one training-objective
//!   evaluation, the negative log marginal likelihood and its gradient with
//!   respect to the 5 hyperparameters, exactly as the optimiser runs it
//!   (one reused tape, one reused fused node), on one thread or with the
//!   backward's inverse split over two; `objective_gradient/inputs_too/n`
//!   also takes the gradient to the inputs, what a deep kernel needs of
//!   the node (the floor of its full-batch step).
//! - `dkl_full_batch_step/n`: one `DklTrainer::step` on all rows (the
//!   network `3-32-64-16-3` with batch norm, the fused node on the
//!   features, the reverse sweep, an Adam update), and with the inverse on
//!   two threads (`two_threads/2000`); `dkl_minibatch_epoch_b64/2000`: one
//!   epoch of batch 64.
//! - `predict_1000/{se_gp,dkl}/n`: mean and latent variance at 1000 test
//!   points from a cached posterior.
//! - `predict_tape_7x2/400`: what one propagation step asks of a model:
//!   mean and variance of 2 outputs at 7 sigma points on the tape, and the
//!   backward pass to the sigma points.
//!
//! `cargo bench -p benches --bench models`; with `BENCH_CLOCK=cpu` the
//! benchmark thread's CPU time (the two-thread variants are then left out:
//! that clock cannot see the second thread).

use std::hint::black_box;
use std::time::Duration;

use ad_core::Tape;
use ad_core::linalg::Scratch;
use benches::clock::cpu_clock;
use benches::models::{INPUTS, dkl_model, hyperparameters, regression_data, se_gp, two_output_gp};
use criterion::measurement::Measurement;
use criterion::{BatchSize, BenchmarkGroup, BenchmarkId, Criterion};
use faer::linalg::cholesky::llt;
use faer::{Mat, Par};
use gp::{GpVars, Kernel, KernelKind, MarginalLikelihood, Predictive, VarianceKind};

const SIZES: [usize; 3] = [400, 2000, 5000];

fn tune<M: Measurement>(g: &mut BenchmarkGroup<'_, M>, n: usize) {
    if n >= 2000 {
        g.sample_size(10);
        g.warm_up_time(Duration::from_millis(if n >= 5000 { 100 } else { 500 }));
        g.measurement_time(Duration::from_secs(if n >= 5000 { 25 } else { 5 }));
    } else {
        g.sample_size(30);
        g.warm_up_time(Duration::from_millis(500));
        g.measurement_time(Duration::from_secs(3));
    }
}

fn cholesky<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("cholesky");
    for n in SIZES {
        tune(&mut g, n);
        let (x, _) = regression_data(n, n as u64);
        let h = hyperparameters();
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
                    .expect("positive definite");
                    black_box(a[(n - 1, n - 1)])
                },
                BatchSize::PerIteration,
            );
        });
    }
    g.finish();
}

fn objective_gradient<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("objective_gradient");
    // (name, two threads, gradient to the inputs too, sizes)
    let mut variants: Vec<(&str, bool, bool, &[usize])> = vec![("seq", false, false, &SIZES)];
    // The thread-CPU clock cannot see a second thread.
    if !cpu_clock() {
        variants.push(("two_threads", true, false, &SIZES));
    }
    variants.push(("inputs_too", false, true, &SIZES[..2]));
    let kernel = KernelKind::SquaredExponential;
    let h = hyperparameters();
    for n in SIZES {
        tune(&mut g, n);
        let (x, y) = regression_data(n, n as u64);
        for &(name, two, inputs, sizes) in &variants {
            if !sizes.contains(&n) {
                continue;
            }
            let mut tape = Tape::new();
            let mll = MarginalLikelihood::new().with_two_threads(two);
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    tape.clear();
                    let xv = if inputs {
                        tape.param_ref(x.as_ref())
                    } else {
                        tape.constant_ref(x.as_ref())
                    };
                    let yv = tape.constant_ref(y.as_ref());
                    let vars = GpVars {
                        lengthscales: tape.param_slice(1, INPUTS, &h.lengthscales).expect("1 x 3"),
                        signal_variance: tape.param_scalar(h.signal_variance),
                        noise_variance: tape.param_scalar(h.noise_variance),
                    };
                    let v = mll
                        .neg_log_marginal_likelihood(&mut tape, &kernel, xv, yv, &vars)
                        .expect("objective");
                    tape.backward(v).expect("gradient");
                    black_box(tape.grad(vars.lengthscales).expect("gradient")[(0, 0)])
                });
            });
        }
    }
    g.finish();
}

fn dkl_training<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("dkl_full_batch_step");
    for n in [400usize, 2000] {
        tune(&mut g, n);
        let (mut m, mut t) = dkl_model(n, true, false);
        let rows: Vec<usize> = (0..n).collect();
        g.bench_function(BenchmarkId::from_parameter(n), |b| {
            b.iter(|| black_box(t.step(&mut m, &rows).expect("step")))
        });
    }
    // The thread-CPU clock cannot see a second thread: wall clock only.
    if !cpu_clock() {
        let n = 2000;
        let (mut m, mut t) = dkl_model(n, true, true);
        let rows: Vec<usize> = (0..n).collect();
        g.bench_function(BenchmarkId::new("two_threads", n), |b| {
            b.iter(|| black_box(t.step(&mut m, &rows).expect("step")))
        });
    }
    g.finish();

    let mut g = c.benchmark_group("dkl_minibatch_epoch_b64");
    let n = 2000;
    tune(&mut g, n);
    let (mut m, mut t) = dkl_model(n, false, false);
    g.bench_function(BenchmarkId::from_parameter(n), |b| {
        b.iter(|| black_box(t.epoch(&mut m).expect("epoch")))
    });
    g.finish();
}

fn predict<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("predict_1000");
    let (test, _) = regression_data(1000, 7);
    for n in SIZES {
        tune(&mut g, n);
        let gp = se_gp(n);
        g.bench_with_input(BenchmarkId::new("se_gp", n), &n, |b, _| {
            b.iter(|| black_box(gp.predict(test.as_ref(), VarianceKind::Latent).expect("prediction")));
        });
    }
    let n = 400;
    tune(&mut g, n);
    let (m, _) = dkl_model(n, true, false);
    // The first prediction caches the eval-mode posterior.
    m.predict(test.as_ref(), VarianceKind::Latent).expect("prediction");
    g.bench_with_input(BenchmarkId::new("dkl", n), &n, |b, _| {
        b.iter(|| black_box(m.predict(test.as_ref(), VarianceKind::Latent).expect("prediction")));
    });
    g.finish();
}

fn predict_tape<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("predict_tape_7x2");
    let n = 400;
    let model = two_output_gp(n);
    let (sigma, _) = regression_data(7, 3);
    let mut tape = Tape::new();
    g.bench_function(BenchmarkId::from_parameter(n), |b| {
        b.iter(|| {
            tape.clear();
            let xs = tape.param(sigma.clone());
            let p = model
                .predict_on_tape(&mut tape, xs, VarianceKind::Latent)
                .expect("prediction");
            let both = tape.hcat(&[p.mean, p.variance]).expect("m x 4");
            let s = tape.sum(both).expect("sum");
            tape.backward(s).expect("gradient");
            black_box(tape.grad(xs).expect("gradient")[(0, 0)])
        });
    });
    g.finish();
}

fn all<M: Measurement>(c: &mut Criterion<M>) {
    cholesky(c);
    objective_gradient(c);
    dkl_training(c);
    predict(c);
    predict_tape(c);
}

fn main() {
    benches::clock::main(all, all);
}
