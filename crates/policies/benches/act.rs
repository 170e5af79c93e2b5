//! The fast path: actions per second of each policy off the tape, and one
//! tape forward-and-backward pass of a sigma-point batch for comparison.

use ad_core::{Mat, Tape};
use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use policies::{Leaf, LinearConfig, MlpConfig, Policy, PolicyConfig, RbfConfig, StateDistribution};

fn policies_to_bench() -> Vec<(&'static str, policies::AnyPolicy)> {
    let init = StateDistribution::diagonal(vec![0.0; 4], &[0.1; 4]).expect("valid");
    let a_max = [10.0];
    vec![
        (
            "rbf_50",
            PolicyConfig::Rbf(RbfConfig::default())
                .build(&a_max, &init, 1)
                .expect("valid"),
        ),
        (
            "rbf_50_direct",
            PolicyConfig::Rbf(RbfConfig {
                weights: policies::RbfWeights::Direct,
                ..RbfConfig::default()
            })
            .build(&a_max, &init, 1)
            .expect("valid"),
        ),
        (
            "linear",
            PolicyConfig::Linear(LinearConfig::default())
                .build(&a_max, &init, 1)
                .expect("valid"),
        ),
        (
            "mlp_32x32",
            PolicyConfig::Mlp(MlpConfig::default())
                .build(&a_max, &init, 1)
                .expect("valid"),
        ),
    ]
}

fn act(c: &mut Criterion) {
    let mut group = c.benchmark_group("act");
    for (name, p) in policies_to_bench() {
        let x = [0.1, -0.2, 0.3, 0.05];
        let mut u = [0.0];
        group.bench_function(name, |b| {
            b.iter(|| {
                p.act(std::hint::black_box(&x), &mut u).expect("valid");
                u[0]
            })
        });
    }
    group.finish();
}

fn tape(c: &mut Criterion) {
    let mut group = c.benchmark_group("tape_forward_backward_9_points");
    for (name, p) in policies_to_bench() {
        let x = Mat::from_fn(9, 4, |i, j| 0.1 * (i as f64) - 0.05 * (j as f64));
        let mut tape = Tape::new();
        let mut grad = vec![0.0; p.num_params()];
        group.bench_function(name, |b| {
            b.iter_batched(
                || (),
                |()| {
                    tape.clear();
                    let vars = p.current_vars(&mut tape, Leaf::Param).expect("valid");
                    let xv = tape.constant_ref(x.as_ref());
                    let u = p.forward(&mut tape, &vars, xv).expect("valid");
                    let s = tape.sum(u).expect("valid");
                    tape.backward(s).expect("valid");
                    p.grad_into(&tape, &vars, &mut grad).expect("valid");
                    grad[0]
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

/// Only putting the parameters on the tape (for the RBF policy this holds
/// the pseudo-target solves).
fn vars(c: &mut Criterion) {
    let mut group = c.benchmark_group("tape_vars");
    for (name, p) in policies_to_bench() {
        let mut tape = Tape::new();
        group.bench_function(name, |b| {
            b.iter(|| {
                tape.clear();
                let vars = p.current_vars(&mut tape, Leaf::Param).expect("valid");
                vars.params().len()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, act, tape, vars);
criterion_main!(benches);
