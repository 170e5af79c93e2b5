//! Thesis Figures 4-18 to 4-26 (section 4-4-1): the predictive power of the
//! two dynamics models on the swimmer (`envs`' native MuJoCo-faithful
//! three-link swimmer, 8 observations, 2 torques).
//!
//! Both models are trained on the same random-action rollouts (the learning
//! loop's random trials: `task.initial_rollouts` of 100 steps), the
//! deep-kernel model with the settings of `configs/mountain_car_dkl.toml`
//! and the SE-GP with those of `configs/mountain_car_pilco.toml`. Then:
//!
//! - Figure 4-20: one-step MAE and MSE per state dimension over fresh
//!   rollouts of the fixed policy (mean over rollouts);
//! - Figures 4-21, 4-22: Q-Q plots of the one-step residuals;
//! - Figures 4-23 to 4-25: the multi-step prediction of the fixed policy
//!   through each model, DKL by the unscented transform and the SE-GP by
//!   moment matching (`pilco::Planner::predict`), against the empirical
//!   mean of rollouts of that policy on the system from the reset
//!   distribution;
//! - Figure 4-26: the condition number of `S_t` along that prediction.
//!
//! The fixed policy is a travelling-wave gait cloned into a 50-basis RBF
//! network (module `gait`); the thesis cloned a SAC policy into a
//! 150-basis one, which we do not have.

use ad_core::Tape;
use ad_core::optim::Control;
use anyhow::{Context, Result};
use envs::{EnvConfig, SwimmerConfig, SystemConfig, derive_seed};
use pilco::{DynamicsModel, Learner, PredictedTrajectory, RunConfig};
use policies::{PolicyConfig, RbfConfig, Squash};

use super::Ctx;
use super::gait::{self, Gait};
use super::runs::{Method, base_config, policy_rollouts};
use crate::output::{OutDir, Section, figure, mean_sd, sci, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style, qq_points};

/// The swimmer's observations, in order.
pub const NAMES: [&str; 8] = [
    "theta_0", "theta_1", "theta_2", "v_x", "v_y", "omega_0", "omega_1", "omega_2",
];

struct Sizes {
    train_rollouts: usize,
    train_steps: usize,
    test_rollouts: usize,
    horizon: usize,
    real_rollouts: usize,
    dkl_epochs: Option<usize>,
}

/// The swimmer version of a mountain-car config.
fn swimmer_config(mut c: RunConfig, s: &Sizes) -> RunConfig {
    c.seed = 0;
    c.env = EnvConfig {
        system: SystemConfig::Swimmer(SwimmerConfig::default()),
        disturbances: envs::Disturbances::default(),
    };
    c.task.initial_rollouts = s.train_rollouts;
    c.task.random_rollout_steps = s.train_steps;
    c.task.episode_steps = s.horizon;
    c.features = pilco::FeatureConfig {
        angles: Vec::new(),
        scale: Vec::new(),
        centre_spread: 1.0,
    };
    c.policy = PolicyConfig::Rbf(RbfConfig {
        num_basis: 50,
        squash: Squash::Sin,
        ..RbfConfig::default()
    });
    let mut w = vec![0.0; 8];
    w[3] = 1.0;
    c.reward = ut::RewardConfig::Linear { weights: w };
    // The cloned gait reads the swimmer's state itself.
    c.planning = c.planning.reading_the_state();
    c.planning.horizon = Some(s.horizon);
    c.planning.initial_mean = vec![0.0; 8];
    // The reset: U[-0.1, 0.1] on every coordinate (variance 0.2^2 / 12).
    c.planning.initial_cov = (0..8)
        .map(|i| (0..8).map(|j| if i == j { 0.2 * 0.2 / 12.0 } else { 0.0 }).collect())
        .collect();
    if let pilco::ModelConfig::Dkl(d) = &mut c.model {
        // The thesis's mini-batches (64 at learning rate 1e-3) on the
        // swimmer's thousand transitions: the mountain-car config trains on
        // the full batch for the few transitions of its first trials.
        d.dkl.training.full_batch = false;
        d.dkl.training.learning_rate = None;
        if let Some(e) = s.dkl_epochs {
            d.dkl.training.epochs = e;
        }
    }
    c
}

/// The mean observation of `runs` at every step all of them reach.
pub fn mean_observations(runs: &[envs::Trajectory]) -> Vec<Vec<f64>> {
    let steps = runs.iter().map(|r| r.observations.len()).min().unwrap_or(0);
    let dim = runs.first().and_then(|r| r.observations.first()).map_or(0, Vec::len);
    (0..steps)
        .map(|t| {
            (0..dim)
                .map(|a| runs.iter().map(|r| r.observations[t][a]).sum::<f64>() / runs.len() as f64)
                .collect()
        })
        .collect()
}

/// A multi-step prediction drawn against the system's mean, one panel per
/// state dimension, and how well they agree.
pub struct PredictionPanels {
    /// Per state dimension: the predicted mean with its 95% band and the
    /// system's mean (dashed).
    pub panels: Vec<Panel>,
    /// Steps compared (the shorter of prediction and system mean).
    pub steps: usize,
    /// Share of (step, dimension) pairs whose system mean lies inside the
    /// predicted 95% band.
    pub inside: f64,
    /// Mean absolute gap between the predicted and the system's mean.
    pub abs_err: f64,
}

/// [`PredictionPanels`] of `pred` against `real_mean` (one row per step),
/// the prediction in palette colour `colour`.
pub fn prediction_panels(pred: &PredictedTrajectory, real_mean: &[Vec<f64>], colour: usize) -> PredictionPanels {
    let steps = pred.means.len().min(real_mean.len());
    let dim = pred.means.first().map_or(0, Vec::len);
    let cells = (steps * dim).max(1) as f64;
    let (mut inside, mut abs_err) = (0usize, 0.0);
    let mut panels = Vec::new();
    for a in 0..dim {
        let sd = |t: usize| pred.covs[t][(a, a)].max(0.0).sqrt();
        let mean: Vec<(f64, f64)> = (0..steps).map(|t| (t as f64, pred.means[t][a])).collect();
        let band: Vec<(f64, f64, f64)> = (0..steps)
            .map(|t| {
                (
                    t as f64,
                    pred.means[t][a] - 1.96 * sd(t),
                    pred.means[t][a] + 1.96 * sd(t),
                )
            })
            .collect();
        for t in 0..steps {
            let d = (real_mean[t][a] - pred.means[t][a]).abs();
            inside += usize::from(d <= 1.96 * sd(t));
            abs_err += d / cells;
        }
        panels.push(Panel::Line(LinePlot {
            title: NAMES.get(a).map_or_else(|| format!("state {a}"), |n| (*n).to_string()),
            x_label: "step".into(),
            y_label: "".into(),
            series: vec![
                Series::line("prediction", mean, colour).with_band(band),
                Series::line(
                    "system (mean)",
                    (0..steps).map(|t| (t as f64, real_mean[t][a])).collect(),
                    7,
                )
                .with_style(Style::Dashed),
            ],
            ..LinePlot::default()
        }));
    }
    PredictionPanels {
        panels,
        steps,
        inside: inside as f64 / cells,
        abs_err,
    }
}

fn to_mat(m: &envs::Matrix) -> ad_core::Mat<f64> {
    ad_core::Mat::from_fn(m.rows, m.cols, |i, j| m.data[i * m.cols + j])
}

/// Per state dimension: per-rollout MAE and MSE, and every residual.
struct OneStep {
    mae: Vec<Vec<f64>>,
    mse: Vec<Vec<f64>>,
    residuals: Vec<Vec<f64>>,
}

fn one_step(learner: &Learner, model: &DynamicsModel, tests: &[envs::Trajectory]) -> Result<OneStep> {
    let mut o = OneStep {
        mae: vec![Vec::new(); 8],
        mse: vec![Vec::new(); 8],
        residuals: vec![Vec::new(); 8],
    };
    for t in tests {
        let set = envs::training_pairs(std::slice::from_ref(t)).context("test pairs")?;
        let x = learner.features().model_inputs(&set.inputs);
        let y = to_mat(&set.targets);
        let (mean, _) = model.predict(&x).context("one-step prediction")?;
        for a in 0..8 {
            let r: Vec<f64> = (0..y.nrows()).map(|i| y[(i, a)] - mean[(i, a)]).collect();
            let n = r.len() as f64;
            o.mae[a].push(r.iter().map(|v| v.abs()).sum::<f64>() / n);
            o.mse[a].push(r.iter().map(|v| v * v).sum::<f64>() / n);
            o.residuals[a].extend(r);
        }
    }
    Ok(o)
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let sizes = if ctx.quick {
        Sizes {
            train_rollouts: 2,
            train_steps: 40,
            test_rollouts: 5,
            horizon: 10,
            real_rollouts: 10,
            dkl_epochs: Some(100),
        }
    } else {
        Sizes {
            train_rollouts: 10,
            train_steps: 100,
            test_rollouts: 50,
            horizon: 100,
            real_rollouts: 50,
            dkl_epochs: None,
        }
    };
    let dkl_base = base_config(ctx, Method::Dkl).map_err(anyhow::Error::msg)?;
    let mut configs = vec![(Method::Dkl, swimmer_config(dkl_base, &sizes))];
    let mut notes = Vec::new();
    match base_config(ctx, Method::Pilco) {
        Ok(c) => configs.push((Method::Pilco, swimmer_config(c, &sizes))),
        Err(why) => notes.push(format!("PILCO: not run, PILCO config not available ({why}).")),
    }
    // The fixed policy: the fastest travelling wave of a small grid, cloned
    // into a 50-basis RBF network (module `gait`).
    let mut env = configs[0].1.env.build().context("building the swimmer")?;
    // Chosen and cloned over 100 steps (4 s) in every mode: a few thousand
    // steps of the simulator.
    const GAIT_STEPS: usize = 100;
    let (wave, wave_return) = Gait::fastest(env.as_mut(), GAIT_STEPS)?;
    let wave_runs: Vec<envs::Trajectory> = (0..10)
        .map(|k| wave.rollout(env.as_mut(), GAIT_STEPS, derive_seed(55, k as u64)))
        .collect::<Result<_>>()?;
    let action_max = env.action_bounds().high.to_vec();
    // The phase is read from the joints (angles 1, 2 and their velocities
    // 6, 7): the torso's heading and the world-frame velocities drift.
    let clone = gait::clone_rbf(&wave_runs, 50, &action_max, &[1, 2, 6, 7], 1.0)?;
    let clone_rms = gait::clone_error(&clone, &wave_runs)?;
    let features = pilco::Features::new(8, &[], &[]);
    // Fresh test rollouts of the clone.
    let tests = policy_rollouts(
        env.as_mut(),
        &clone,
        &features,
        sizes.test_rollouts,
        sizes.train_steps,
        |k| derive_seed(77, k as u64),
        "a test rollout of the cloned gait",
    )?;
    let clone_return = mean_sd(&tests.iter().map(|t| t.total_reward()).collect::<Vec<_>>()).0;
    notes.push(format!(
        "The fixed policy: the travelling wave a = 0.9 (sin(2 pi t / {:.0}), sin(2 pi t / {:.0} - {:.2})) \
         (period {:.1} s; the fastest of the grid, mean return {:.3} over {} steps) cloned into a \
         50-basis RBF network with sine squashing (RMS action difference along the wave's rollouts \
         {:.3}; mean return of the clone's test rollouts {:.3} over {} steps).",
        wave.period,
        wave.period,
        wave.lag,
        wave.period * env.dt(),
        wave_return,
        GAIT_STEPS,
        clone_rms,
        clone_return,
        sizes.train_steps
    ));

    let mut err_rows = Vec::new();
    let mut err_series = Vec::new();
    let mut qq_panels: Vec<Panel> = NAMES
        .iter()
        .map(|n| {
            Panel::Line(LinePlot {
                title: format!("Q-Q, {n}"),
                x_label: "normal quantile".into(),
                y_label: "residual quantile".into(),
                series: vec![Series::line("", vec![(-3.5, -3.5), (3.5, 3.5)], 7).with_style(Style::Dashed)],
                ..LinePlot::default()
            })
        })
        .collect();
    let mut msa_figs = Vec::new();
    let mut cond_series = Vec::new();
    let mut msa_rows = Vec::new();
    let mut csv = Vec::new();
    let mut real_mean: Vec<Vec<f64>> = Vec::new();
    for (method, config) in &configs {
        let mut learner = Learner::new(config.clone(), None).with_context(|| format!("{} learner", method.name()))?;
        learner
            .iteration(&mut |_| Control::Continue)
            .context("the random training rollouts")?;
        let (x, y) = learner.training_data().context("training data")?;
        let (model, _) = DynamicsModel::train(&config.model, &x, &y, derive_seed(0, 3001))
            .with_context(|| format!("training the {} model", method.name()))?;
        let e = one_step(&learner, &model, &tests)?;
        let (mut maes, mut mses) = (Vec::new(), Vec::new());
        for a in 0..8 {
            let (m, _) = mean_sd(&e.mae[a]);
            let (s, _) = mean_sd(&e.mse[a]);
            maes.push((a as f64, m));
            mses.push((a as f64, s));
            csv.push(vec![
                method.name().into(),
                NAMES[a].into(),
                m.to_string(),
                s.to_string(),
            ]);
            if let Panel::Line(p) = &mut qq_panels[a] {
                p.series.push(
                    Series::line(method.name(), qq_points(&e.residuals[a], 500), method.colour())
                        .with_style(Style::Points),
                );
            }
        }
        err_rows.push((method.name(), maes.clone(), mses.clone()));
        err_series
            .push(Series::line(format!("{} MSE", method.name()), mses, method.colour()).with_style(Style::LinePoints));
        err_series
            .push(Series::line(format!("{} MAE", method.name()), maes, method.colour()).with_style(Style::Dashed));

        // Multi-step prediction of the fixed policy (the cloned gait).
        let pol = clone.clone();
        if real_mean.is_empty() {
            let mut env = config.env.build().context("building the swimmer")?;
            let runs = policy_rollouts(
                env.as_mut(),
                &pol,
                learner.features(),
                sizes.real_rollouts,
                sizes.horizon,
                |k| derive_seed(99, k as u64),
                "a rollout of the fixed policy",
            )?;
            real_mean = mean_observations(&runs);
        }
        let mut tape = Tape::new();
        let pred = match learner.planner(&model).predict(&mut tape, &pol) {
            Ok(p) => p,
            Err(e) => {
                notes.push(format!("{}: the multi-step prediction failed: {e}.", method.name()));
                msa_rows.push(vec![
                    method.name().into(),
                    "failed".into(),
                    "".into(),
                    "".into(),
                    "".into(),
                ]);
                continue;
            }
        };
        let PredictionPanels {
            panels,
            steps,
            inside,
            abs_err,
        } = prediction_panels(&pred, &real_mean, method.colour());
        let name = format!("multi_step_{}", method.name().to_lowercase());
        Figure {
            panels,
            cols: 4,
            size: (1200, 550),
        }
        .save(&out.path(&name))?;
        msa_figs.push((method.name(), format!("{name}.png")));
        let cmax = pred.condition_numbers.iter().skip(1).copied().fold(f64::NAN, f64::max);
        let cfirst = pred.condition_numbers.get(1).copied().unwrap_or(f64::NAN);
        let clast = pred.condition_numbers.last().copied().unwrap_or(f64::NAN);
        cond_series.push(Series::line(
            method.name(),
            pred.condition_numbers
                .iter()
                .enumerate()
                .map(|(t, c)| (t as f64, *c))
                .collect(),
            method.colour(),
        ));
        msa_rows.push(vec![
            method.name().into(),
            steps.saturating_sub(1).to_string(),
            format!("{:.0}%", 100.0 * inside),
            sci(abs_err),
            format!("{cfirst:.1} / {cmax:.1} / {clast:.1}"),
        ]);
    }
    out.csv("one_step_errors.csv", &["model", "state", "mae", "mse"], &csv)?;
    Figure::single(Panel::Line(LinePlot {
        title: "one-step errors per state dimension (0-7)".into(),
        x_label: "state dimension".into(),
        y_label: "error".into(),
        log_y: true,
        series: err_series,
        ..LinePlot::default()
    }))
    .save(&out.path("one_step_errors"))?;
    Figure {
        panels: qq_panels,
        cols: 4,
        size: (1200, 550),
    }
    .save(&out.path("qq"))?;
    Figure::single(Panel::Line(LinePlot {
        title: "condition number of S_t along the prediction".into(),
        x_label: "step".into(),
        y_label: "condition number".into(),
        log_y: true,
        series: cond_series,
        ..LinePlot::default()
    }))
    .save(&out.path("condition"))?;

    let mut rows = Vec::new();
    for a in 0..8 {
        let mut row = vec![NAMES[a].to_string()];
        for (_, maes, mses) in &err_rows {
            row.push(sci(maes[a].1));
            row.push(sci(mses[a].1));
        }
        rows.push(row);
    }
    let mut header = vec!["state"];
    for (name, _, _) in &err_rows {
        header.push(if *name == "PILCO" { "MAE (SE-GP)" } else { "MAE (DKL)" });
        header.push(if *name == "PILCO" { "MSE (SE-GP)" } else { "MSE (DKL)" });
    }
    let mut body = table(&header, &rows);
    let mut figures = vec!["one_step_errors.png".to_string(), "qq.png".to_string()];
    body.push_str(&figure(
        "one-step MAE and MSE per state dimension (Figure 4-20)",
        "one_step_errors.png",
    ));
    if err_rows.len() == 2 {
        let better = (0..8).filter(|&a| err_rows[0].2[a].1 < err_rows[1].2[a].1).count();
        body.push_str(&format!(
            "- One-step MSE: DKL is lower than the SE-GP on {better} of 8 state dimensions (the thesis \
             finds DKL at least as accurate on every dimension).\n\n"
        ));
    }
    body.push_str(&figure(
        "Q-Q plots of the one-step residuals (Figures 4-21, 4-22)",
        "qq.png",
    ));
    for (name, f) in &msa_figs {
        body.push_str(&figure(
            &format!("{name}: multi-step prediction with 95% band, system mean dashed (Figures 4-23 to 4-25)"),
            f,
        ));
        figures.push(f.clone());
    }
    body.push_str(&figure(
        "condition numbers along the prediction (Figure 4-26)",
        "condition.png",
    ));
    figures.push("condition.png".into());
    body.push_str(&table(
        &[
            "model",
            "horizon (steps)",
            "system means inside the 95% band",
            "mean absolute gap to the system mean",
            "condition number first / max / last",
        ],
        &msa_rows,
    ));
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(&format!(
        "\nThe thesis's condition numbers (Figure 4-26): PILCO starts near 30, peaks near 500 and \
         decays to 30; DKL-PILCO rises from about 4 to about 20 over 100 s. Setup here: {} training \
         rollouts of {} random-action steps ({} transitions; dt = 0.04 s, so 100 steps are 4 s, not \
         the thesis's 100 s), {} test rollouts of the cloned gait, a {}-step prediction of the clone \
         against the mean of {} of its rollouts on the system. The thesis trained on 10 rollouts and \
         tested on rollouts of a SAC policy cloned into an RBF network; we have no SAC policy and \
         clone a travelling wave instead.\n",
        sizes.train_rollouts,
        sizes.train_steps,
        sizes.train_rollouts * sizes.train_steps,
        sizes.test_rollouts,
        sizes.horizon,
        sizes.real_rollouts
    ));
    Ok(Section {
        id: "swimmer-prediction".into(),
        title: "Swimmer: predictive power of the models".into(),
        thesis: "Figures 4-18 to 4-26".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}
