//! Constructed mountain-car cases the reference files do not reach:
//! termination, the left wall, the speed limit, clipping and the
//! behaviour after the end of an episode.

use envs::{Env, EnvError, MountainCar};

fn f32r(x: f64) -> f64 {
    x as f32 as f64
}

/// One step of maths.md 8.1 written out, for the expected values.
fn spec_step(position: f64, velocity: f64, action: f64) -> (f64, f64, bool, f64) {
    let force = action.clamp(-1.0, 1.0);
    let mut v = velocity + (force * 0.0015 - 0.0025 * (3.0 * position).cos());
    v = v.clamp(-0.07, 0.07);
    let p = (position + v).clamp(-1.2, 0.6);
    if p == -1.2 && v < 0.0 {
        v = 0.0;
    }
    let terminated = p >= 0.45 && v >= 0.0;
    let reward = if terminated { 100.0 } else { 0.0 } - action * action * 0.1;
    (f32r(p), f32r(v), terminated, reward)
}

#[test]
fn reaching_the_goal_terminates_with_the_bonus() {
    let mut env = MountainCar::new();
    env.reset_to(&[0.44, 0.05]).unwrap();
    let step = env.step(&[0.5]).unwrap();
    let (p, v, terminated, reward) = spec_step(0.44, 0.05, 0.5);
    assert!(terminated && step.terminated && !step.truncated);
    assert_eq!(step.reward, reward);
    assert_eq!(step.reward, 100.0 - 0.25 * 0.1);
    assert_eq!(step.observation, vec![p, v]);
    assert_eq!(env.step(&[0.0]), Err(EnvError::EpisodeEnded { terminated: true }));
    // A reset starts a new episode.
    env.reset(0).unwrap();
    assert!(env.step(&[0.0]).is_ok());
}

#[test]
fn past_the_goal_but_rolling_back_does_not_terminate() {
    let mut env = MountainCar::new();
    env.reset_to(&[0.55, -0.06]).unwrap();
    let step = env.step(&[-1.0]).unwrap();
    assert!(step.observation[0] >= 0.45 && step.observation[1] < 0.0);
    assert!(!step.terminated);
    assert_eq!(step.reward, -0.1);
}

#[test]
fn goal_at_the_right_wall() {
    // Clipped to 0.6 with positive velocity: terminated.
    let mut env = MountainCar::new();
    env.reset_to(&[0.59, 0.07]).unwrap();
    let step = env.step(&[1.0]).unwrap();
    assert_eq!(step.observation[0], f32r(0.6));
    assert!(step.terminated);
}

#[test]
fn left_wall_stops_the_car() {
    let mut env = MountainCar::new();
    env.reset_to(&[-1.19, -0.06]).unwrap();
    let step = env.step(&[-1.0]).unwrap();
    assert_eq!(step.observation, vec![f32r(-1.2), 0.0]);
    assert_eq!(env.state(), &[f32r(-1.2), 0.0]);
    assert_eq!(spec_step(-1.19, -0.06, -1.0), (f32r(-1.2), 0.0, false, -0.1));
    // At the wall, pushing right: the velocity is kept.
    let step = env.step(&[1.0]).unwrap();
    assert!(step.observation[1] > 0.0);
}

#[test]
fn speed_limit_and_unclipped_reward() {
    let mut a = MountainCar::new();
    let mut b = MountainCar::new();
    a.reset_to(&[-0.5, 0.0699]).unwrap();
    b.reset_to(&[-0.5, 0.0699]).unwrap();
    let sa = a.step(&[3.0]).unwrap();
    let sb = b.step(&[1.0]).unwrap();
    // The force is clipped to 1: same state...
    assert_eq!(sa.observation, sb.observation);
    assert_eq!(sa.observation[1], f32r(0.07));
    // ...but the reward squares the unclipped action.
    assert_eq!(sa.reward, -(3.0 * 3.0 * 0.1));
    assert_eq!(sb.reward, -0.1);
}

#[test]
fn every_step_matches_the_written_out_spec() {
    let mut env = MountainCar::new();
    env.reset_to(&[-0.52, 0.0]).unwrap();
    let (mut p, mut v) = (-0.52, 0.0);
    for t in 0..400 {
        let action = if (t / 40) % 2 == 0 { 1.3 } else { -0.9 };
        let step = env.step(&[action]).unwrap();
        let (np, nv, term, reward) = spec_step(p, v, action);
        assert_eq!(step.observation, vec![np, nv], "step {t}");
        assert_eq!(step.reward, reward);
        assert_eq!(step.terminated, term);
        (p, v) = (np, nv);
        if term {
            return;
        }
    }
}
