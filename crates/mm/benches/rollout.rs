//! Moment-matching rollouts (the GPflow PILCO comparison of
//! `testdata/peer_timings.md`): an SE-GP model on `n = 400` points
//! (`D = 2`, `F = 1`, `E = 3`) and a 25-basis RBF policy with sine
//! squashing.
//!
//! - `mm_rollout`: forward (the rollout on the tape with the policy's
//!   parameters as constants, as a prediction runs), and value + gradient
//!   (parameters, then the reverse sweep to the gradient of
//!   `J = sum E[r(x_t)]` with respect to the 77 policy parameters; the
//!   pair nodes then also form their unit gradients in the forward pass), at
//!   `T = 25, 100`.
//! - `mm_horizon`: forward only, `T = 10 .. 10000`, with the tape's size
//!   bounded ([`mm::rollout_values`], cleared every 8 steps).
//! - `mm_state_dim`: forward only, `T = 25`, `D = 2, 10` (`E = D + 1`,
//!   `D` outputs, so `D (D + 1) / 2` output pairs of `n x n` kernels per
//!   step); `D = 50` as one timed run (and `D = 100` with
//!   `MM_BENCH_LARGE=1`), printed with the peak RSS.
//! - `mm_kernel`: the vectorised `exp` and one moment-matching call
//!   (`D = 1, 2`), forward and forward + backward.
//!
//! Run: `cargo bench -p mm --bench rollout`
//! (add `-- mm_rollout` etc. for one group). With `MM_BENCH_CLOCK=cpu` the
//! time measured is the benchmark thread's CPU time (`utime + stime` of
//! `/proc/thread-self/stat`, 10 ms ticks, each sample made to last about a
//! second) instead of the wall clock, which on a machine shared with other
//! jobs is the time the rollout itself needs. Results are recorded in
//! `docs/performance.md`, section `mm`.

use std::hint::black_box;
use std::time::Duration;

use ad_core::testing::rng;
use ad_core::{Mat, Tape};
use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, SamplingMode, criterion_group, criterion_main};
use mm::{MmConfig, MmPropagator, SeGpModel};
use policies::{AnyPolicy, Leaf, Policy, RbfOptions, RbfPolicy, Squash};
use rand::{Rng, RngExt};
use ut::{Belief, ExponentialReward, Reward, RolloutOptions};

const N_TRAIN: usize = 400;
const N_BASIS: usize = 25;

fn cpu_clock() -> bool {
    std::env::var("MM_BENCH_CLOCK").is_ok_and(|v| v == "cpu")
}

/// CPU time of this thread so far (`ad_core::testing::thread_cpu_time`:
/// `/proc/thread-self/stat`, clock ticks of 10 ms).
fn thread_cpu_time() -> Duration {
    ad_core::testing::thread_cpu_time().expect("/proc/thread-self/stat (the CPU clock needs Linux)")
}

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

/// Whether the work outside criterion (the memory report of `mm_horizon`,
/// the single timed runs of `mm_state_dim`) named `name` was asked for: no
/// filter on the command line, or a filter that `name` contains or that
/// names its group (criterion's own filters are regular expressions; these
/// are plain substrings).
fn wanted(name: &str) -> bool {
    // Criterion's options that take a value (the value is not a filter).
    const WITH_VALUE: [&str; 12] = [
        "--profile-time",
        "--warm-up-time",
        "--measurement-time",
        "--sample-size",
        "--save-baseline",
        "--baseline",
        "--load-baseline",
        "--output-format",
        "--color",
        "--noise-threshold",
        "--significance-level",
        "--nresamples",
    ];
    let mut filters = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if WITH_VALUE.contains(&a.as_str()) {
            args.next();
        } else if !a.starts_with('-') {
            filters.push(a);
        }
    }
    let group = name.split('/').next().unwrap_or(name);
    filters.is_empty() || filters.iter().any(|f| name.contains(f.as_str()) || f.contains(group))
}

fn configure(g: &mut BenchmarkGroup<'_, WallTime>, seconds: u64) {
    g.warm_up_time(Duration::from_secs(1))
        .sampling_mode(SamplingMode::Flat)
        .sample_size(10);
    g.measurement_time(Duration::from_secs(if cpu_clock() { 10.max(seconds) } else { seconds }));
}

fn normal(r: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - r.random_range(0.0..1.0);
    let u2: f64 = r.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A GP of `d` state differences on `n` random inputs `[x, u]` (`E = d + 1`)
/// with moderate hyperparameters, as the peer's "untrained GPs on random
/// data".
fn model(d: usize, n: usize) -> SeGpModel {
    let mut r = rng(7);
    let e = d + 1;
    let x = Mat::<f64>::from_fn(n, e, |_, _| r.random_range(-2.0..2.0));
    let y = Mat::from_fn(n, d, |i, a| {
        0.1 * (x[(i, a)] + 0.5 * x[(i, e - 1)]).sin() + 0.01 * normal(&mut r)
    });
    let ls = Mat::from_fn(d, e, |_, _| r.random_range(1.0..2.0));
    SeGpModel::new(x.as_ref(), y.as_ref(), ls.as_ref(), &vec![0.05; d], &vec![1e-3; d]).expect("model")
}

/// A 25-basis RBF policy with sine squashing, `a_max = 1`.
fn policy(d: usize) -> AnyPolicy {
    let mut r = rng(8);
    let centres = Mat::from_fn(N_BASIS, d, |_, _| r.random_range(-1.0..1.0));
    let targets = Mat::from_fn(N_BASIS, 1, |_, _| 0.1 * normal(&mut r));
    let ls = Mat::from_fn(1, d, |_, _| 1.0);
    let options = RbfOptions {
        squash: Squash::Sin,
        ..RbfOptions::default()
    };
    AnyPolicy::Rbf(RbfPolicy::new(centres, targets, ls.as_ref(), vec![1.0], options).expect("policy"))
}

fn reward(d: usize) -> Reward {
    let mut t = vec![0.0; d];
    t[0] = 0.5;
    let mut w = vec![f64::INFINITY; d];
    w[0] = 1.0;
    Reward::Exponential(ExponentialReward::with_widths(&t, &w).expect("reward"))
}

fn init(d: usize) -> (Mat<f64>, Mat<f64>) {
    (
        Mat::from_fn(1, d, |_, j| if j == 0 { -0.5 } else { 0.0 }),
        Mat::from_fn(d, d, |i, j| if i == j { 1e-2 } else { 0.0 }),
    )
}

fn opts() -> RolloutOptions {
    RolloutOptions {
        reward_variance: false,
        ..RolloutOptions::default()
    }
}

/// One pass on the tape: `horizon` steps with the model's constants and the
/// policy's parameters, either as constants (a prediction: no node keeps
/// anything for a gradient) or as parameters followed by the reverse sweep
/// and the flat gradient.
fn pass(tape: &mut Tape, gp: &SeGpModel, pol: &AnyPolicy, horizon: usize, backward: bool, grad: &mut [f64]) -> f64 {
    tape.clear();
    let d = gp.num_outputs();
    let leaf = if backward { Leaf::Param } else { Leaf::Constant };
    let vars = pol.current_vars(tape, leaf).unwrap();
    let step = MmPropagator::build(tape, gp, pol, &vars, &MmConfig::default()).unwrap();
    let (m0, s0) = init(d);
    let b0 = Belief::constant(tape, m0.as_ref(), s0.as_ref()).unwrap();
    let out = ut::rollout(tape, &step, &b0, horizon, &reward(d), &opts()).unwrap();
    if backward {
        tape.backward(out.total).unwrap();
        pol.grad_into(tape, &vars, grad).unwrap();
    }
    tape.scalar_value(out.total).unwrap()
}

fn predict(tape: &mut Tape, gp: &SeGpModel, pol: &AnyPolicy, horizon: usize) -> f64 {
    let d = gp.num_outputs();
    let (m0, s0) = init(d);
    let t = mm::rollout_values(
        tape,
        gp,
        pol,
        &MmConfig::default(),
        m0.as_ref(),
        s0.as_ref(),
        horizon,
        &reward(d),
        &opts(),
    )
    .unwrap();
    t.total_reward()
}

fn bench_rollout(c: &mut Criterion) {
    let (gp, pol) = (model(2, N_TRAIN), policy(2));
    let mut grad = vec![0.0; pol.num_params()];
    let mut tape = Tape::new();
    let mut g = c.benchmark_group("mm_rollout");
    configure(&mut g, 5);
    for horizon in [25usize, 100] {
        run(&mut g, BenchmarkId::new("forward", horizon), || {
            pass(&mut tape, &gp, &pol, horizon, false, &mut grad)
        });
        run(&mut g, BenchmarkId::new("forward_backward", horizon), || {
            pass(&mut tape, &gp, &pol, horizon, true, &mut grad)
        });
    }
    g.finish();
}

fn bench_horizon(c: &mut Criterion) {
    let (gp, pol) = (model(2, N_TRAIN), policy(2));
    let mut tape = Tape::new();
    let mut g = c.benchmark_group("mm_horizon");
    configure(&mut g, 5);
    for horizon in [10usize, 100, 1000, 10000] {
        if horizon >= 10000 {
            g.measurement_time(Duration::from_secs(60));
        }
        run(&mut g, BenchmarkId::new("forward", horizon), || {
            predict(&mut tape, &gp, &pol, horizon)
        });
    }
    g.finish();
    // Memory: the tape after a rollout of each length (it is cleared every
    // 8 steps, so it holds the same number of nodes whatever T is).
    if !wanted("mm_horizon/memory") {
        return;
    }
    for horizon in [10usize, 100, 1000, 10000] {
        let mut t = Tape::new();
        predict(&mut t, &gp, &pol, horizon);
        eprintln!(
            "mm_horizon T = {horizon}: {} nodes and {} pooled buffers on the tape at the end; peak RSS so far {:.0} MB",
            t.len(),
            t.pooled_buffers(),
            peak_rss_mb()
        );
    }
}

fn bench_state_dim(c: &mut Criterion) {
    let mut g = c.benchmark_group("mm_state_dim");
    configure(&mut g, 5);
    for d in [2usize, 10] {
        let (gp, pol) = (model(d, N_TRAIN), policy(d));
        let mut tape = Tape::new();
        run(&mut g, BenchmarkId::new("forward_T25", d), || {
            predict(&mut tape, &gp, &pol, 25)
        });
    }
    g.finish();
    // D = 50 (and D = 100 with MM_BENCH_LARGE=1) take tens of seconds to
    // minutes a rollout: one timed run each, outside criterion.
    let mut dims = vec![50usize];
    if std::env::var("MM_BENCH_LARGE").is_ok_and(|v| v == "1") {
        dims.push(100);
    }
    for d in dims {
        if !wanted(&format!("mm_state_dim/forward_T25/{d}")) {
            continue;
        }
        let (gp, pol) = (model(d, N_TRAIN), policy(d));
        let mut tape = Tape::new();
        let (c0, w0) = (thread_cpu_time(), std::time::Instant::now());
        black_box(predict(&mut tape, &gp, &pol, 25));
        let (cpu, wall) = (thread_cpu_time() - c0, w0.elapsed());
        eprintln!(
            "mm_state_dim/forward_T25/{d}: one run, {:.2} s CPU, {:.2} s wall, peak RSS {:.0} MB",
            cpu.as_secs_f64(),
            wall.as_secs_f64(),
            peak_rss_mb()
        );
    }
}

/// The process's peak resident set size (`VmHWM` of `/proc/self/status`), MB.
fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn bench_kernel(c: &mut Criterion) {
    let mut g = c.benchmark_group("mm_kernel");
    configure(&mut g, 3);
    let base: Vec<f64> = (0..160_000).map(|i| -20.0 * (i as f64 / 160_000.0)).collect();
    let mut buf = base.clone();
    run(&mut g, BenchmarkId::new("exp", 160_000), || {
        buf.copy_from_slice(&base);
        mm::exp_in_place(&mut buf);
        buf[7]
    });
    for d in [1usize, 2] {
        let gp = model(d, N_TRAIN);
        let mut tape = Tape::new();
        run(&mut g, BenchmarkId::new("gp_moments_forward", d), || {
            tape.clear();
            let t = gp.on_tape(&mut tape);
            let m = tape.constant(Mat::from_fn(1, d + 1, |_, _| 0.1));
            let s = tape.constant(Mat::from_fn(d + 1, d + 1, |i, j| if i == j { 0.1 } else { 0.01 }));
            let out = mm::gp_moments(&mut tape, &t, m, s).unwrap();
            tape.value(out.cov).unwrap()[(0, 0)]
        });
        run(&mut g, BenchmarkId::new("gp_moments_forward_backward", d), || {
            tape.clear();
            let t = gp.on_tape(&mut tape);
            let m = tape.param(Mat::from_fn(1, d + 1, |_, _| 0.1));
            let s = tape.param(Mat::from_fn(d + 1, d + 1, |i, j| if i == j { 0.1 } else { 0.01 }));
            let out = mm::gp_moments(&mut tape, &t, m, s).unwrap();
            let tot = tape.sum(out.cov).unwrap();
            tape.backward(tot).unwrap();
            tape.value(out.cov).unwrap()[(0, 0)]
        });
    }
    g.finish();
}

criterion_group!(benches, bench_rollout, bench_horizon, bench_state_dim, bench_kernel);
criterion_main!(benches);
