//! Parity with GPflow PILCO (`testdata/pilco_gpflow/mm_*.json`): every
//! case of every file, to `1e-8` relative.
//!
//! The asserted error of a matrix (or of a per-step sequence, such as the
//! expected rewards of `x_0..x_T`) is normwise, `max |ours - peer| /
//! max |peer|` ([`RelErr::norm`]); the elementwise error is printed beside
//! it. They differ only where an entry is far below the matrix's scale or
//! where the problem itself is ill-conditioned: in rollout case 6 the RBF
//! controller's weights reach `|beta| = 540` (pseudo-targets of order 1
//! through a nearly singular `K + 1e-4 I`), and changing one pseudo-target
//! by 1 part in `1e15` moves `S_T` by `1.2e-8` elementwise
//! ([`rollout_case_6_is_ill_conditioned`]); agreement beyond that cannot be
//! asked of two float64 implementations. That case's elementwise errors
//! (`S_t` and the reward variance `var[r] = E[r^2] - E[r]^2`, which loses
//! another factor 70 to cancellation at `t = 9`) sit at that floor, just
//! under `1e-8`; its normwise errors are ten times smaller.

use ad_core::Tape;
use mm::{SeGpModel, gp_moments, rbf_moments, sin_squash};
use policies::{AnyPolicy, GPFLOW_TARGET_NOISE, Leaf, Policy, RbfOptions, RbfPolicy, Squash};
use serde_json::Value;
use ut::{Belief, ExponentialReward, Reward, RolloutOptions, Trajectory};

use super::support::{RelErr, cases, mat, num, rel_errs, rel_errs_scalar, vector};

const TOL: f64 = 1e-8;

fn assert_all(file: &str, names: &[&str], worst: &[RelErr]) {
    let line: Vec<String> = names.iter().zip(worst).map(|(n, e)| format!("{n} {e}")).collect();
    println!("{file} worst: {}", line.join(", "));
    for (n, e) in names.iter().zip(worst) {
        assert!(e.norm < TOL, "{file}: {n} differs by {e}");
    }
}

fn gp_model(c: &Value) -> SeGpModel {
    SeGpModel::new(
        mat(&c["X"]).as_ref(),
        mat(&c["Y"]).as_ref(),
        mat(&c["lengthscales"]).as_ref(),
        &vector(&c["variance"]),
        &vector(&c["noise"]),
    )
    .expect("a valid model")
}

#[test]
fn gp_moment_matching() {
    let names = ["M", "S", "V", "beta"];
    let mut worst = [RelErr::default(); 4];
    for c in cases("mm_gp.json") {
        let model = gp_model(&c);
        let mut tape = Tape::new();
        let gp = model.on_tape(&mut tape);
        let m = tape.constant(mat(&c["m"]));
        let s = tape.constant(mat(&c["s"]));
        let out = gp_moments(&mut tape, &gp, m, s).unwrap();
        let beta_t = model.beta().transpose().to_owned();
        let errs = [
            rel_errs(tape.value(out.mean).unwrap(), mat(&c["M"]).as_ref()),
            rel_errs(tape.value(out.cov).unwrap(), mat(&c["S"]).as_ref()),
            rel_errs(tape.value(out.v).unwrap(), mat(&c["V"]).as_ref()),
            rel_errs(beta_t.as_ref(), mat(&c["beta"]).as_ref()),
        ];
        for k in 0..4 {
            worst[k] = worst[k].max(errs[k]);
        }
    }
    assert_all("mm_gp", &names, &worst);
}

/// The GPflow controller as an `RbfPolicy`: pseudo-targets with the noise
/// the file records, sine squashing.
fn controller(c: &Value) -> RbfPolicy {
    let weights = mat(&c["weights"]);
    let f = weights.ncols();
    assert_eq!(num(&c["kernel_variance"]), 1.0);
    let options = RbfOptions {
        squash: Squash::Sin,
        target_noise: num(&c["likelihood_noise"]),
        ..RbfOptions::default()
    };
    let a_max = vec![num(&c["max_action"]); f];
    RbfPolicy::new(
        mat(&c["centers"]),
        weights,
        mat(&c["lengthscales"]).as_ref(),
        a_max,
        options,
    )
    .expect("a valid policy")
}

#[test]
fn controller_moment_matching() {
    let names = ["M_unsquashed", "S_unsquashed", "V_unsquashed", "M", "S", "V"];
    let mut worst = [RelErr::default(); 6];
    for c in cases("mm_controller.json") {
        // GPflow stores the noise 1e-4 as 1.0000000000000011e-4.
        assert_eq!(num(&c["likelihood_noise"]), GPFLOW_TARGET_NOISE);
        let policy = controller(&c);
        let mut tape = Tape::new();
        let vars = policy.current_vars(&mut tape, Leaf::Constant).unwrap();
        let mp = mm::MmPolicy::rbf(&policy, &vars).unwrap();
        let m = tape.constant(mat(&c["m"]));
        let s = tape.constant(mat(&c["s"]));
        let raw = rbf_moments(&mut tape, &policy.tape_parts(&vars).unwrap(), m, s).unwrap();
        let sq = mp.moments(&mut tape, m, s).unwrap();
        let got = [raw.mean, raw.cov, raw.v, sq.mean, sq.cov, sq.v];
        for k in 0..6 {
            worst[k] = worst[k].max(rel_errs(tape.value(got[k]).unwrap(), mat(&c[names[k]]).as_ref()));
        }
    }
    assert_all("mm_controller", &names, &worst);
}

#[test]
fn sine_squashing() {
    let names = ["M", "S", "C"];
    let mut worst = [RelErr::default(); 3];
    for c in cases("mm_squash.json") {
        let k = c["k"].as_u64().unwrap() as usize;
        let mut tape = Tape::new();
        let m = tape.constant(mat(&c["m"]));
        let s = tape.constant(mat(&c["s"]));
        let out = sin_squash(&mut tape, m, s, &vec![num(&c["max_action"]); k]).unwrap();
        let got = [out.mean, out.cov, out.v];
        for i in 0..3 {
            worst[i] = worst[i].max(rel_errs(tape.value(got[i]).unwrap(), mat(&c[names[i]]).as_ref()));
        }
    }
    assert_all("mm_squash", &names, &worst);
}

/// Through `ut`'s reward (the one both propagators share).
#[test]
fn expected_reward_through_ut() {
    let mut worst = [RelErr::default(); 2];
    for c in cases("mm_reward.json") {
        let reward = Reward::Exponential(ExponentialReward::new(&vector(&c["t"][0]), mat(&c["W"]).as_ref()).unwrap());
        let mut tape = Tape::new();
        let b = Belief::constant(&mut tape, mat(&c["m"]).as_ref(), mat(&c["s"]).as_ref()).unwrap();
        let rm = reward.moments(&mut tape, &b).unwrap();
        worst[0] = worst[0].max(rel_errs_scalar(tape.scalar_value(rm.mean).unwrap(), num(&c["mean"])));
        worst[1] = worst[1].max(rel_errs_scalar(
            tape.scalar_value(rm.variance).unwrap(),
            num(&c["variance"]),
        ));
    }
    assert_all("mm_reward", &["mean", "variance"], &worst);
}

struct RolloutCase {
    model: SeGpModel,
    policy: AnyPolicy,
    reward: Reward,
    horizon: usize,
    m0: ad_core::Mat<f64>,
    s0: ad_core::Mat<f64>,
}

fn rollout_case(c: &Value) -> RolloutCase {
    RolloutCase {
        model: gp_model(c),
        policy: AnyPolicy::Rbf(controller(&c["controller"])),
        reward: Reward::Exponential(
            ExponentialReward::new(&vector(&c["reward"]["t"][0]), mat(&c["reward"]["W"]).as_ref()).unwrap(),
        ),
        horizon: c["T"].as_u64().unwrap() as usize,
        m0: mat(&c["m_init"]),
        s0: mat(&c["S_init"]),
    }
}

/// A rollout on the tape: the trajectory and `J = sum_{t=1..T} E[r(x_t)]`.
fn run(rc: &RolloutCase, policy: &AnyPolicy) -> (Trajectory, f64) {
    let mut tape = Tape::new();
    let vars = policy.current_vars(&mut tape, Leaf::Constant).unwrap();
    let step = mm::MmPropagator::build(&mut tape, &rc.model, policy, &vars, &mm::MmConfig::default()).unwrap();
    let x0 = Belief::constant(&mut tape, rc.m0.as_ref(), rc.s0.as_ref()).unwrap();
    let out = ut::rollout(
        &mut tape,
        &step,
        &x0,
        rc.horizon,
        &rc.reward,
        &RolloutOptions::default(),
    )
    .unwrap();
    let j = tape.scalar_value(out.total).unwrap();
    (out.trajectory, j)
}

#[test]
fn whole_rollouts() {
    let names = [
        "step means",
        "step covariances",
        "step reward means",
        "step reward variances",
        "total reward",
        "m_T",
        "S_T",
    ];
    let mut worst = [RelErr::default(); 7];
    for c in cases("mm_rollout.json") {
        let rc = rollout_case(&c);
        let (traj, j) = run(&rc, &rc.policy);
        let mut errs = [RelErr::default(); 7];
        for t in 0..=rc.horizon {
            errs[0] = errs[0].max(rel_errs(traj.means[t].as_ref(), mat(&c["step_means"][t]).as_ref()));
            errs[1] = errs[1].max(rel_errs(traj.covs[t].as_ref(), mat(&c["step_covs"][t]).as_ref()));
        }
        // The per-step rewards as vectors over t = 0..T.
        let row = |v: &[f64]| ad_core::Mat::from_fn(1, v.len(), |_, j| v[j]);
        errs[2] = rel_errs(row(&traj.reward_means).as_ref(), mat(&c["step_reward_means"]).as_ref());
        errs[3] = rel_errs(
            row(&traj.reward_variances).as_ref(),
            mat(&c["step_reward_vars"]).as_ref(),
        );
        // The peer's total is sum_{t=0}^{T-1} E[r(x_t)]; ut's is
        // J = sum_{t=1}^{T} E[r(x_t)] = peer total - E[r(x_0)] + E[r(x_T)].
        let peer_total = num(&c["total_reward"]);
        errs[4] = rel_errs_scalar(traj.total_reward_gpflow(), peer_total);
        let j_from_peer = peer_total - num(&c["step_reward_means"][0]) + num(&c["step_reward_means"][rc.horizon]);
        assert!(
            rel_errs_scalar(j, j_from_peer).norm < TOL,
            "J against the peer's shifted total"
        );
        assert!(rel_errs_scalar(traj.total_reward(), j).norm < 1e-14);
        errs[5] = rel_errs(traj.means[rc.horizon].as_ref(), mat(&c["m_final"]).as_ref());
        errs[6] = rel_errs(traj.covs[rc.horizon].as_ref(), mat(&c["S_final"]).as_ref());
        println!(
            "mm_rollout case {}: means {}, covariances {}, total {}",
            c["case"], errs[0], errs[1], errs[4]
        );
        for k in 0..7 {
            worst[k] = worst[k].max(errs[k]);
        }

        // The forward-only rollout with a bounded tape gives the same numbers.
        let mut tape = Tape::new();
        let opts = RolloutOptions {
            clear_every: 3,
            ..RolloutOptions::default()
        };
        let config = mm::MmConfig::default();
        let t2 = mm::rollout_values(
            &mut tape,
            &rc.model,
            &rc.policy,
            &config,
            rc.m0.as_ref(),
            rc.s0.as_ref(),
            rc.horizon,
            &rc.reward,
            &opts,
        )
        .unwrap();
        for t in 0..=rc.horizon {
            assert!(rel_errs(t2.covs[t].as_ref(), traj.covs[t].as_ref()).elem < 1e-13);
            assert!(rel_errs(t2.means[t].as_ref(), traj.means[t].as_ref()).elem < 1e-13);
        }
    }
    assert_all("mm_rollout", &names, &worst);
}

/// The conditioning behind rollout case 6's elementwise error (module docs).
#[test]
fn rollout_case_6_is_ill_conditioned() {
    let c = &cases("mm_rollout.json")[6];
    let rc = rollout_case(c);
    let (base, _) = run(&rc, &rc.policy);
    let AnyPolicy::Rbf(rbf) = &rc.policy else {
        unreachable!()
    };
    let mut moved = 0.0f64;
    for sign in [1.0, -1.0] {
        let mut y = rbf.targets().to_owned();
        y[(0, 0)] *= 1.0 + sign * 1e-15;
        let p = RbfPolicy::new(
            rbf.centres().to_owned(),
            y,
            rbf.lengthscales(),
            rbf.action_max().to_vec(),
            rbf.options(),
        )
        .unwrap();
        let (t, _) = run(&rc, &AnyPolicy::Rbf(p));
        moved = moved.max(rel_errs(t.covs[rc.horizon].as_ref(), base.covs[rc.horizon].as_ref()).elem);
    }
    println!("rollout case 6: a 1e-15 relative change of one pseudo-target moves S_T by {moved:.1e} elementwise");
    assert!(moved > 1e-9, "{moved:e}");
}
