//! Cart-pole: one control period against an independent, very fine
//! solution, and the conservation laws of the frictionless system.

use envs::{CartPole, CartPoleConfig, Env};

/// The equations of motion from the Lagrangian of a cart with a uniform
/// rod, as a 2x2 mass-matrix solve (a different route to maths.md 8.2):
///
/// ```text
/// [ M + m            m l/2 cos th ] [ddx ]   [ f - b dx + m l/2 dth^2 sin th ]
/// [ m l/2 cos th     m l^2 / 3    ] [ddth] = [ -m g l/2 sin th               ]
/// ```
fn lagrangian(c: &CartPoleConfig, z: &[f64; 4], f: f64) -> [f64; 4] {
    let [_, dx, dth, th] = *z;
    let (big_m, m, l, b, g) = (c.cart_mass, c.pole_mass, c.pole_length, c.friction, c.gravity);
    let (a11, a12, a22) = (big_m + m, 0.5 * m * l * th.cos(), m * l * l / 3.0);
    let r1 = f - b * dx + 0.5 * m * l * dth * dth * th.sin();
    let r2 = -0.5 * m * g * l * th.sin();
    let det = a11 * a22 - a12 * a12;
    let ddx = (r1 * a22 - a12 * r2) / det;
    let ddth = (a11 * r2 - a12 * r1) / det;
    [dx, ddx, ddth, dth]
}

/// Classical RK4 with `n` steps, written independently of the crate's.
fn fine_solution(c: &CartPoleConfig, z0: [f64; 4], f: f64, n: usize) -> [f64; 4] {
    let h = c.dt / n as f64;
    let mut z = z0;
    let add = |z: &[f64; 4], k: &[f64; 4], s: f64| -> [f64; 4] {
        [z[0] + s * k[0], z[1] + s * k[1], z[2] + s * k[2], z[3] + s * k[3]]
    };
    for _ in 0..n {
        let k1 = lagrangian(c, &z, f);
        let k2 = lagrangian(c, &add(&z, &k1, h / 2.0), f);
        let k3 = lagrangian(c, &add(&z, &k2, h / 2.0), f);
        let k4 = lagrangian(c, &add(&z, &k3, h), f);
        for i in 0..4 {
            z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    z
}

const CASES: [([f64; 4], f64); 8] = [
    ([0.0, 0.0, 0.0, 0.0], 10.0),
    ([0.1, -0.2, 0.3, 0.05], -3.0),
    ([0.0, 0.0, 0.0, 3.0], 0.0),
    ([0.5, 1.0, -4.0, 1.5], 7.5),
    ([-1.0, 2.0, 10.0, -2.0], -10.0),
    ([0.2, -1.5, -12.0, 4.0], 10.0),
    ([0.0, 0.0, 15.0, 3.1], 0.0),
    ([0.3, 0.3, 0.3, 0.3], 25.0), // clipped to 10
];

#[test]
fn the_equations_agree_with_the_lagrangian() {
    let env = CartPole::new();
    let c = *env.config();
    for (z, f) in CASES {
        let a = env.derivative(&z, f);
        let b = lagrangian(&c, &z, f);
        for i in 0..4 {
            assert!(
                (a[i] - b[i]).abs() <= 1e-12 * (1.0 + b[i].abs()),
                "{z:?}: {a:?} vs {b:?}"
            );
        }
    }
}

#[test]
fn one_control_period_agrees_with_a_fine_solution_to_1e_8() {
    let c = CartPoleConfig::default();
    let mut env = CartPole::new();
    let mut max_dev: f64 = 0.0;
    for (z, f) in CASES {
        env.reset_to(&z).unwrap();
        let step = env.step(&[f]).unwrap();
        let reference = fine_solution(&c, z, f.clamp(-10.0, 10.0), 20_000);
        for i in 0..4 {
            max_dev = max_dev.max((step.observation[i] - reference[i]).abs());
        }
    }
    eprintln!(
        "cart-pole: one 0.1 s step, {} RK4 substeps vs 20000-step reference: max |dev| {max_dev:e}",
        c.substeps
    );
    assert!(max_dev <= 1e-8, "deviation {max_dev:e}");
}

/// Frictionless and unforced: energy and horizontal momentum are conserved.
#[test]
fn conservation_without_friction() {
    let config = CartPoleConfig {
        friction: 0.0,
        max_episode_steps: None,
        ..Default::default()
    };
    let (big_m, m, l, g) = (config.cart_mass, config.pole_mass, config.pole_length, config.gravity);
    let energy = |z: &[f64]| {
        let [_, dx, dth, th] = [z[0], z[1], z[2], z[3]];
        0.5 * (big_m + m) * dx * dx + 0.5 * m * l * th.cos() * dx * dth + m * l * l * dth * dth / 6.0
            - 0.5 * m * g * l * th.cos()
    };
    let momentum = |z: &[f64]| (big_m + m) * z[1] + 0.5 * m * l * z[3].cos() * z[2];
    let mut env = CartPole::with_config(config).unwrap();
    env.reset_to(&[0.0, 0.5, 6.0, 0.3]).unwrap();
    let (e0, p0) = (energy(env.state()), momentum(env.state()));
    for _ in 0..100 {
        env.step(&[0.0]).unwrap();
    }
    let (e1, p1) = (energy(env.state()), momentum(env.state()));
    eprintln!(
        "cart-pole: 10 s frictionless, energy drift {:e}, momentum drift {:e}",
        e1 - e0,
        p1 - p0
    );
    assert!((e1 - e0).abs() < 1e-9 * e0.abs().max(1.0));
    assert!((p1 - p0).abs() < 1e-9);
}

#[test]
fn friction_dissipates() {
    let mut env = CartPole::new();
    env.reset_to(&[0.0, 1.0, 0.0, 0.0]).unwrap();
    for _ in 0..20 {
        env.step(&[0.0]).unwrap();
    }
    assert!(env.state()[1].abs() < 1.0);
}
