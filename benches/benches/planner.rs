//! The planner's objective and its gradient as the learner evaluates them
//! in a policy optimisation (`benches::planner`): a shipped config, its
//! random trial, its model trained on that trial, the policy the first
//! optimisation starts from.
//!
//! - `planner/objective/<config>`: `J(theta)`, the policy's parameters as
//!   constants;
//! - `planner/objective_gradient/<config>`: `J` and `dJ/dtheta`, what one
//!   optimiser iteration costs.
//!
//! The configs: `mountain_car_pilco` (SE-GP, moment matching),
//! `mountain_car_dkl` (deep kernel, the unscented transform with the
//! policy's exact moments, a noisy reading and the action cost),
//! `cartpole_pilco` and `cartpole_dkl` (the same pairs on the four-state
//! cart-pole).
//!
//! `cargo bench -p benches --bench planner` (`BENCH_CLOCK=cpu` for the
//! thread's CPU time).

use std::hint::black_box;
use std::time::Duration;

use ad_core::Tape;
use benches::planner::PlannerCase;
use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, SamplingMode};

/// The configs timed, as named in `configs/`.
const CONFIGS: [&str; 4] = [
    "mountain_car_pilco",
    "mountain_car_dkl",
    "cartpole_pilco",
    "cartpole_dkl",
];

fn planner<M: Measurement>(c: &mut Criterion<M>) {
    let mut g = c.benchmark_group("planner");
    g.warm_up_time(Duration::from_secs(1))
        .sampling_mode(SamplingMode::Flat)
        .sample_size(10)
        .measurement_time(Duration::from_secs(5));
    for name in CONFIGS {
        let case = PlannerCase::shipped(&format!("{name}.toml")).expect("a shipped config and its first model");
        let planner = case.planner();
        let mut tape = Tape::new();
        let mut grad = vec![0.0; case.theta().len()];
        g.bench_function(BenchmarkId::new("objective", name), |b| {
            b.iter(|| {
                black_box(
                    planner
                        .objective(&mut tape, case.policy(), case.theta(), None)
                        .expect("objective"),
                )
            })
        });
        g.bench_function(BenchmarkId::new("objective_gradient", name), |b| {
            b.iter(|| {
                black_box(
                    planner
                        .objective(&mut tape, case.policy(), case.theta(), Some(&mut grad))
                        .expect("objective"),
                )
            })
        });
    }
    g.finish();
}

fn main() {
    benches::clock::main(planner, planner);
}
