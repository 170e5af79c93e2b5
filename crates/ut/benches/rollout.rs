//! UT rollouts on models written as closures of plain ad-core ops (built
//! in `tests/cases/support.rs` and below), at `n = 400` points, `D = 2`,
//! `F = 1`, with a 25-basis RBF-like policy: a DKL-like model (an MLP
//! [32, 64, 16] feature map in front of the kernel, as the PyTorch peer),
//! forward and forward + backward at `T = 10, 25, 100`, and a
//! state-dimension sweep (`D = 2 .. 100`, `T = 25`) with one kernel shared
//! by the outputs. The UT against moment matching on one SE-GP model, and
//! its horizon sweep, are the workspace's `rollout` benchmark
//! (`cargo bench -p benches --bench rollout`).
//!
//! Run: `cargo bench -p ut --bench rollout`;
//! results are recorded in `docs/performance.md`, section `ut`. With
//! `UT_BENCH_CLOCK=cpu` the time measured is the benchmark thread's CPU time
//! (`utime + stime` of `/proc/thread-self/stat`, 10 ms ticks, so every
//! sample is made to last about a second) instead of the wall clock: on a
//! machine shared with other jobs that is the time the rollout itself needs.

use std::hint::black_box;
use std::time::Duration;

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape, Var};
use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, SamplingMode, criterion_group, criterion_main};
use rand::RngExt;
use ut::{Belief, ExponentialReward, Prediction, Reward, RolloutOptions, StepConfig, UtPropagator, rollout};

#[path = "../tests/cases/support.rs"]
mod support;

use support::{RbfPolicy, rbf_on_tape};

const N_TRAIN: usize = 400;

/// Whether to measure thread CPU time (`UT_BENCH_CLOCK=cpu`).
fn cpu_clock() -> bool {
    std::env::var("UT_BENCH_CLOCK").is_ok_and(|v| v == "cpu")
}

/// CPU time of this thread so far (`ad_core::testing::thread_cpu_time`:
/// `/proc/thread-self/stat`, clock ticks of 10 ms).
fn thread_cpu_time() -> Duration {
    ad_core::testing::thread_cpu_time().expect("/proc/thread-self/stat (the CPU clock needs Linux)")
}

/// Benchmarks `f` with the wall clock, or with thread CPU time.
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

/// Sampling settings: in CPU-clock mode flat samples of about a second each.
fn configure(g: &mut BenchmarkGroup<'_, WallTime>, samples: usize, seconds: u64) {
    g.warm_up_time(Duration::from_secs(1));
    if cpu_clock() {
        g.sampling_mode(SamplingMode::Flat)
            .sample_size(10)
            .measurement_time(Duration::from_secs(10));
    } else {
        g.sample_size(samples).measurement_time(Duration::from_secs(seconds));
    }
}
const N_BASIS: usize = 25;

fn reward(d: usize) -> Reward {
    let mut w = Mat::<f64>::zeros(d, d);
    w[(0, 0)] = 0.5;
    let mut t = vec![0.0; d];
    t[0] = 0.5;
    Reward::Exponential(ExponentialReward::new(&t, w.as_ref()).unwrap())
}

fn init(d: usize) -> (Mat<f64>, Mat<f64>) {
    let m = Mat::from_fn(1, d, |_, j| if j == 0 { -0.5 } else { 0.0 });
    let s = Mat::from_fn(d, d, |i, j| if i == j { 1e-3 } else { 0.0 });
    (m, s)
}

fn config(model_variance: bool) -> StepConfig {
    StepConfig {
        model_variance,
        ..StepConfig::default()
    }
}

// ----- a DKL-like model: MLP features in front of the SE kernel ------------------

/// An MLP `E -> 32 -> 64 -> 16 -> E` with ReLU (batch norm in evaluation
/// mode is an affine map, folded into the weights), then one SE kernel per
/// output on the features, with `Phi(X)`, `L` and `beta` as constants.
struct DklLike {
    layers: Vec<(Mat<f64>, Mat<f64>)>,
    features: Mat<f64>,
    inv_l2: Mat<f64>,
    sf2: f64,
    chol: Mat<f64>,
    beta: Mat<f64>,
}

impl DklLike {
    fn random(seed: u64, n: usize, e: usize, d: usize) -> Self {
        let mut r = rng(seed);
        let sizes = [e, 32, 64, 16, e];
        let layers: Vec<(Mat<f64>, Mat<f64>)> = sizes
            .windows(2)
            .map(|w| {
                let s = (1.0 / w[0] as f64).sqrt();
                (
                    random_matrix(&mut r, w[0], w[1]) * s,
                    random_matrix(&mut r, 1, w[1]) * 0.1,
                )
            })
            .collect();
        let x = random_matrix(&mut r, n, e) * 2.0;
        let mut feats = x;
        for (k, (w, b)) in layers.iter().enumerate() {
            let mut h = &feats * w;
            for i in 0..h.nrows() {
                for j in 0..h.ncols() {
                    h[(i, j)] += b[(0, j)];
                    if k + 1 < layers.len() {
                        h[(i, j)] = h[(i, j)].max(0.0);
                    }
                }
            }
            feats = h;
        }
        let inv_l2 = Mat::from_fn(1, e, |_, _| 1.0 / r.random_range(0.8f64..2.0).powi(2));
        let sf2 = 0.01;
        let mut ky = Mat::from_fn(n, n, |i, j| {
            let d2: f64 = (0..e)
                .map(|k| inv_l2[(0, k)] * (feats[(i, k)] - feats[(j, k)]).powi(2))
                .sum();
            sf2 * (-0.5 * d2).exp()
        });
        for i in 0..n {
            ky[(i, i)] += 1e-4;
        }
        let chol = ky.llt(faer::Side::Lower).unwrap().L().to_owned();
        let beta = random_matrix(&mut r, n, d) * 0.05;
        Self {
            layers,
            features: feats,
            inv_l2,
            sf2,
            chol,
            beta,
        }
    }

    /// The model closure; the `n x n` factor goes on the tape only when
    /// `variance` (a mean-only model never reads it).
    fn model(
        &self,
        tape: &mut Tape,
        variance: bool,
    ) -> impl Fn(&mut Tape, Var, bool) -> ut::Result<Prediction> + use<> {
        let layers: Vec<(Var, Var)> = self
            .layers
            .iter()
            .map(|(w, b)| (tape.constant_ref(w.as_ref()), tape.constant_ref(b.as_ref())))
            .collect();
        let feats = tape.constant_ref(self.features.as_ref());
        let inv_l2 = tape.constant_ref(self.inv_l2.as_ref());
        let chol = variance.then(|| tape.constant_ref(self.chol.as_ref()));
        let beta = tape.constant_ref(self.beta.as_ref());
        let sf2 = self.sf2;
        move |t: &mut Tape, x: Var, want: bool| {
            let mut h = x;
            for (k, &(w, b)) in layers.iter().enumerate() {
                let z = t.matmul(h, w)?;
                let z = t.add(z, b)?;
                h = if k + 1 < layers.len() { t.relu(z)? } else { z };
            }
            // k* = k(Phi(X), Phi(x)), n x m.
            let d2 = t.sqdist(feats, h, Some(inv_l2))?;
            let e = t.scale(d2, -0.5)?;
            let e = t.exp(e)?;
            let ks = t.scale(e, sf2)?;
            let mean = t.matmul_tn(ks, beta)?;
            let variance = if want {
                let chol = chol.ok_or(ut::UtError::MissingVariance)?;
                let v = t.solve_lower(chol, ks)?;
                let sq = t.square(v)?;
                let s = t.sum_rows(sq)?;
                let st = t.transpose(s)?;
                let neg = t.neg(st)?;
                let v1 = t.shift(neg, sf2)?;
                let d = t.shape(mean)?.1;
                let parts = vec![v1; d];
                Some(t.hcat(&parts)?)
            } else {
                None
            };
            Ok(Prediction { mean, variance })
        }
    }
}

fn bench_dkl_like(c: &mut Criterion) {
    let dkl = DklLike::random(3, N_TRAIN, 3, 2);
    let policy = RbfPolicy::random(2, N_BASIS, 2, 1, 1.0, 0.5, 1.0);
    let mut g = c.benchmark_group("ut_dkl_like");
    configure(&mut g, 20, 4);
    let mut tape = Tape::new();
    for horizon in [10usize, 25, 100] {
        for (label, variance) in [("var", true), ("mean_only", false)] {
            for backward in [false, true] {
                let name = format!("{}_{label}", if backward { "forward_backward" } else { "forward" });
                run(&mut g, BenchmarkId::new(name, horizon), || {
                    tape.clear();
                    let model = dkl.model(&mut tape, variance);
                    let (vars, pol) = rbf_on_tape(&mut tape, &policy, true);
                    let step = UtPropagator::new(config(variance), pol, model);
                    let (m0, s0) = init(2);
                    let b0 = Belief::constant(&mut tape, m0.as_ref(), s0.as_ref()).unwrap();
                    let opts = RolloutOptions {
                        reward_variance: false,
                        ..RolloutOptions::default()
                    };
                    let out = rollout(&mut tape, &step, &b0, horizon, &reward(2), &opts).unwrap();
                    if backward {
                        tape.backward(out.total).unwrap();
                        black_box(tape.grad(vars[1]).unwrap()[(0, 0)]);
                    }
                    black_box(tape.scalar_value(out.total).unwrap())
                });
            }
        }
    }
    g.finish();
}

// ----- state-dimension sweep -------------------------------------------------------

/// One SE kernel shared by all `D` outputs (one `L`, `beta` of `n x D`), as
/// a model with one feature map would have; per-output kernels multiply the
/// model cost by `D`.
struct SharedGp {
    x: Mat<f64>,
    inv_l2: Mat<f64>,
    sf2: f64,
    chol: Mat<f64>,
    beta: Mat<f64>,
}

impl SharedGp {
    fn random(seed: u64, n: usize, e: usize, d: usize) -> Self {
        let mut r = rng(seed);
        let x = random_matrix(&mut r, n, e) * 2.0;
        let inv_l2 = Mat::from_fn(1, e, |_, _| {
            1.0 / (r.random_range(0.8f64..2.0) * (e as f64).sqrt()).powi(2)
        });
        let sf2 = 0.01;
        let mut ky = Mat::from_fn(n, n, |i, j| {
            let d2: f64 = (0..e).map(|k| inv_l2[(0, k)] * (x[(i, k)] - x[(j, k)]).powi(2)).sum();
            sf2 * (-0.5 * d2).exp()
        });
        for i in 0..n {
            ky[(i, i)] += 1e-3;
        }
        let chol = ky.llt(faer::Side::Lower).unwrap().L().to_owned();
        let beta = random_matrix(&mut r, n, d) * 0.05;
        Self {
            x,
            inv_l2,
            sf2,
            chol,
            beta,
        }
    }

    fn model(&self, tape: &mut Tape) -> impl Fn(&mut Tape, Var, bool) -> ut::Result<Prediction> + use<> {
        let x = tape.constant_ref(self.x.as_ref());
        let inv_l2 = tape.constant_ref(self.inv_l2.as_ref());
        let chol = tape.constant_ref(self.chol.as_ref());
        let beta = tape.constant_ref(self.beta.as_ref());
        let (sf2, d) = (self.sf2, self.beta.ncols());
        move |t: &mut Tape, xs: Var, want: bool| {
            // k* = k(X, xs), n x m.
            let d2 = t.sqdist(x, xs, Some(inv_l2))?;
            let e = t.scale(d2, -0.5)?;
            let e = t.exp(e)?;
            let ks = t.scale(e, sf2)?;
            let mean = t.matmul_tn(ks, beta)?;
            let variance = if want {
                let v = t.solve_lower(chol, ks)?;
                let sq = t.square(v)?;
                let s = t.sum_rows(sq)?;
                let st = t.transpose(s)?;
                let neg = t.neg(st)?;
                let v1 = t.shift(neg, sf2)?;
                let ones = t.constant(Mat::from_fn(1, d, |_, _| 1.0));
                Some(t.mul(v1, ones)?)
            } else {
                None
            };
            Ok(Prediction { mean, variance })
        }
    }
}

fn bench_dimension(c: &mut Criterion) {
    let mut g = c.benchmark_group("ut_dimension");
    configure(&mut g, 10, 3);
    let mut tape = Tape::new();
    for d in [2usize, 10, 50, 100] {
        let gp = SharedGp::random(5, N_TRAIN, d + 1, d);
        let policy = RbfPolicy::random(6, N_BASIS, d, 1, 1.0, 0.5, 1.0);
        let (m0, s0) = init(d);
        let r = reward(d);
        for backward in [false, true] {
            let name = if backward {
                "forward_backward_var"
            } else {
                "forward_var"
            };
            run(&mut g, BenchmarkId::new(name, d), || {
                tape.clear();
                let model = gp.model(&mut tape);
                let (vars, pol) = rbf_on_tape(&mut tape, &policy, true);
                let step = UtPropagator::new(config(true), pol, model);
                let b0 = Belief::constant(&mut tape, m0.as_ref(), s0.as_ref()).unwrap();
                let opts = RolloutOptions {
                    reward_variance: false,
                    ..RolloutOptions::default()
                };
                let out = rollout(&mut tape, &step, &b0, 25, &r, &opts).unwrap();
                if backward {
                    tape.backward(out.total).unwrap();
                    black_box(tape.grad(vars[1]).unwrap()[(0, 0)]);
                }
                black_box(tape.scalar_value(out.total).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_dkl_like, bench_dimension);
criterion_main!(benches);
