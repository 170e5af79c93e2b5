//! Thesis Table 4-7 and Figures 4-12, 4-13: the predictive power of the
//! dynamics models on mountain car.
//!
//! - Table 4-7: both models are trained on one random 80-step trial of the
//!   raw system (no action repeat, inputs `[position, velocity, force]`,
//!   targets the state differences), then the one-step MAE and MSE of each
//!   state difference are computed on each of 100 fresh random 80-step
//!   episodes (mean +- sd over the episodes). DKL is `dkl::MultiDkl` with
//!   the thesis's network and Algorithm 5 (the default `DklConfig`); PILCO's
//!   model is `gp::MultiOutputGp` with the GP settings of
//!   `configs/mountain_car_pilco.toml` (SE-ARD, standardised data, the
//!   PILCO peers' Gamma hyper-priors; the `gp` defaults when that file is
//!   missing), and, for the record, the `gp` defaults (maximum likelihood on
//!   raw units).
//! - Figure 4-12: Q-Q plots of the standardised one-step residuals against
//!   normal quantiles.
//! - Figure 4-13: the multi-step prediction of the final policy of the
//!   seed-0 learning run (nominal start) with its 95% band, against the
//!   trial that policy produced on the system.

use std::sync::Arc;

use anyhow::{Context, Result};
use dkl::{DklConfig, MultiDkl};
use envs::{MountainCar, random_rollout, training_pairs};
use faer::Mat;
use gp::{GpConfig, MultiOutputGp, Predictive, VarianceKind};

use super::Ctx;
use super::runs::{Method, RunOutcome, Start, runs};
use crate::output::{OutDir, Section, figure, mean_sd, sci, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style, qq_points};

fn to_mat(m: &envs::Matrix) -> Mat<f64> {
    Mat::from_fn(m.rows, m.cols, |i, j| m.data[i * m.cols + j])
}

/// Thesis Table 4-7: (MAE, MAE sd, MSE, MSE sd) per state, PILCO then DKL.
const THESIS: [(&str, [f64; 4], [f64; 4]); 2] = [
    (
        "position",
        [2.28e-2, 1.20e-4, 8.64e-4, 9.59e-5],
        [1.35e-2, 3.74e-5, 2.77e-4, 1.40e-5],
    ),
    (
        "velocity",
        [2.89e-2, 1.35e-2, 1.40e-3, 1.39e-6],
        [1.49e-3, 2.36e-7, 3.21e-6, 2.84e-12],
    ),
];

/// One model's one-step errors: per state, per-episode MAE and MSE, and all residuals.
struct Errors {
    name: String,
    mae: [Vec<f64>; 2],
    mse: [Vec<f64>; 2],
    residuals: [Vec<f64>; 2],
}

fn errors(
    name: &str,
    predict: &dyn Fn(&Mat<f64>) -> Result<Mat<f64>>,
    tests: &[(Mat<f64>, Mat<f64>)],
) -> Result<Errors> {
    let mut e = Errors {
        name: name.into(),
        mae: [Vec::new(), Vec::new()],
        mse: [Vec::new(), Vec::new()],
        residuals: [Vec::new(), Vec::new()],
    };
    for (x, y) in tests {
        let p = predict(x)?;
        for a in 0..2 {
            let r: Vec<f64> = (0..y.nrows()).map(|i| y[(i, a)] - p[(i, a)]).collect();
            let n = r.len() as f64;
            e.mae[a].push(r.iter().map(|v| v.abs()).sum::<f64>() / n);
            e.mse[a].push(r.iter().map(|v| v * v).sum::<f64>() / n);
            e.residuals[a].extend(r);
        }
    }
    Ok(e)
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let n_test = if ctx.quick { 20 } else { 100 };
    let mut env = MountainCar::new();
    let trial = random_rollout(&mut env, 80, 1).context("the training trial")?;
    let train = training_pairs(&[trial]).context("training pairs")?;
    let (x, y) = (to_mat(&train.inputs), to_mat(&train.targets));
    let tests: Vec<(Mat<f64>, Mat<f64>)> = (0..n_test)
        .map(|k| {
            let t = random_rollout(&mut env, 80, 1000 + k as u64).context("a test episode")?;
            let p = training_pairs(&[t]).context("test pairs")?;
            Ok((to_mat(&p.inputs), to_mat(&p.targets)))
        })
        .collect::<Result<_>>()?;

    let mut dc = DklConfig::default();
    if ctx.quick {
        dc.training.epochs = 200;
    }
    let mut dkl_model = MultiDkl::new(dc, x.as_ref(), y.as_ref()).context("building the DKL model")?;
    dkl_model.fit().context("training the DKL model")?;
    let pilco_gp = match super::runs::base_config(ctx, Method::Pilco).map(|c| c.model) {
        Ok(pilco::ModelConfig::SeGp(c)) => c.gp,
        _ => GpConfig::default(),
    };
    let mut gp_model = MultiOutputGp::new(pilco_gp, x.as_ref(), y.as_ref()).context("building the SE-GP")?;
    gp_model.fit().context("training the SE-GP")?;
    let mut gps_model =
        MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).context("building the default SE-GP")?;
    gps_model.fit().context("training the default SE-GP")?;

    let dkl_e = errors(
        "DKL",
        &|x| {
            Ok(dkl_model
                .predict(x.as_ref(), VarianceKind::Latent)
                .context("DKL prediction")?
                .mean)
        },
        &tests,
    )?;
    let gp_e = errors(
        "SE-GP (PILCO)",
        &|x| {
            Ok(gp_model
                .predict(x.as_ref(), VarianceKind::Latent)
                .context("SE-GP prediction")?
                .mean)
        },
        &tests,
    )?;
    let gps_e = errors(
        "SE-GP, gp defaults (ML, raw units)",
        &|x| {
            Ok(gps_model
                .predict(x.as_ref(), VarianceKind::Latent)
                .context("SE-GP prediction")?
                .mean)
        },
        &tests,
    )?;

    let mut rows = Vec::new();
    let mut csv = Vec::new();
    for (a, (state, thesis_pilco, thesis_dkl)) in THESIS.iter().enumerate() {
        for (e, thesis) in [(&dkl_e, Some(thesis_dkl)), (&gp_e, Some(thesis_pilco)), (&gps_e, None)] {
            let (mae, mae_sd) = mean_sd(&e.mae[a]);
            let (mse, mse_sd) = mean_sd(&e.mse[a]);
            rows.push(vec![
                (*state).into(),
                e.name.clone(),
                format!("{} +- {}", sci(mae), sci(mae_sd)),
                format!("{} +- {}", sci(mse), sci(mse_sd)),
                thesis.map_or(String::new(), |t| format!("{} +- {}", sci(t[0]), sci(t[1]))),
                thesis.map_or(String::new(), |t| format!("{} +- {}", sci(t[2]), sci(t[3]))),
            ]);
            for k in 0..e.mae[a].len() {
                csv.push(vec![
                    (*state).into(),
                    e.name.clone(),
                    k.to_string(),
                    e.mae[a][k].to_string(),
                    e.mse[a][k].to_string(),
                ]);
            }
        }
    }
    out.csv(
        "one_step_errors.csv",
        &["state", "model", "episode", "mae", "mse"],
        &csv,
    )?;

    // Q-Q plots.
    let qq_panels: Vec<Panel> = ["position difference", "velocity difference"]
        .iter()
        .enumerate()
        .map(|(a, name)| {
            let d = qq_points(&dkl_e.residuals[a], 800);
            let g = qq_points(&gp_e.residuals[a], 800);
            Panel::Line(LinePlot {
                title: format!("Q-Q of one-step residuals, {name}"),
                x_label: "normal quantile".into(),
                y_label: "standardised residual quantile".into(),
                series: vec![
                    Series::line("DKL", d, 0).with_style(Style::Points),
                    Series::line("SE-GP (PILCO)", g, 1).with_style(Style::Points),
                    Series::line("normal", vec![(-3.5, -3.5), (3.5, 3.5)], 7).with_style(Style::Dashed),
                ],
                ..LinePlot::default()
            })
        })
        .collect();
    Figure {
        panels: qq_panels,
        cols: 2,
        size: (1000, 450),
    }
    .save(&out.path("qq"))?;
    let excess_kurtosis = |r: &[f64]| {
        let (m, s) = mean_sd(r);
        r.iter().map(|v| ((v - m) / s).powi(4)).sum::<f64>() / r.len() as f64 - 3.0
    };
    let skew = |r: &[f64]| {
        let (m, s) = mean_sd(r);
        r.iter().map(|v| ((v - m) / s).powi(3)).sum::<f64>() / r.len() as f64
    };
    let mut shape_rows = Vec::new();
    for (a, state) in ["position", "velocity"].iter().enumerate() {
        for e in [&dkl_e, &gp_e] {
            shape_rows.push(vec![
                (*state).into(),
                e.name.clone(),
                format!("{:.2}", skew(&e.residuals[a])),
                format!("{:.2}", excess_kurtosis(&e.residuals[a])),
            ]);
        }
    }

    // Multi-step predictions of the learned policies.
    let mut figures = vec!["qq.png".to_string()];
    let mut msa_rows = Vec::new();
    let mut msa_panels = Vec::new();
    let mut notes = Vec::new();
    for method in [Method::Dkl, Method::Pilco] {
        let rs = match runs(ctx, method, Start::Valley)? {
            Err(why) => {
                notes.push(format!("{} multi-step prediction: not run, {why}.", method.name()));
                continue;
            }
            Ok(rs) => rs,
        };
        let r: &Arc<RunOutcome> = &rs[0];
        let (Some(pred), Some(real)) = (&r.predicted, r.trials.last()) else {
            notes.push(format!("{}: the run has no prediction.", method.name()));
            continue;
        };
        let steps = pred.means.len().min(real.observations.len());
        let mut inside = [0usize; 2];
        let mut width = [0.0; 2];
        let mut mcsv = Vec::new();
        for (a, name) in ["position", "velocity"].iter().enumerate() {
            let mut mean = Vec::new();
            let mut band = Vec::new();
            let mut truth = Vec::new();
            for t in 0..steps {
                let m = pred.means[t][a];
                let sd = pred.covs[t][(a, a)].max(0.0).sqrt();
                let o = real.observations[t][a];
                mean.push((t as f64, m));
                band.push((t as f64, m - 1.96 * sd, m + 1.96 * sd));
                truth.push((t as f64, o));
                inside[a] += usize::from((o - m).abs() <= 1.96 * sd);
                width[a] += 2.0 * 1.96 * sd / steps as f64;
                mcsv.push(vec![
                    name.to_string(),
                    t.to_string(),
                    m.to_string(),
                    sd.to_string(),
                    o.to_string(),
                ]);
            }
            msa_panels.push(Panel::Line(LinePlot {
                title: format!("{}: {name}", method.name()),
                x_label: "decision (5 system steps)".into(),
                y_label: (*name).into(),
                series: vec![
                    Series::line("prediction, 95% band", mean, method.colour()).with_band(band),
                    Series::line("system", truth, 7).with_style(Style::LinePoints),
                ],
                ..LinePlot::default()
            }));
        }
        out.csv(
            &format!("multi_step_{}.csv", method.name().to_lowercase()),
            &["state", "t", "mean", "sd", "real"],
            &mcsv,
        )?;
        msa_rows.push(vec![
            method.name().into(),
            steps.to_string(),
            format!("{} / {}", inside[0], inside[1]),
            format!("{} / {}", sci(width[0]), sci(width[1])),
        ]);
    }
    if !msa_panels.is_empty() {
        let rows_n = msa_panels.len() / 2;
        Figure {
            panels: msa_panels,
            cols: 2,
            size: (1000, 350 * rows_n as u32 + 50),
        }
        .save(&out.path("multi_step"))?;
        figures.push("multi_step.png".into());
    }

    let (dkl_vel, gp_vel) = (mean_sd(&dkl_e.mse[1]).0, mean_sd(&gp_e.mse[1]).0);
    let (dkl_pos, gp_pos) = (mean_sd(&dkl_e.mse[0]).0, mean_sd(&gp_e.mse[0]).0);
    let mut body = table(
        &[
            "state difference",
            "model",
            "MAE (ours)",
            "MSE (ours)",
            "MAE (thesis)",
            "MSE (thesis)",
        ],
        &rows,
    );
    body.push_str(&format!(
        "- DKL against the thesis's DKL: MSE {} (position) and {} (velocity) against {} and {}: {}.\n",
        sci(dkl_pos),
        sci(dkl_vel),
        sci(THESIS[0].2[2]),
        sci(THESIS[1].2[2]),
        match (dkl_pos <= THESIS[0].2[2], dkl_vel <= THESIS[1].2[2]) {
            (true, true) => "ours is at least as accurate on both".to_string(),
            (false, false) => "ours is less accurate on both".to_string(),
            (true, false) => "ours is better on the position, worse on the velocity".to_string(),
            (false, true) => "ours is better on the velocity, worse on the position".to_string(),
        }
    ));
    body.push_str(&format!(
        "- DKL against the SE-GP here: velocity MSE {} vs {} ({}), position {} vs {} ({}). The thesis \
         finds DKL better on both.\n",
        sci(dkl_vel),
        sci(gp_vel),
        if dkl_vel < gp_vel { "DKL better" } else { "SE-GP better" },
        sci(dkl_pos),
        sci(gp_pos),
        if dkl_pos < gp_pos { "DKL better" } else { "SE-GP better" },
    ));
    body.push_str(&format!(
        "- Our errors are those of the state differences on the raw system. The thesis's PILCO \
         numbers are far larger than ours (velocity MSE 1.40e-3, i.e. an RMS error of 0.037, where \
         a velocity difference is at most 0.0015 + 0.0025 = 0.004 in size), which suggests its SE-GP \
         baseline was poorly fitted or its errors measured in other units; our SE-GP (velocity MSE \
         {}) fits the smooth mountain-car dynamics closely after 80 points, so the thesis's DKL \
         advantage over PILCO in one-step accuracy is {} here.\n\n",
        sci(gp_vel),
        if dkl_vel < gp_vel && dkl_pos < gp_pos {
            "reproduced"
        } else {
            "not reproduced"
        }
    ));
    body.push_str(&figure("Q-Q plots of the one-step residuals (Figure 4-12)", "qq.png"));
    body.push_str(&table(&["state", "model", "skewness", "excess kurtosis"], &shape_rows));
    if !msa_rows.is_empty() {
        body.push_str(&figure(
            "multi-step prediction with 95% band against the system (Figure 4-13)",
            "multi_step.png",
        ));
        body.push_str(&table(
            &[
                "method",
                "steps",
                "real states inside the 95% band (position / velocity)",
                "mean band width (position / velocity)",
            ],
            &msa_rows,
        ));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(&format!(
        "\nSetup: training trial = 80 random steps (seed 1); {n_test} test episodes of 80 random \
         steps (seeds 1000...). The multi-step prediction is the planner's (the model the final \
         policy was optimised with, the belief from the initial distribution, 40 decisions) beside \
         the trial the final policy then produced; the thesis's Figure 4-13 has no numbers, so the \
         band coverage and width stand in for its visual comparison.\n"
    ));
    Ok(Section {
        id: "mc-prediction".into(),
        title: "Mountain car: predictive power of the models".into(),
        thesis: "Table 4-7, Figures 4-12, 4-13".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}
