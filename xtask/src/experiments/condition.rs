//! Thesis Figures 4-14 and 4-15: numerical stability, measured by the
//! condition number `lambda_max / lambda_min` of the predicted state
//! covariance `S_t` (`ut::spectrum`, via `pilco::Planner::predict`).
//!
//! - Figure 4-14 (a): along the horizon of the final policy's prediction,
//!   after model and policy optimisation (every seed of the nominal runs).
//! - Figure 4-14 (b): the largest condition number along the horizon at
//!   every step of one policy optimisation (seed 0, first learning
//!   iteration: the model of the random trial, the initial policy, Adam).
//! - Figure 4-15: along the horizon when the model's likelihood noise is
//!   fixed at several levels (the model retrained on seed 0's final data,
//!   the final policy kept).

use ad_core::Tape;
use ad_core::optim::{AdamConfig, AdamState, Control};
use anyhow::{Context, Result, anyhow};
use envs::derive_seed;
use pilco::{DynamicsModel, Learner, ModelConfig, OptimiserConfig};
use policies::Policy;

use super::Ctx;
use super::runs::{Method, RunOutcome, Start, run_config, runs};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

/// The largest condition number along the horizon of `policy` under `model`.
fn max_condition(
    learner: &Learner,
    model: &DynamicsModel,
    policy: &policies::AnyPolicy,
    tape: &mut Tape,
) -> Result<f64> {
    let pred = learner
        .planner(model)
        .predict(tape, policy)
        .map_err(|e| anyhow!("predicting during policy optimisation: {e}"))?;
    Ok(pred.condition_numbers.iter().skip(1).copied().fold(f64::NAN, f64::max))
}

/// Figure 4-14 (b): the max condition number at each Adam step of the first
/// policy optimisation of seed 0.
/// `(step, max condition number, predicted return)` per Adam step, or why
/// the method's config is not available.
type OptimisationTrace = std::result::Result<Vec<(f64, f64, f64)>, String>;

fn during_optimisation(ctx: &Ctx, method: Method) -> Result<OptimisationTrace> {
    let config = match run_config(ctx, method, Start::Valley, 0) {
        Ok(c) => c,
        Err(why) => return Ok(Err(why)),
    };
    let adam = match &config.planning.optimiser {
        OptimiserConfig::Adam(a) => a.clone(),
        OptimiserConfig::Lbfgs(_) => AdamConfig {
            learning_rate: 0.05,
            max_iters: if ctx.quick { 40 } else { 150 },
            ..AdamConfig::default()
        },
    };
    let mut learner = Learner::new(config.clone(), None).context("building the learner")?;
    learner
        .iteration(&mut |_| Control::Continue)
        .context("the random trial")?;
    let (x, y) = learner.training_data().context("training data")?;
    let (model, _) = DynamicsModel::train(&config.model, &x, &y, derive_seed(config.seed, 3001))
        .context("training the first model")?;
    let mut policy = learner.policy().clone();
    let mut theta = policy.params();
    let mut grad = vec![0.0; theta.len()];
    let mut state = AdamState::new(theta.len());
    let (mut tape, mut tape2) = (Tape::new(), Tape::new());
    let mut out = Vec::new();
    for it in 0..adam.max_iters {
        let j = match learner
            .planner(&model)
            .objective(&mut tape, &policy, &theta, Some(&mut grad))
        {
            Ok(j) => j,
            Err(e) => return Ok(Err(format!("the objective failed at step {it}: {e}"))),
        };
        policy.set_params(&theta).context("setting policy parameters")?;
        let c = match max_condition(&learner, &model, &policy, &mut tape2) {
            Ok(c) => c,
            Err(e) => return Ok(Err(format!("the prediction failed at step {it}: {e}"))),
        };
        out.push((it as f64, c, j));
        grad.iter_mut().for_each(|g| *g = -*g);
        state
            .step(&adam, adam.learning_rate, &mut theta, &mut grad)
            .context("Adam step")?;
    }
    Ok(Ok(out))
}

/// Figure 4-15: condition numbers along the horizon for fixed noise levels.
/// Per noise level: the condition numbers along the horizon, or why the
/// prediction failed (a failure is a finding here, not an error).
type NoiseSweep = Vec<(f64, std::result::Result<Vec<f64>, String>)>;

fn versus_noise(ctx: &Ctx, r: &RunOutcome, levels: &[f64]) -> Result<NoiseSweep> {
    let learner = {
        let mut l = Learner::new(r.config.clone(), None).context("building the learner")?;
        // Only the features, reward and planning settings are used: the
        // model and policy come from the finished run.
        l.iteration(&mut |_| Control::Continue).context("the random trial")?;
        l
    };
    let (x, y) = r.training_data()?;
    let mut out = Vec::new();
    for &level in levels {
        let mut mc = r.config.model.clone();
        match &mut mc {
            ModelConfig::Dkl(d) => {
                d.dkl.initial.noise_variance = Some(level);
                d.dkl.fixed.noise_variance = true;
                if ctx.quick {
                    d.dkl.training.epochs = d.dkl.training.epochs.min(150);
                }
            }
            ModelConfig::SeGp(g) => {
                g.gp.initial.noise_variance = Some(level);
                g.gp.fixed.noise_variance = true;
            }
        }
        let (model, _) = DynamicsModel::train(&mc, &x, &y, derive_seed(r.seed, 3000 + r.metrics.len() as u64))
            .with_context(|| format!("training with noise variance {level:e}"))?;
        let mut tape = Tape::new();
        let pred = learner
            .planner(&model)
            .predict(&mut tape, r.policy())
            .map(|p| p.condition_numbers)
            .map_err(|e| e.to_string());
        out.push((level, pred));
    }
    Ok(out)
}

/// The condition number of `S` in the scaled coordinates `x_i / scale_i`
/// the policy and model see (`diag(1/scale) S diag(1/scale)`).
fn scaled_condition(s: &ad_core::Mat<f64>, scale: &[f64]) -> f64 {
    let k = |i: usize| scale.get(i).copied().unwrap_or(1.0);
    let m = ad_core::Mat::from_fn(s.nrows(), s.ncols(), |i, j| s[(i, j)] / (k(i) * k(j)));
    ut::spectrum::spectrum(m.as_ref()).map_or(f64::NAN, |sp| sp.condition_number)
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let mut horizon_series = Vec::new();
    let mut opt_series = Vec::new();
    let mut noise_panels = Vec::new();
    let mut csv = Vec::new();
    let levels: Vec<f64> = if ctx.quick {
        vec![1e-8, 1e-6]
    } else {
        vec![1e-10, 1e-9, 1e-8, 1e-7, 1e-6]
    };
    for method in [Method::Dkl, Method::Pilco] {
        let rs = match runs(ctx, method, Start::Valley)? {
            Err(why) => {
                notes.push(format!("{}: not run, {why}.", method.name()));
                rows.push(vec![
                    method.name().into(),
                    "not run".into(),
                    "".into(),
                    "".into(),
                    "".into(),
                    if method == Method::Dkl {
                        "<= 20"
                    } else {
                        "peaks 300-400"
                    }
                    .into(),
                ]);
                continue;
            }
            Ok(rs) => rs,
        };
        let mut maxima = Vec::new();
        let mut scaled_maxima = Vec::new();
        for r in rs.iter() {
            if let Some(p) = &r.predicted {
                let m = p.condition_numbers.iter().skip(1).copied().fold(f64::NAN, f64::max);
                maxima.push(m);
                scaled_maxima.push(
                    p.covs
                        .iter()
                        .skip(1)
                        .map(|c| scaled_condition(c, &r.config.features.scale))
                        .fold(f64::NAN, f64::max),
                );
                for (t, c) in p.condition_numbers.iter().enumerate() {
                    csv.push(vec![
                        method.name().into(),
                        r.seed.to_string(),
                        t.to_string(),
                        c.to_string(),
                    ]);
                }
                if r.seed == 0 {
                    horizon_series.push(
                        Series::line(
                            format!("{} seed 0", method.name()),
                            p.condition_numbers
                                .iter()
                                .enumerate()
                                .map(|(t, c)| (t as f64, *c))
                                .collect(),
                            method.colour(),
                        )
                        .with_style(Style::LinePoints),
                    );
                }
            }
        }
        let (mm, ms) = mean_sd(&maxima);
        let (sm, ss) = mean_sd(&scaled_maxima);
        let largest = maxima.iter().copied().fold(f64::NAN, f64::max);
        let opt = during_optimisation(ctx, method)?;
        let opt_max = match &opt {
            Ok(v) => {
                out.csv(
                    &format!("during_optimisation_{}.csv", method.name().to_lowercase()),
                    &["step", "max_condition", "predicted_return"],
                    &v.iter()
                        .map(|p| vec![p.0.to_string(), p.1.to_string(), p.2.to_string()])
                        .collect::<Vec<_>>(),
                )?;
                opt_series.push(Series::line(
                    method.name(),
                    v.iter().map(|p| (p.0, p.1)).collect(),
                    method.colour(),
                ));
                v.iter().map(|p| p.1).fold(f64::NAN, f64::max)
            }
            Err(why) => {
                notes.push(format!("{} during optimisation: {why}.", method.name()));
                f64::NAN
            }
        };
        rows.push(vec![
            method.name().into(),
            format!("{mm:.1} +- {ms:.1}"),
            format!("{largest:.1}"),
            format!("{opt_max:.1}"),
            format!("{sm:.1} +- {ss:.1}"),
            if method == Method::Dkl {
                "<= 20"
            } else {
                "peaks 300-400"
            }
            .into(),
        ]);
        let vs = versus_noise(ctx, &rs[0], &levels)?;
        let mut series = Vec::new();
        for (k, (level, cs)) in vs.iter().enumerate() {
            let Ok(cs) = cs else { continue };
            series.push(Series::line(
                format!("noise variance {level:.0e}"),
                cs.iter().enumerate().map(|(t, c)| (t as f64, *c)).collect(),
                k,
            ));
        }
        let worst = vs
            .iter()
            .map(|(l, cs)| match cs {
                Ok(cs) => format!("{l:.0e}: {:.1}", cs.iter().skip(1).copied().fold(f64::NAN, f64::max)),
                Err(why) => format!("{l:.0e}: the prediction failed ({why})"),
            })
            .collect::<Vec<_>>()
            .join(", ");
        notes.push(format!(
            "{} with the likelihood noise fixed (largest condition number along the horizon per \
             noise variance): {worst}.",
            method.name()
        ));
        noise_panels.push(Panel::Line(LinePlot {
            title: format!("{}: condition number vs likelihood noise", method.name()),
            x_label: "decision".into(),
            y_label: "condition number of S_t".into(),
            log_y: true,
            series,
            ..LinePlot::default()
        }));
        if method == Method::Dkl {
            let c0 = &rs[0].config.planning.initial_cov;
            let s0 = ad_core::Mat::from_fn(c0.len(), c0.len(), |i, j| c0[i][j]);
            let init_cond = ut::spectrum::spectrum(s0.as_ref()).map_or(f64::NAN, |sp| sp.condition_number);
            notes.push(if largest <= 20.0 {
                format!("DKL-PILCO's largest condition number over all seeds, {largest:.1}, is within the thesis's bound of 20.")
            } else {
                format!(
                    "DKL-PILCO's largest condition number over all seeds, {largest:.1}, exceeds the thesis's 20 \
                     (mean of the per-seed maxima {mm:.1}; in the scaled coordinates the model and policy \
                     work in, {sm:.1}). Our initial belief is the reset's spread (position variance \
                     0.2^2/12, velocity variance 1e-6), whose own condition number is {init_cond:.0}, so \
                     S_t starts ill-conditioned by construction; the thesis does not give its initial \
                     covariance."
                )
            });
        }
    }
    out.csv(
        "condition_along_horizon.csv",
        &["method", "seed", "t", "condition"],
        &csv,
    )?;
    let mut figures = Vec::new();
    if !horizon_series.is_empty() {
        Figure::grid(
            vec![
                Panel::Line(LinePlot {
                    title: "along the horizon (final policy)".into(),
                    x_label: "decision".into(),
                    y_label: "condition number of S_t".into(),
                    log_y: true,
                    series: horizon_series,
                    ..LinePlot::default()
                }),
                Panel::Line(LinePlot {
                    title: "largest along the horizon, per Adam step".into(),
                    x_label: "policy optimisation step".into(),
                    y_label: "max condition number".into(),
                    log_y: true,
                    series: opt_series,
                    ..LinePlot::default()
                }),
            ],
            2,
        )
        .save(&out.path("condition"))?;
        figures.push("condition.png".to_string());
        let n = noise_panels.len();
        Figure {
            panels: noise_panels,
            cols: n.max(1),
            size: (if n > 1 { 1000 } else { 800 }, 450),
        }
        .save(&out.path("condition_vs_noise"))?;
        figures.push("condition_vs_noise.png".to_string());
    }
    let mut body = table(
        &[
            "method",
            "max along the horizon, mean +- sd over seeds (ours)",
            "largest over seeds (ours)",
            "largest during the first policy optimisation (ours)",
            "max along the horizon in scaled coordinates x / scale (ours)",
            "thesis",
        ],
        &rows,
    );
    if !figures.is_empty() {
        body.push_str(&figure(
            "condition numbers along the horizon and during optimisation (Figure 4-14)",
            "condition.png",
        ));
        body.push_str(&figure(
            "condition numbers for fixed likelihood noise (Figure 4-15)",
            "condition_vs_noise.png",
        ));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(
        "\nThe condition number is that of the belief over the raw state (position, velocity), as \
         `ut::spectrum` computes it (`lambda_max / lambda_min`); the scaled column divides the \
         coordinates by the feature scales (0.5, 0.03) first. Figure 4-14 (b) re-runs the first \
         policy optimisation of seed 0 (the model of the random trial, Adam from the initial policy) \
         and records the largest condition number along the predicted horizon at every step. The \
         noise levels of Figure 4-15 are variances in data units, the same for both outputs (the \
         thesis does not give its levels or units); the model is retrained with the noise fixed and \
         the final policy is kept. The thesis's values are read from its figures.\n",
    );
    Ok(Section {
        id: "condition".into(),
        title: "Numerical stability: condition numbers".into(),
        thesis: "Figures 4-14, 4-15".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}
