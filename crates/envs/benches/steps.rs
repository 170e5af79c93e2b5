//! Steps per second: mountain car (target: over 10^7) and the swimmer
//! (target: thousands per second, MuJoCo's own speed on this model).
//!
//! Each iteration runs `STEPS` steps through `Env::step_into` (checked
//! action, no allocation), resetting whenever an episode ends, so every
//! timed call is a full step. A swimmer step is 0.04 simulated seconds
//! (4 RK4 steps, 16 evaluations of the dynamics), so simulated seconds per
//! wall second are 0.04 times the reported steps per second.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use envs::{Env, MountainCar, MountainCarConfig, Swimmer};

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

const SWIMMER_STEPS: u64 = 1_000;

fn swimmer_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("swimmer");
    group.throughput(Throughput::Elements(SWIMMER_STEPS));
    // A travelling-wave gait (hits the joint limits now and then) and
    // random-looking actions.
    let gait: Vec<[f64; 2]> = (0..64)
        .map(|i| {
            let t = i as f64 * 0.04 * std::f64::consts::TAU;
            [t.sin(), (t - 1.5).sin()]
        })
        .collect();
    let jitter: Vec<[f64; 2]> = (0..64)
        .map(|i| [((i as f64) * 0.77).sin(), ((i as f64) * 1.31).cos()])
        .collect();
    for (name, actions) in [("gait", gait), ("jitter", jitter)] {
        let mut env = Swimmer::new();
        let mut observation = [0.0; 8];
        group.bench_function(name, |b| {
            b.iter(|| {
                let mut total = 0.0;
                if env.reset(0).is_err() {
                    return total;
                }
                for i in 0..SWIMMER_STEPS as usize {
                    match env.step_into(black_box(&actions[i & 63]), &mut observation) {
                        Ok(outcome) => total += outcome.reward,
                        Err(_) => total = f64::NAN,
                    }
                }
                black_box(total)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, mountain_car_steps, swimmer_steps);
criterion_main!(benches);
