//! Property tests of the wrappers: with zero noise they change nothing,
//! bit for bit, and action repeat k is k manual steps.

use envs::{
    ActionNoise, ActionRepeat, CartPole, Env, InitialStateRange, MountainCar, ObservationNoise, Pendulum, Step,
    TimeLimit,
};
use proptest::prelude::*;

/// Which system a case runs on.
#[derive(Debug, Clone, Copy)]
enum System {
    MountainCar,
    Pendulum,
    CartPole,
}

fn system() -> impl Strategy<Value = System> {
    prop_oneof![
        Just(System::MountainCar),
        Just(System::Pendulum),
        Just(System::CartPole)
    ]
}

fn make(system: System) -> Box<dyn Env> {
    match system {
        System::MountainCar => Box::new(MountainCar::new()),
        System::Pendulum => Box::new(Pendulum::new()),
        System::CartPole => Box::new(CartPole::new()),
    }
}

/// An initial state for `system` (in units of its natural range).
fn initial_state(system: System, u: &[f64; 4]) -> Vec<f64> {
    match system {
        System::MountainCar => vec![-1.2 + 1.8 * u[0], 0.07 * (2.0 * u[1] - 1.0)],
        System::Pendulum => vec![6.0 * (u[0] - 0.5), 8.0 * (u[1] - 0.5)],
        System::CartPole => u.iter().map(|x| 2.0 * x - 1.0).collect(),
    }
}

/// Actions, including some outside the bounds (clipped by the systems).
fn actions() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-12.0..12.0f64, 1..60)
}

fn scale(system: System, a: f64) -> f64 {
    match system {
        System::MountainCar => a / 8.0,
        System::Pendulum => a / 4.0,
        System::CartPole => a,
    }
}

/// Steps until the episode ends; `None` after the end instead of the error.
fn run(env: &mut dyn Env, state: &[f64], actions: &[f64]) -> (Vec<f64>, Vec<Step>) {
    let first = env.reset_to(state).expect("valid state");
    let mut steps = Vec::new();
    for &a in actions {
        let step = env.step(&[a]).expect("valid action");
        let done = step.terminated || step.truncated;
        steps.push(step);
        if done {
            break;
        }
    }
    (first, steps)
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn assert_bit_identical(a: &(Vec<f64>, Vec<Step>), b: &(Vec<f64>, Vec<Step>)) {
    assert_eq!(bits(&a.0), bits(&b.0));
    assert_eq!(a.1.len(), b.1.len());
    for (x, y) in a.1.iter().zip(&b.1) {
        assert_eq!(bits(&x.observation), bits(&y.observation));
        assert_eq!(x.reward.to_bits(), y.reward.to_bits());
        assert_eq!((x.terminated, x.truncated), (y.terminated, y.truncated));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn zero_noise_wrappers_are_bit_identical(
        system in system(),
        u in prop::array::uniform4(0.0..1.0f64),
        raw in actions(),
        seed in any::<u64>(),
    ) {
        let state = initial_state(system, &u);
        let actions: Vec<f64> = raw.iter().map(|&a| scale(system, a)).collect();
        let plain = run(&mut *make(system), &state, &actions);

        let mut action_noise = ActionNoise::new(make(system), 0.0, seed).unwrap();
        assert_bit_identical(&plain, &run(&mut action_noise, &state, &actions));

        let mut obs_noise = ObservationNoise::new(make(system), 0.0, seed).unwrap();
        assert_bit_identical(&plain, &run(&mut obs_noise, &state, &actions));

        // Stacked, with a repeat of 1 and a limit longer than the run.
        let stacked = TimeLimit::new(
            ActionRepeat::new(
                ObservationNoise::new(ActionNoise::new(make(system), 0.0, seed).unwrap(), 0.0, seed)
                    .unwrap(),
                1,
            )
            .unwrap(),
            10_000,
        )
        .unwrap();
        let mut stacked = stacked;
        assert_bit_identical(&plain, &run(&mut stacked, &state, &actions));
    }

    #[test]
    fn zero_noise_with_seeded_reset_is_bit_identical(
        system in system(),
        seed in any::<u64>(),
        raw in actions(),
    ) {
        let actions: Vec<f64> = raw.iter().map(|&a| scale(system, a)).collect();
        let mut plain = make(system);
        let mut wrapped =
            ObservationNoise::new(ActionNoise::new(make(system), 0.0, 3).unwrap(), 0.0, 4).unwrap();
        prop_assert_eq!(bits(&plain.reset(seed).unwrap()), bits(&wrapped.reset(seed).unwrap()));
        for &a in &actions {
            let (x, y) = (plain.step(&[a]), wrapped.step(&[a]));
            prop_assert_eq!(&x, &y);
            if x.is_err() {
                break;
            }
        }
    }

    #[test]
    fn action_repeat_is_k_manual_steps(
        system in system(),
        u in prop::array::uniform4(0.0..1.0f64),
        raw in actions(),
        k in 1usize..6,
    ) {
        let state = initial_state(system, &u);
        let actions: Vec<f64> = raw.iter().map(|&a| scale(system, a)).collect();
        let mut manual = make(system);
        let mut repeated = ActionRepeat::new(make(system), k).unwrap();
        manual.reset_to(&state).unwrap();
        repeated.reset_to(&state).unwrap();
        for &a in &actions {
            let outer = repeated.step(&[a]).unwrap();
            let mut reward = 0.0;
            let mut last = None;
            for _ in 0..k {
                let step = manual.step(&[a]).unwrap();
                reward += step.reward;
                let done = step.terminated || step.truncated;
                last = Some(step);
                if done {
                    break;
                }
            }
            let last = last.unwrap();
            prop_assert_eq!(bits(&outer.observation), bits(&last.observation));
            prop_assert_eq!(outer.reward.to_bits(), reward.to_bits());
            prop_assert_eq!((outer.terminated, outer.truncated), (last.terminated, last.truncated));
            prop_assert_eq!(bits(repeated.state()), bits(manual.state()));
            if outer.terminated || outer.truncated {
                break;
            }
        }
    }

    #[test]
    fn initial_state_range_draws_inside(
        seed in any::<u64>(),
        low in -1.0..0.0f64,
        width in 0.0..0.5f64,
    ) {
        let mut env =
            InitialStateRange::new(MountainCar::new(), &[low, 0.0], &[low + width, 0.0]).unwrap();
        env.reset(seed).unwrap();
        let s = env.state();
        prop_assert!(s[0] >= low && (s[0] < low + width || width == 0.0));
        prop_assert_eq!(s[1], 0.0);
    }

    #[test]
    fn noise_stays_within_sigma(
        sigma in 0.0..0.5f64,
        seed in any::<u64>(),
        raw in actions(),
    ) {
        let mut env = ObservationNoise::new(CartPole::new(), sigma, seed).unwrap();
        let obs = env.reset(seed).unwrap();
        for (o, s) in obs.iter().zip(env.state()) {
            prop_assert!((o - s).abs() <= sigma);
        }
        for &a in &raw {
            let step = env.step(&[a]).unwrap();
            for (o, s) in step.observation.iter().zip(env.state()) {
                prop_assert!((o - s).abs() <= sigma * (1.0 + 1e-12));
            }
            if step.truncated {
                break;
            }
        }
    }
}
