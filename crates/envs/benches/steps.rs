//! Mountain-car steps per second (target: over 10^7).
//!
//! Each iteration runs `STEPS` steps through `Env::step_into` (checked
//! action, no allocation), resetting whenever an episode ends, so every
//! timed call is a full step.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use envs::{Env, MountainCar, MountainCarConfig};

const STEPS: u64 = 10_000;

fn mountain_car_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("mountain_car");
    group.throughput(Throughput::Elements(STEPS));
    // A fixed action pattern that also takes both clipping branches.
    let actions: Vec<[f64; 1]> = (0..64).map(|i| [((i as f64) * 0.37).sin() * 1.5]).collect();
    for (name, round) in [("f32_state", true), ("f64_state", false)] {
        let config = MountainCarConfig {
            round_state_to_f32: round,
            ..Default::default()
        };
        let mut env = MountainCar::with_config(config);
        let mut observation = [0.0; 2];
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut total = 0.0;
                let mut ended = 0u32;
                if env.reset_to(&[-0.5, 0.0]).is_err() {
                    return (total, ended);
                }
                for i in 0..STEPS as usize {
                    let action = black_box(&actions[i & 63]);
                    match env.step_into(action, &mut observation) {
                        Ok(outcome) => {
                            total += outcome.reward;
                            if outcome.done() {
                                ended += 1;
                                env.reset_to(&[-0.5, 0.0]).ok();
                            }
                        }
                        Err(_) => ended += 1000,
                    }
                }
                black_box((total, ended))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, mountain_car_steps);
criterion_main!(benches);
