//! Rollouts: the gradient of a `T = 25` return against finite differences,
//! the bounded tape of the gradient-free path, the conventions for the
//! total, and errors that name their step.

use ad_core::testing::{CheckOptions, check_vjp};
use ad_core::{Mat, Tape, Var};
use ut::{
    Belief, ExponentialReward, Prediction, Propagate, Reward, RolloutOptions, StepConfig, UtError, UtPropagator,
    rollout, rollout_values,
};

use super::support::{RbfPolicy, SeGp, ad, rbf_on_tape, rbf_policy};

/// A mountain-car-sized problem: D = 2, F = 1, a GP on 60 points whose
/// targets are small state differences, a 10-basis policy.
struct Problem {
    gp: SeGp,
    policy: RbfPolicy,
    m0: Mat<f64>,
    s0: Mat<f64>,
    reward: Reward,
}

fn problem() -> Problem {
    Problem {
        gp: SeGp::random(42, 60, 3, 2, 0.1),
        policy: RbfPolicy::random(43, 10, 2, 1, 1.0, 1.0, 1.0),
        m0: faer::mat![[-0.5, 0.0]],
        s0: faer::mat![[0.01, 0.0], [0.0, 0.01]],
        reward: Reward::Exponential(ExponentialReward::with_widths(&[0.5, 0.0], &[0.5, 1.0]).unwrap()),
    }
}

/// `J(theta)` for the policy blocks `v` on a tape.
fn total(p: &Problem, t: &mut Tape, v: &[Var], horizon: usize) -> ut::Result<Var> {
    let gpv = p.gp.vars(t);
    let a_max = t.constant(faer::mat![[1.0]]);
    let pol = rbf_policy([v[0], v[1], v[2]], a_max);
    let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
    let step = UtPropagator::new(StepConfig::default(), pol, model);
    let b0 = Belief::constant(t, p.m0.as_ref(), p.s0.as_ref())?;
    Ok(rollout(t, &step, &b0, horizon, &p.reward, &RolloutOptions::default())?.total)
}

#[test]
fn rollout_gradient_matches_finite_differences() {
    let p = problem();
    let inputs = p.policy.blocks();
    let mut worst = 0.0f64;
    for seed in 0..4 {
        let c = check_vjp(
            |t, v| ad(total(&p, t, v, 25)),
            &inputs,
            CheckOptions {
                seed,
                ..CheckOptions::default()
            },
        )
        .unwrap();
        assert!(c.rel_error < 1e-5, "seed {seed}: {c:?}");
        worst = worst.max(c.rel_error);
    }
    // And coordinate by coordinate for a few parameters (central
    // differences, h = 1e-5).
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|m| tape.param(m.clone())).collect();
    let j = total(&p, &mut tape, &vars, 25).unwrap();
    let j0 = tape.scalar_value(j).unwrap();
    tape.backward(j).unwrap();
    let grads: Vec<Mat<f64>> = vars.iter().map(|v| tape.grad(*v).unwrap().to_owned()).collect();
    let eval = |block: usize, i: usize, k: usize, h: f64| {
        let mut ins = inputs.clone();
        ins[block][(i, k)] += h;
        let mut t = Tape::new();
        let vs: Vec<Var> = ins.iter().map(|m| t.constant(m.clone())).collect();
        let j = total(&p, &mut t, &vs, 25).unwrap();
        t.scalar_value(j).unwrap()
    };
    for (block, i, k) in [
        (0usize, 0usize, 0usize),
        (0, 3, 1),
        (1, 2, 0),
        (1, 7, 0),
        (2, 0, 0),
        (2, 0, 1),
    ] {
        let h = 1e-5;
        let fd = (eval(block, i, k, h) - eval(block, i, k, -h)) / (2.0 * h);
        let ad = grads[block][(i, k)];
        let rel = (ad - fd).abs() / ad.abs().max(fd.abs()).max(1e-8);
        assert!(rel < 1e-5, "block {block} ({i}, {k}): ad {ad} fd {fd}");
        worst = worst.max(rel);
    }
    println!("T = 25 rollout, J = {j0:.6}: worst relative gradient error {worst:.1e}");
}

#[test]
fn values_path_matches_tape_path_with_a_bounded_tape() {
    let p = problem();
    let horizon = 64; // a multiple of `clear_every`, so both runs end on a full chunk
    let mut tape = Tape::new();
    let gpv = p.gp.vars(&mut tape);
    let (_, pol) = rbf_on_tape(&mut tape, &p.policy, true);
    let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
    let step = UtPropagator::new(StepConfig::default(), pol, model);
    let b0 = Belief::constant(&mut tape, p.m0.as_ref(), p.s0.as_ref()).unwrap();
    let with_grad = rollout(&mut tape, &step, &b0, horizon, &p.reward, &RolloutOptions::default()).unwrap();
    let full_len = tape.len();

    let mut max_len = 0;
    let mut values_tape = Tape::new();
    for clear_every in [1usize, 8] {
        let opts = RolloutOptions {
            clear_every,
            ..RolloutOptions::default()
        };
        let build = |t: &mut Tape| {
            let gpv = p.gp.vars(t);
            let (_, pol) = rbf_on_tape(t, &p.policy, false);
            let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
            Ok(UtPropagator::new(StepConfig::default(), pol, model))
        };
        let traj = rollout_values(
            &mut values_tape,
            build,
            p.m0.as_ref(),
            p.s0.as_ref(),
            horizon,
            &p.reward,
            &opts,
        )
        .unwrap();
        max_len = max_len.max(values_tape.len());
        assert_eq!(traj, with_grad.trajectory, "clear_every = {clear_every}");
    }
    // The gradient path holds every step; the values path at most 8.
    let per_step = full_len / horizon;
    assert!(
        max_len < 10 * per_step,
        "values tape {max_len} nodes, a step is ~{per_step}"
    );
    // Flat in T: a 10x longer horizon leaves the tape and its pool as they were.
    let pooled = values_tape.pooled_buffers();
    let build = |t: &mut Tape| {
        let gpv = p.gp.vars(t);
        let (_, pol) = rbf_on_tape(t, &p.policy, false);
        let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
        Ok(UtPropagator::new(StepConfig::default(), pol, model))
    };
    let opts = RolloutOptions::default();
    rollout_values(
        &mut values_tape,
        build,
        p.m0.as_ref(),
        p.s0.as_ref(),
        10 * horizon,
        &p.reward,
        &opts,
    )
    .unwrap();
    assert!(values_tape.len() <= max_len);
    assert!(
        values_tape.pooled_buffers() <= pooled + 4,
        "pool grew: {} -> {}",
        pooled,
        values_tape.pooled_buffers()
    );
}

#[test]
fn totals_follow_the_documented_conventions() {
    let p = problem();
    let mut tape = Tape::new();
    let vars: Vec<Var> = p.policy.blocks().into_iter().map(|m| tape.param(m)).collect();
    let gpv = p.gp.vars(&mut tape);
    let a_max = tape.constant(faer::mat![[1.0]]);
    let pol = rbf_policy([vars[0], vars[1], vars[2]], a_max);
    let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
    let step = UtPropagator::new(StepConfig::default(), pol, model);
    let b0 = Belief::constant(&mut tape, p.m0.as_ref(), p.s0.as_ref()).unwrap();
    let out = rollout(&mut tape, &step, &b0, 10, &p.reward, &RolloutOptions::default()).unwrap();
    let tr = &out.trajectory;
    let r = &tr.reward_means;
    assert_eq!(r.len(), 11);
    assert_eq!(tr.horizon(), 10);
    let j = tape.scalar_value(out.total).unwrap();
    assert!((j - r[1..].iter().sum::<f64>()).abs() < 1e-14);
    assert!((tr.total_reward() - j).abs() < 1e-14);
    assert!((tr.total_reward_gpflow() - (j + r[0] - r[10])).abs() < 1e-13);
    assert!((tr.total_reward_thesis() - (j + r[0])).abs() < 1e-13);
    // Every covariance exactly symmetric, condition numbers finite, reward
    // variances non-negative.
    for (t, s) in tr.covs.iter().enumerate() {
        for i in 0..2 {
            for k in 0..2 {
                assert_eq!(s[(i, k)], s[(k, i)], "S_{t} not symmetric");
            }
        }
        assert!(tr.condition_numbers[t].is_finite() && tr.condition_numbers[t] >= 1.0);
        assert!(tr.reward_variances[t] >= 0.0);
    }
}

/// A propagator that makes the covariance indefinite at its third call.
struct Breaks {
    calls: std::cell::Cell<usize>,
}

impl Propagate for Breaks {
    type Error = UtError;

    fn step(&self, tape: &mut Tape, b: &Belief, _t: usize) -> ut::Result<ut::Step> {
        self.calls.set(self.calls.get() + 1);
        let c = if self.calls.get() == 3 { -5.0 } else { 1.0 };
        let cov = tape.scale(b.cov, c)?;
        Ok(ut::Step::state(Belief { mean: b.mean, cov }))
    }
}

/// A propagator whose successor covariance is `S + diag(e, 0)`: slightly
/// indefinite after one step when `e < 0`, checked in the coordinates
/// `scaling` when given.
struct Nudges {
    e: f64,
    scaling: Option<Vec<f64>>,
}

impl Propagate for Nudges {
    type Error = UtError;

    fn step(&self, tape: &mut Tape, b: &Belief, _t: usize) -> ut::Result<ut::Step> {
        let d = tape.constant(faer::mat![[self.e, 0.0], [0.0, 0.0]]);
        let cov = tape.add(b.cov, d)?;
        Ok(ut::Step::state(Belief { mean: b.mean, cov }))
    }

    fn check_scaling(&self) -> Option<&[f64]> {
        self.scaling.as_deref()
    }
}

#[test]
fn a_near_psd_belief_is_repaired_by_the_minimal_shift_and_counted() {
    let p = problem();
    let mut tape = Tape::new();
    // S_0 = diag(1e-2, 1e-2); one step makes the first variance -1e-6:
    // relative -1e-4, within a repair tolerance of 1e-2.
    let s0 = faer::mat![[1e-2, 0.0], [0.0, 1e-2]];
    let b0 = Belief::constant(&mut tape, p.m0.as_ref(), s0.as_ref()).unwrap();
    let prop = Nudges {
        e: -1e-2 - 1e-6,
        scaling: None,
    };
    let strict = RolloutOptions::default();
    let err = rollout(&mut tape, &prop, &b0, 1, &p.reward, &strict).unwrap_err();
    assert!(matches!(err, UtError::NotPsd { step: 1, .. }), "{err}");

    let lenient = RolloutOptions {
        repair_tolerance: Some(1e-2),
        ..RolloutOptions::default()
    };
    let out = rollout(&mut tape, &prop, &b0, 1, &p.reward, &lenient).unwrap();
    assert_eq!(out.repairs, 1);
    let s1 = &out.trajectory.covs[1];
    // The shift is -min + tol * max = 1e-6 + 1e-9 * 1e-2 on the diagonal.
    let shift = 1e-6 + 1e-9 * 1e-2;
    assert!((s1[(0, 0)] - (-1e-6 + shift)).abs() < 1e-18, "{s1:?}");
    assert!((s1[(1, 1)] - (1e-2 + shift)).abs() < 1e-15, "{s1:?}");
    assert!(ut::spectrum::check_belief(1, out.trajectory.means[1].as_ref(), s1.as_ref(), 1e-9).is_ok());

    // Beyond the repair tolerance it is still an error.
    let far = Nudges {
        e: -1e-2 - 1e-3,
        scaling: None,
    };
    let err = rollout(&mut tape, &far, &b0, 1, &p.reward, &lenient).unwrap_err();
    assert!(matches!(err, UtError::NotPsd { step: 1, .. }), "{err}");

    // In scaled coordinates the shift is divided by c_i^2 on the way back.
    let scaled = Nudges {
        e: -1e-2 - 1e-6,
        scaling: Some(vec![2.0, 1.0]),
    };
    let out = rollout(&mut tape, &scaled, &b0, 1, &p.reward, &lenient).unwrap();
    assert_eq!(out.repairs, 1);
    let s1 = &out.trajectory.covs[1];
    let c = [2.0, 1.0];
    let scaled_s: Vec<f64> = (0..2).map(|i| s1[(i, i)] * c[i] * c[i]).collect();
    assert!(scaled_s[0] > 0.0 && scaled_s[0] < 1e-9, "{scaled_s:?}");
}

#[test]
fn the_action_charge_enters_the_total() {
    let p = problem();
    let mut tape = Tape::new();
    let gpv = p.gp.vars(&mut tape);
    let (_, pol) = rbf_on_tape(&mut tape, &p.policy, false);
    let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
    let step = UtPropagator::new(StepConfig::default(), pol, model);
    let b0 = Belief::constant(&mut tape, p.m0.as_ref(), p.s0.as_ref()).unwrap();
    let free = rollout(&mut tape, &step, &b0, 4, &p.reward, &RolloutOptions::default()).unwrap();
    let charged_opts = RolloutOptions {
        action_cost: 0.5,
        ..RolloutOptions::default()
    };
    let charged = rollout(&mut tape, &step, &b0, 4, &p.reward, &charged_opts).unwrap();
    // The charge: 0.5 sum_{t=0..3} (|m_u|^2 + tr S_u), from each step's own action moments.
    let mut energy = 0.0;
    for b in &free.beliefs[..4] {
        let s = ut::Propagate::step(&step, &mut tape, b, 1).unwrap();
        let a = s.action.expect("the two-stage step reports its action");
        let e = ut::expected_squared_norm(&mut tape, &a).unwrap();
        energy += tape.scalar_value(e).unwrap();
    }
    let (jf, jc) = (
        tape.scalar_value(free.total).unwrap(),
        tape.scalar_value(charged.total).unwrap(),
    );
    assert!(
        (jf - 0.5 * energy - jc).abs() < 1e-12 * (1.0 + jf.abs()),
        "{jf} {jc} {energy}"
    );
    assert!(energy > 0.0);
}

#[test]
fn an_indefinite_covariance_is_an_error_naming_its_step() {
    let p = problem();
    let mut tape = Tape::new();
    let b0 = Belief::constant(&mut tape, p.m0.as_ref(), p.s0.as_ref()).unwrap();
    let prop = Breaks {
        calls: std::cell::Cell::new(0),
    };
    let err = rollout(&mut tape, &prop, &b0, 5, &p.reward, &RolloutOptions::default()).unwrap_err();
    assert!(matches!(err, UtError::NotPsd { step: 3, .. }), "{err}");
    assert_eq!(err.step(), Some(3));
    assert!(err.to_string().contains("step 3"), "{err}");

    // In a UT step the next Cholesky fails: wrapped with the step.
    let gpv = p.gp.vars(&mut tape);
    let (_, pol) = rbf_on_tape(&mut tape, &p.policy, false);
    let model = move |t: &mut Tape, x: Var, w: bool| gpv.predict(t, x, w);
    let step = UtPropagator::new(StepConfig::default(), pol, model);
    let bad = Belief::constant(&mut tape, p.m0.as_ref(), faer::mat![[0.01, 0.0], [0.0, -1.0]].as_ref()).unwrap();
    let err = rollout(&mut tape, &step, &bad, 5, &p.reward, &RolloutOptions::default()).unwrap_err();
    assert!(matches!(err, UtError::NotPsd { step: 0, .. }), "{err}");
    let err = step.propagate(&mut tape, &bad).unwrap_err();
    assert!(
        matches!(err, UtError::Ad(ad_core::AdError::NotPositiveDefinite { .. })),
        "{err}"
    );
    let err = err.at_step(4);
    assert!(err.to_string().starts_with("step 4:"), "{err}");

    // NaN from a model is caught at the step it appears.
    let nan_model = |t: &mut Tape, x: Var, _w: bool| {
        let z = t.scale(x, 0.0)?;
        let first = t.cols(z, 0, 2)?;
        let mean = t.shift(first, f64::NAN)?;
        Ok(Prediction {
            mean,
            variance: Some(first),
        })
    };
    let (_, pol) = rbf_on_tape(&mut tape, &p.policy, false);
    let step = UtPropagator::new(StepConfig::default(), pol, nan_model);
    let b0 = Belief::constant(&mut tape, p.m0.as_ref(), p.s0.as_ref()).unwrap();
    let err = rollout(&mut tape, &step, &b0, 5, &p.reward, &RolloutOptions::default()).unwrap_err();
    assert_eq!(err.step(), Some(1), "{err}");
}
