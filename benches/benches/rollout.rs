//! The unscented transform against moment matching on the same model
//! (`benches::rollout`: one SE-GP of `D` outputs on `n = 400` random
//! points, a 25-basis RBF policy, GPflow PILCO's and the PyTorch UT
//! peer's set-up of `testdata/peer_timings.md`).
//!
//! Each id names the propagator: `ut` (the unscented transform, model
//! variance included), `ut_mean_only` (without it: thesis Algorithm 3, the
//! PyTorch peer's "deep-kernel mean function") or `mm` (moment matching).
//!
//! - `rollout/{ut,ut_mean_only,mm}_forward/T` and
//!   `rollout/{..}_forward_backward/T`, `D = 2`, `T = 25, 100`: forward is the rollout on the tape with the
//!   policy's parameters as constants (as a prediction runs); forward
//!   backward puts them on the tape as parameters and adds the reverse
//!   sweep to the gradient of `J = sum E[r(x_t)]` with respect to the 77
//!   policy parameters.
//! - `horizon/{ut,ut_mean_only,mm}/T`: forward only, `T = 10 .. 10000`, the tape's size
//!   bounded (`rollout_values`, cleared every 8 steps); then
//!   `horizon/memory` prints the tape's size after each length and the
//!   peak RSS.
//! - `state_dim/{ut,ut_mean_only,mm}_forward_T25/D`: forward only, `T = 25`,
//!   `D = 2, 10` (`E = D + 1`); `D = 50` as one timed run each, printed
//!   with the peak RSS (and `D = 100` with `BENCH_LARGE=1`).
//! - `mm_kernel`: moment matching's kernels, the vectorised `exp` of
//!   160 000 numbers and one GP moment-matching call (`D = 1, 2`), forward
//!   and forward + backward.
//!
//! `cargo bench -p benches --bench rollout` (add `-- rollout/mm` etc. for
//! some ids; `BENCH_CLOCK=cpu` for the thread's CPU time).

use std::hint::black_box;
use std::time::Duration;

use ad_core::Tape;
use benches::report::{peak_rss_mb, timed_once, wanted};
use benches::rollout::{Propagation, RolloutCase};
use criterion::measurement::Measurement;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, SamplingMode};

/// Training points of the model.
const N_TRAIN: usize = 400;

/// Flat samples (a rollout takes milliseconds to seconds), 10 of them over
/// `seconds`.
fn configure<M: Measurement>(g: &mut BenchmarkGroup<'_, M>, seconds: u64) {
    g.warm_up_time(Duration::from_secs(1))
        .sampling_mode(SamplingMode::Flat)
        .sample_size(10)
        .measurement_time(Duration::from_secs(seconds));
}

fn rollout<M: Measurement>(c: &mut Criterion<M>) {
    let case = RolloutCase::new(2, N_TRAIN);
    let mut grad = vec![0.0; case.num_params()];
    let mut tape = Tape::new();
    let mut g = c.benchmark_group("rollout");
    configure(&mut g, 5);
    for horizon in [25usize, 100] {
        for p in Propagation::ALL {
            g.bench_function(BenchmarkId::new(format!("{}_forward", p.name()), horizon), |b| {
                b.iter(|| black_box(case.pass(&mut tape, p, horizon, None).expect("rollout")))
            });
            g.bench_function(
                BenchmarkId::new(format!("{}_forward_backward", p.name()), horizon),
                |b| b.iter(|| black_box(case.pass(&mut tape, p, horizon, Some(&mut grad)).expect("rollout"))),
            );
        }
    }
    g.finish();
}

const HORIZONS: [usize; 4] = [10, 100, 1000, 10_000];

fn horizon<M: Measurement>(c: &mut Criterion<M>) {
    let case = RolloutCase::new(2, N_TRAIN);
    let mut tape = Tape::new();
    let mut g = c.benchmark_group("horizon");
    configure(&mut g, 5);
    for horizon in HORIZONS {
        if horizon >= 10_000 {
            g.measurement_time(Duration::from_secs(60));
        }
        for p in Propagation::ALL {
            g.bench_function(BenchmarkId::new(p.name(), horizon), |b| {
                b.iter(|| black_box(case.values(&mut tape, p, horizon).expect("rollout")))
            });
        }
    }
    g.finish();
    // Memory: the tape after a rollout of each length (it is cleared every
    // 8 steps, so it holds the same number of nodes whatever T is).
    if !wanted("horizon/memory") {
        return;
    }
    for p in Propagation::ALL {
        for horizon in HORIZONS {
            let mut t = Tape::new();
            case.values(&mut t, p, horizon).expect("rollout");
            eprintln!(
                "horizon/memory {} T = {horizon}: {} nodes and {} pooled buffers on the tape at the end; \
                 peak RSS so far {:.0} MB",
                p.name(),
                t.len(),
                t.pooled_buffers(),
                peak_rss_mb()
            );
        }
    }
}

fn state_dim<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("state_dim");
    configure(&mut g, 5);
    for d in [2usize, 10] {
        let case = RolloutCase::new(d, N_TRAIN);
        let mut tape = Tape::new();
        for p in Propagation::ALL {
            g.bench_function(BenchmarkId::new(format!("{}_forward_T25", p.name()), d), |b| {
                b.iter(|| black_box(case.pass(&mut tape, p, 25, None).expect("rollout")))
            });
        }
    }
    g.finish();
    // D = 50 (and D = 100 with BENCH_LARGE=1) take seconds to minutes a
    // rollout: one timed run each, outside criterion.
    let mut dims = vec![50usize];
    if std::env::var("BENCH_LARGE").is_ok_and(|v| v == "1") {
        dims.push(100);
    }
    for d in dims {
        let name = |p: Propagation| format!("state_dim/{}_forward_T25/{d}", p.name());
        if !Propagation::ALL.into_iter().any(|p| wanted(&name(p))) {
            continue;
        }
        let case = RolloutCase::new(d, N_TRAIN);
        let mut tape = Tape::new();
        for p in Propagation::ALL.into_iter().filter(|&p| wanted(&name(p))) {
            let (_, cpu, wall) = timed_once(|| case.pass(&mut tape, p, 25, None).expect("rollout"));
            eprintln!(
                "{}: one run, {:.2} s CPU, {:.2} s wall, peak RSS {:.0} MB",
                name(p),
                cpu.as_secs_f64(),
                wall.as_secs_f64(),
                peak_rss_mb()
            );
        }
    }
}

fn mm_kernel<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("mm_kernel");
    configure(&mut g, 3);
    let base: Vec<f64> = (0..160_000).map(|i| -20.0 * (i as f64 / 160_000.0)).collect();
    let mut buf = base.clone();
    g.bench_function(BenchmarkId::new("exp", base.len()), |b| {
        b.iter(|| {
            buf.copy_from_slice(&base);
            mm::exp_in_place(&mut buf);
            black_box(buf[7])
        })
    });
    for d in [1usize, 2] {
        let case = RolloutCase::new(d, N_TRAIN);
        let mut tape = Tape::new();
        for (name, backward) in [("gp_moments_forward", false), ("gp_moments_forward_backward", true)] {
            g.bench_function(BenchmarkId::new(name, d), |b| {
                b.iter(|| black_box(case.gp_moments(&mut tape, backward).expect("moments")))
            });
        }
    }
    g.finish();
}

fn all<M: Measurement>(c: &mut Criterion<M>) {
    rollout(c);
    horizon(c);
    state_dim(c);
    mm_kernel(c);
}

fn main() {
    benches::clock::main(all, all);
}
