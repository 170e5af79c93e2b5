//! Mountain-car steps per second (target: over 10^7).

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use envs::{Env, MountainCar, MountainCarConfig};

const STEPS: u64 = 10_000;

fn mountain_car_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("mountain_car");
    group.throughput(Throughput::Elements(STEPS));
    for (name, round) in [("f32_state", true), ("f64_state", false)] {
        let config = MountainCarConfig {
            round_state_to_f32: round,
            max_episode_steps: None,
        };
        let mut env = MountainCar::with_config(config);
        let mut observation = [0.0; 2];
        // A fixed action pattern with every branch of the clip taken.
        let actions: Vec<[f64; 1]> = (0..64).map(|i| [((i as f64) * 0.37).sin() * 1.5]).collect();
        group.bench_function(name, |b| {
            b.iter(|| {
                env.reset_to(&[-0.5, 0.0]).ok();
                let mut total = 0.0;
                for i in 0..STEPS as usize {
                    let action = black_box(&actions[i & 63]);
                    if let Ok(outcome) = env.step_into(action, &mut observation) {
                        total += outcome.reward;
                    }
                }
                black_box((total, observation))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, mountain_car_steps);
criterion_main!(benches);
