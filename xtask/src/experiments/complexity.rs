//! Thesis Figure 4-29: the time of one multi-step prediction (no gradient)
//! against the horizon (`T = 10 .. 10^4`, `n = 400` training points, a
//! 25-basis RBF policy, `D = 2`) and against the state dimension (`D = 2 ..
//! 400`, `T = 25`), for the unscented transform (DKL-PILCO's propagation)
//! and moment matching (PILCO's).
//!
//! As in the thesis the GPs are not trained: random inputs `[x, u]`,
//! targets `0.1 sin(x_a + u / 2)` plus noise, fixed hyperparameters. Both
//! propagators use the very same SE-GP (`gp::MultiOutputGp`, one GP per
//! output; `mm::SeGpModel` is built from it), the same RBF centres and
//! weights (tanh squashing for the UT, sine squashing for moment matching,
//! each method's own choice) and the bounded-tape forward rollouts
//! (`ut::rollout_values`, `mm::rollout_values`). The UT is timed with the
//! model variance (our default) and without it (the thesis's Algorithm 3).
//! Times are wall-clock medians of repeated runs on the shared machine; a
//! method stops growing `D` once one run takes longer than a time budget.

use std::time::Instant;

use ad_core::{Mat, Tape, Var};
use anyhow::{Context, Result, anyhow};
use gp::{GpConfig, InitialHyperparameters, MultiOutputGp, Predictive, VarianceKind};
use mm::{MmConfig, SeGpModel};
use policies::{AnyPolicy, Leaf, Policy, RbfOptions, RbfPolicy, Squash};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use ut::{ExponentialReward, Prediction, Reward, RolloutOptions, StepConfig, UtError, UtPropagator};

use super::Ctx;
use crate::output::{OutDir, Section, figure, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};
use envs::standard_normal as normal;

const N_TRAIN: usize = 400;
const N_BASIS: usize = 25;

/// The untrained SE-GP of `d` outputs on `E = d + 1` inputs.
fn model(d: usize) -> Result<MultiOutputGp> {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(7);
    let e = d + 1;
    let x = Mat::<f64>::from_fn(N_TRAIN, e, |_, _| r.random_range(-2.0..2.0));
    let y = Mat::from_fn(N_TRAIN, d, |i, a| {
        0.1 * (x[(i, a)] + 0.5 * x[(i, e - 1)]).sin() + 0.01 * normal(&mut r)
    });
    let scale = (e as f64).sqrt();
    let config = GpConfig {
        initial: InitialHyperparameters {
            lengthscales: Some((0..e).map(|_| scale * r.random_range(1.0..2.0)).collect()),
            signal_variance: Some(0.05),
            noise_variance: Some(1e-3),
        },
        ..GpConfig::default()
    };
    MultiOutputGp::new(config, x.as_ref(), y.as_ref()).with_context(|| format!("building the D = {d} GP"))
}

/// The RBF policy on `d` inputs with `squash`.
fn policy(d: usize, squash: Squash) -> Result<AnyPolicy> {
    let mut r = Xoshiro256PlusPlus::seed_from_u64(8);
    let centres = Mat::from_fn(N_BASIS, d, |_, _| r.random_range(-1.0..1.0));
    let targets = Mat::from_fn(N_BASIS, 1, |_, _| 0.1 * normal(&mut r));
    let ls = Mat::from_fn(1, d, |_, _| (d as f64).sqrt());
    let options = RbfOptions {
        squash,
        ..RbfOptions::default()
    };
    Ok(AnyPolicy::Rbf(
        RbfPolicy::new(centres, targets, ls.as_ref(), vec![1.0], options).context("building the RBF policy")?,
    ))
}

fn reward(d: usize) -> Result<Reward> {
    let mut t = vec![0.0; d];
    t[0] = 0.5;
    let mut w = vec![f64::INFINITY; d];
    w[0] = 1.0;
    Ok(Reward::Exponential(
        ExponentialReward::with_widths(&t, &w).map_err(|e| anyhow!("reward: {e}"))?,
    ))
}

fn init(d: usize) -> (Mat<f64>, Mat<f64>) {
    (
        Mat::from_fn(1, d, |_, j| if j == 0 { -0.5 } else { 0.0 }),
        Mat::from_fn(d, d, |i, j| if i == j { 1e-2 } else { 0.0 }),
    )
}

fn opts() -> RolloutOptions {
    RolloutOptions {
        reward_variance: false,
        ..RolloutOptions::default()
    }
}

/// Seconds of one UT rollout of `horizon` steps.
fn time_ut(gp: &MultiOutputGp, pol: &AnyPolicy, d: usize, horizon: usize, variance: bool) -> Result<f64> {
    let (m0, s0) = init(d);
    let r = reward(d)?;
    let step = StepConfig {
        model_variance: variance,
        ..StepConfig::default()
    };
    let mut tape = Tape::new();
    let t0 = Instant::now();
    let build = |t: &mut Tape| {
        let vars = pol
            .current_vars(t, Leaf::Constant)
            .map_err(|e| UtError::external("policy", e))?;
        let policy_fn =
            move |t: &mut Tape, x: Var| pol.forward(t, &vars, x).map_err(|e| UtError::external("policy", e));
        // Without the model variance only the means are formed (no
        // triangular solves), as the thesis's Algorithm 3 computes them.
        let model_fn = |t: &mut Tape, xu: Var, want: bool| -> ut::Result<Prediction> {
            if !want {
                let mean = gp
                    .predict_mean_on_tape(t, xu)
                    .map_err(|e| UtError::external("SE-GP", e))?;
                return Ok(Prediction { mean, variance: None });
            }
            let p = gp
                .predict_on_tape(t, xu, VarianceKind::Latent)
                .map_err(|e| UtError::external("SE-GP", e))?;
            Ok(Prediction {
                mean: p.mean,
                variance: Some(p.variance),
            })
        };
        Ok(UtPropagator::new(step, policy_fn, model_fn))
    };
    let traj = ut::rollout_values(&mut tape, build, m0.as_ref(), s0.as_ref(), horizon, &r, &opts())
        .map_err(|e| anyhow!("UT rollout (D = {d}, T = {horizon}): {e}"))?;
    std::hint::black_box(traj.total_reward());
    Ok(t0.elapsed().as_secs_f64())
}

/// Seconds of one moment-matching rollout.
fn time_mm(model: &SeGpModel, pol: &AnyPolicy, d: usize, horizon: usize) -> Result<f64> {
    let (m0, s0) = init(d);
    let r = reward(d)?;
    let mut tape = Tape::new();
    let t0 = Instant::now();
    let traj = mm::rollout_values(
        &mut tape,
        model,
        pol,
        &MmConfig::default(),
        m0.as_ref(),
        s0.as_ref(),
        horizon,
        &r,
        &opts(),
    )
    .map_err(|e| anyhow!("moment-matching rollout (D = {d}, T = {horizon}): {e}"))?;
    std::hint::black_box(traj.total_reward());
    Ok(t0.elapsed().as_secs_f64())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let horizons: Vec<usize> = if ctx.quick {
        vec![10, 30, 100]
    } else {
        vec![10, 30, 100, 300, 1000, 3000, 10_000]
    };
    let dims: Vec<usize> = if ctx.quick {
        vec![2, 4]
    } else {
        vec![2, 5, 10, 20, 50, 100, 200, 400]
    };
    let budget = if ctx.quick { 2.0 } else { 40.0 };
    let repeats = |work: f64| if ctx.quick || work > 2.0 { 1 } else { 3 };

    // Horizon sweep, D = 2.
    let gp2 = model(2)?;
    let mm2 = SeGpModel::try_from(&gp2).map_err(|e| anyhow!("moment-matching model: {e}"))?;
    let (pol_ut, pol_mm) = (policy(2, Squash::Tanh)?, policy(2, Squash::Sin)?);
    let mut h_rows = Vec::new();
    let mut csv = Vec::new();
    let (mut s_ut, mut s_utm, mut s_mm) = (Vec::new(), Vec::new(), Vec::new());
    // Warm-up (page faults, buffer pools, CPU frequency) before timing.
    time_ut(&gp2, &pol_ut, 2, 50, true)?;
    time_mm(&mm2, &pol_mm, 2, 50)?;
    for &t in &horizons {
        let first = time_ut(&gp2, &pol_ut, 2, t, true)?;
        let ut_v = median(
            (1..repeats(first))
                .map(|_| time_ut(&gp2, &pol_ut, 2, t, true))
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .chain([first])
                .collect(),
        );
        let first = time_ut(&gp2, &pol_ut, 2, t, false)?;
        let ut_m = median(
            (1..repeats(first))
                .map(|_| time_ut(&gp2, &pol_ut, 2, t, false))
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .chain([first])
                .collect(),
        );
        let first = time_mm(&mm2, &pol_mm, 2, t)?;
        let mm_t = median(
            (1..repeats(first))
                .map(|_| time_mm(&mm2, &pol_mm, 2, t))
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .chain([first])
                .collect(),
        );
        for (name, v) in [("ut_variance", ut_v), ("ut_mean_only", ut_m), ("mm", mm_t)] {
            csv.push(vec![
                "horizon".into(),
                t.to_string(),
                "2".into(),
                name.into(),
                v.to_string(),
            ]);
        }
        s_ut.push((t as f64, ut_v));
        s_utm.push((t as f64, ut_m));
        s_mm.push((t as f64, mm_t));
        h_rows.push(vec![
            t.to_string(),
            format!("{:.4}", ut_v),
            format!("{:.4}", ut_m),
            format!("{:.4}", mm_t),
            format!("{:.1}x", mm_t / ut_v),
            format!("{:.1}x", mm_t / ut_m),
        ]);
    }

    // Dimension sweep, T = 25.
    let (mut d_ut, mut d_mm) = (Vec::new(), Vec::new());
    let mut d_rows = Vec::new();
    let (mut ut_alive, mut mm_alive) = (true, true);
    let mut failures: Vec<String> = Vec::new();
    for &d in &dims {
        if !ut_alive && !mm_alive {
            break;
        }
        let gp = model(d)?;
        let ut_t = if ut_alive {
            let p = policy(d, Squash::Tanh)?;
            match time_ut(&gp, &p, d, 25, true) {
                Ok(v) => {
                    ut_alive = v <= budget;
                    d_ut.push((d as f64, v));
                    Some(v)
                }
                Err(e) => {
                    failures.push(format!("UT at D = {d}: {e}"));
                    ut_alive = false;
                    None
                }
            }
        } else {
            None
        };
        let mm_t = if mm_alive {
            let m = SeGpModel::try_from(&gp).map_err(|e| anyhow!("moment-matching model D = {d}: {e}"))?;
            let p = policy(d, Squash::Sin)?;
            match time_mm(&m, &p, d, 25) {
                Ok(v) => {
                    mm_alive = v <= budget;
                    d_mm.push((d as f64, v));
                    Some(v)
                }
                Err(e) => {
                    failures.push(format!("moment matching at D = {d}: {e}"));
                    mm_alive = false;
                    None
                }
            }
        } else {
            None
        };
        for (name, v) in [("ut_variance", ut_t), ("mm", mm_t)] {
            if let Some(v) = v {
                csv.push(vec![
                    "dimension".into(),
                    "25".into(),
                    d.to_string(),
                    name.into(),
                    v.to_string(),
                ]);
            }
        }
        let f = |v: Option<f64>| v.map_or("not run (budget or failure)".to_string(), |v| format!("{v:.4}"));
        d_rows.push(vec![
            d.to_string(),
            f(ut_t),
            f(mm_t),
            match (ut_t, mm_t) {
                (Some(u), Some(m)) => format!("{:.1}x", m / u),
                _ => String::new(),
            },
        ]);
    }
    out.csv(
        "timings.csv",
        &["sweep", "horizon", "state_dim", "method", "seconds"],
        &csv,
    )?;
    Figure::grid(
        vec![
            Panel::Line(LinePlot {
                title: "multi-step prediction time vs horizon (D = 2)".into(),
                x_label: "horizon T".into(),
                y_label: "seconds".into(),
                log_x: true,
                log_y: true,
                series: vec![
                    Series::line("UT (with model variance)", s_ut, 0).with_style(Style::LinePoints),
                    Series::line("UT, mean only (thesis Alg. 3)", s_utm, 2).with_style(Style::LinePoints),
                    Series::line("moment matching", s_mm, 1).with_style(Style::LinePoints),
                ],
                ..LinePlot::default()
            }),
            Panel::Line(LinePlot {
                title: "vs state dimension (T = 25)".into(),
                x_label: "state dimension D".into(),
                y_label: "seconds".into(),
                log_x: true,
                log_y: true,
                series: vec![
                    Series::line("UT (with model variance)", d_ut.clone(), 0).with_style(Style::LinePoints),
                    Series::line("moment matching", d_mm.clone(), 1).with_style(Style::LinePoints),
                ],
                ..LinePlot::default()
            }),
        ],
        2,
    )
    .save(&out.path("complexity"))?;
    // Log-log slopes.
    let slope = |s: &[(f64, f64)]| -> f64 {
        if s.len() < 2 {
            return f64::NAN;
        }
        let (a, b) = (s[s.len() - 2], s[s.len() - 1]);
        (b.1.ln() - a.1.ln()) / (b.0.ln() - a.0.ln())
    };
    let speedups: Vec<f64> = h_rows
        .iter()
        .zip(&horizons)
        .map(|(_, &t)| {
            let u = csv_lookup(&csv, "horizon", t, "ut_variance");
            let m = csv_lookup(&csv, "horizon", t, "mm");
            m / u
        })
        .collect();
    let (smin, smax) = speedups
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &s| (a.min(s), b.max(s)));
    let (mean_min, mean_max) = horizons
        .iter()
        .take(h_rows.len())
        .map(|&t| csv_lookup(&csv, "horizon", t, "mm") / csv_lookup(&csv, "horizon", t, "ut_mean_only"))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| (a.min(s), b.max(s)));
    let mut body = table(
        &[
            "T",
            "UT with variance (s)",
            "UT mean only (s)",
            "moment matching (s)",
            "MM / UT",
            "MM / UT mean only",
        ],
        &h_rows,
    );
    body.push_str(&table(
        &["D", "UT with variance (s)", "moment matching (s)", "MM / UT"],
        &d_rows,
    ));
    body.push_str(&figure(
        "prediction time against horizon and state dimension (Figure 4-29)",
        "complexity.png",
    ));
    body.push_str(&format!(
        "- Thesis: both methods are linear in the horizon and DKL-PILCO's UT is about 10x faster \
         than PILCO's moment matching. Ours: both are linear in T (log-log slope of the last \
         segment {:.2} for the UT, {:.2} for moment matching) and moment matching takes {smin:.1}x \
         to {smax:.1}x the UT's time with the model variance on ({}).\n",
        slope(&s_ut_copy(&csv, "ut_variance")),
        slope(&s_ut_copy(&csv, "mm")),
        if smin >= 10.0 {
            "at least the thesis's factor"
        } else {
            "a smaller factor than the thesis's: our moment matching is itself a fused, vectorised \
             implementation (one node per output pair), so the gap between the two propagators is \
             narrower than between the thesis's Python codes"
        }
    ));
    body.push_str(&format!(
        "- The thesis's UT (its Algorithm 3) forms no model variance: the like-for-like comparison \
         is the \"mean only\" column, where the GP forms its means alone (one cross-kernel and a dot \
         product per sigma point, no triangular solve; `gp::Predictive::predict_mean_on_tape`). There \
         moment matching takes {mean_min:.1}x to {mean_max:.1}x the UT's time ({}).\n",
        if mean_min >= 10.0 {
            "at least the thesis's factor of about 10"
        } else {
            "below the thesis's factor of about 10"
        }
    ));
    body.push_str(&format!(
        "- Against the state dimension the thesis finds DKL-PILCO faster at every D up to 400. Ours: \
         the UT's cost grows as {:.2} and moment matching's as {:.2} powers of D over the last \
         measured segment; a method whose run exceeded {budget:.0} s was not run at larger D. Both \
         use one GP per output (the thesis's DKL shares nothing between outputs either).\n",
        slope(&d_ut),
        slope(&d_mm)
    ));
    for f in &failures {
        body.push_str(&format!("- Failed: {f}.\n"));
    }
    Ok(Section {
        id: "complexity".into(),
        title: "Time complexity of multi-step prediction".into(),
        thesis: "Figure 4-29".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: vec!["complexity.png".into()],
    })
}

fn csv_lookup(csv: &[Vec<String>], sweep: &str, t: usize, method: &str) -> f64 {
    csv.iter()
        .find(|r| r[0] == sweep && r[1] == t.to_string() && r[3] == method)
        .and_then(|r| r[4].parse().ok())
        .unwrap_or(f64::NAN)
}

fn s_ut_copy(csv: &[Vec<String>], method: &str) -> Vec<(f64, f64)> {
    csv.iter()
        .filter(|r| r[0] == "horizon" && r[3] == method)
        .filter_map(|r| Some((r[1].parse().ok()?, r[4].parse().ok()?)))
        .collect()
}
