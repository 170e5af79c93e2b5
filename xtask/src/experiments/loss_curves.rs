//! Thesis Figures 4-27 and 4-28: training and validation loss of the
//! mountain-car and the swimmer dynamics models, for the deep kernel with
//! and without stochastic mini-batching and with and without batch
//! normalisation, and for the plain SE-GP.
//!
//! Data: 5 random 80-step trials of the raw mountain car (400
//! transitions), 5 random 100-step rollouts of the swimmer (500), 20% held
//! out for validation (the same split for every model). DKL losses
//! are `dkl`'s own per-epoch records: the training loss is the batch's
//! negative log marginal likelihood per point, the validation loss the
//! negative log predictive density per held-out point (standardised units),
//! both summed over the two outputs. Mini-batching: batch 64, learning rate
//! 1e-3 (thesis); full batch: learning rate 1e-2 with batch norm, 1e-3
//! without (the thesis's exception, whose value it does not give). The
//! SE-GP is trained full-batch by Adam (learning rate 1e-2); its validation
//! loss is measured by retraining to each checkpoint. The thesis's "GP
//! with mini-batching" is the SE-GP trained by Adam on the exact marginal
//! likelihood of mini-batches of 64 (`gp_minibatch_curves`).

use ad_core::optim::{AdamConfig, AdamState};
use anyhow::{Context, Result};
use dkl::{DklConfig, MultiDkl};
use envs::{MountainCar, random_rollout, training_pairs};
use faer::Mat;
use gp::{
    ExactGp, GpConfig, Hyperparameters, MultiOutputGp, OptimizerConfig, Predictive, StandardizeConfig, VarianceKind,
};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::Ctx;
use crate::output::{OutDir, Section, figure, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

fn to_mat(m: &envs::Matrix) -> Mat<f64> {
    Mat::from_fn(m.rows, m.cols, |i, j| m.data[i * m.cols + j])
}

/// One curve pair.
struct Curves {
    name: String,
    train: Vec<(f64, f64)>,
    validation: Vec<(f64, f64)>,
}

fn dkl_curves(
    name: &str,
    x: &Mat<f64>,
    y: &Mat<f64>,
    mini_batch: bool,
    batch_norm: bool,
    epochs: usize,
) -> Result<Curves> {
    let mut c = DklConfig::default();
    c.network.batch_norm = batch_norm;
    c.training.full_batch = !mini_batch;
    c.training.epochs = epochs;
    c.training.validation_fraction = 0.2;
    c.training.learning_rate = Some(if mini_batch || !batch_norm { 1e-3 } else { 1e-2 });
    let mut m = MultiDkl::new(c, x.as_ref(), y.as_ref()).with_context(|| format!("building {name}"))?;
    let reports = m.fit().with_context(|| format!("training {name}"))?;
    let n = reports.iter().map(|r| r.epochs.len()).min().unwrap_or(0);
    let mut train = Vec::with_capacity(n);
    let mut validation = Vec::with_capacity(n);
    for e in 0..n {
        let t: f64 = reports.iter().map(|r| r.epochs[e].train_loss).sum();
        let v: f64 = reports
            .iter()
            .map(|r| r.epochs[e].validation_loss.unwrap_or(f64::NAN))
            .sum();
        train.push(((e + 1) as f64, t));
        validation.push(((e + 1) as f64, v));
    }
    Ok(Curves {
        name: name.into(),
        train,
        validation,
    })
}

/// `-log N(r | 0, v)`: the negative log predictive density of a residual
/// `r` under predictive variance `v`.
fn gaussian_nlpd(v: f64, r: f64) -> f64 {
    0.5 * (std::f64::consts::TAU * v).ln() + 0.5 * r * r / v
}

/// The SE-GP's loss after `iters` Adam iterations from the default start:
/// (training NLML per point, validation NLPD per point), summed over outputs,
/// in standardised units.
fn gp_at(xt: &Mat<f64>, yt: &Mat<f64>, xv: &Mat<f64>, yv: &Mat<f64>, iters: usize) -> Result<(f64, f64)> {
    let mut c = GpConfig {
        standardize: StandardizeConfig {
            inputs: true,
            targets: true,
        },
        ..GpConfig::default()
    };
    c.training.optimizer = OptimizerConfig::Adam(AdamConfig {
        learning_rate: 1e-2,
        max_iters: iters,
        ..AdamConfig::default()
    });
    let mut gp = MultiOutputGp::new(c, xt.as_ref(), yt.as_ref()).context("building the SE-GP")?;
    let reports = gp.fit().context("training the SE-GP")?;
    let n = xt.nrows() as f64;
    let train: f64 = reports.iter().map(|r| r.objective / n).sum();
    let p = gp
        .predict(xv.as_ref(), VarianceKind::Noisy)
        .context("SE-GP validation prediction")?;
    let mut val = 0.0;
    for a in 0..yt.ncols() {
        // Standardise with the training targets' mean and sd.
        let m = (0..yt.nrows()).map(|i| yt[(i, a)]).sum::<f64>() / n;
        let s = ((0..yt.nrows()).map(|i| (yt[(i, a)] - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        val += (0..yv.nrows())
            .map(|i| gaussian_nlpd(p.variance[(i, a)] / (s * s), (yv[(i, a)] - p.mean[(i, a)]) / s))
            .sum::<f64>()
            / yv.nrows() as f64;
    }
    Ok((train, val))
}

/// Column `a` of `m` as an `n x 1` matrix.
fn column(m: &Mat<f64>, a: usize) -> Mat<f64> {
    Mat::from_fn(m.nrows(), 1, |i, _| m[(i, a)])
}

/// `m` standardised column by column with the mean and sd of `by`'s columns.
fn standardised(m: &Mat<f64>, by: &Mat<f64>) -> Mat<f64> {
    let n = by.nrows() as f64;
    let stats: Vec<(f64, f64)> = (0..by.ncols())
        .map(|j| {
            let mean = (0..by.nrows()).map(|i| by[(i, j)]).sum::<f64>() / n;
            let var = (0..by.nrows()).map(|i| (by[(i, j)] - mean).powi(2)).sum::<f64>() / (n - 1.0);
            (mean, var.sqrt().max(1e-12))
        })
        .collect();
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| (m[(i, j)] - stats[j].0) / stats[j].1)
}

/// The SE-GP trained by Adam on mini-batches, the thesis's "GP with
/// mini-batching": inputs and targets standardised with the training set's
/// statistics (the same units as the full-batch curve); each epoch takes the
/// training set in a fresh random order, cut into batches of `batch`; each
/// batch's own exact marginal likelihood (a GP on the batch alone, per
/// point) and its gradient make one Adam step (learning rate 1e-2) on the
/// log hyperparameters, projected onto `gp`'s lower bounds, one GP per
/// output from `gp`'s default start. At the
/// checkpoints: the training loss (NLML per point of the whole training set
/// under the current hyperparameters) and the validation NLPD per point,
/// summed over the outputs.
fn gp_minibatch_curves(
    xt: &Mat<f64>,
    yt: &Mat<f64>,
    xv: &Mat<f64>,
    yv: &Mat<f64>,
    batch: usize,
    checkpoints: &[usize],
) -> Result<Curves> {
    let config = GpConfig {
        standardize: StandardizeConfig {
            inputs: false,
            targets: false,
        },
        ..GpConfig::default()
    };
    let (xs, ys) = (standardised(xt, xt), standardised(yt, yt));
    let (xvs, yvs) = (standardised(xv, xt), standardised(yv, yt));
    let n = xs.nrows();
    let adam = AdamConfig {
        learning_rate: 1e-2,
        ..AdamConfig::default()
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2025);
    let (mut train, mut validation) = (Vec::new(), Vec::new());
    let mut full: Vec<ExactGp> = (0..ys.ncols())
        .map(|a| ExactGp::new(config.clone(), xs.as_ref(), column(&ys, a).as_ref()))
        .collect::<std::result::Result<_, _>>()
        .context("building the SE-GP")?;
    // Log hyperparameters per output: lengthscales, signal, noise.
    let mut theta: Vec<Vec<f64>> = full
        .iter()
        .map(|g| {
            let h = g.hyperparameters();
            h.lengthscales
                .iter()
                .chain([&h.signal_variance, &h.noise_variance])
                .map(|v| v.ln())
                .collect()
        })
        .collect();
    let natural = |t: &[f64]| {
        let k = t.len() - 2;
        Hyperparameters::new(t[..k].iter().map(|v| v.exp()).collect(), t[k].exp(), t[k + 1].exp())
    };
    let mut states: Vec<AdamState> = theta.iter().map(|t| AdamState::new(t.len())).collect();
    // One GP per output whose data become each batch in turn.
    let mut on_batch = full.clone();
    let mut order: Vec<usize> = (0..n).collect();
    let last = checkpoints.iter().copied().max().unwrap_or(0);
    for epoch in 1..=last {
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        for chunk in order.chunks(batch) {
            let xb = Mat::from_fn(chunk.len(), xs.ncols(), |i, j| xs[(chunk[i], j)]);
            for (a, ((t, state), gp)) in theta.iter_mut().zip(&mut states).zip(&mut on_batch).enumerate() {
                let yb = Mat::from_fn(chunk.len(), 1, |i, _| ys[(chunk[i], a)]);
                let h = natural(t);
                gp.set_data(xb.as_ref(), yb.as_ref()).context("a mini-batch")?;
                gp.set_hyperparameters(h.clone())
                    .context("mini-batch hyperparameters")?;
                let (_, g) = gp
                    .log_marginal_likelihood_and_gradient()
                    .context("the mini-batch marginal likelihood")?;
                // d(-LML / m) / d(log h) = -(dLML / dh) h / m.
                let m = chunk.len() as f64;
                let mut grad: Vec<f64> = g
                    .lengthscales
                    .iter()
                    .zip(&h.lengthscales)
                    .map(|(g, v)| -g * v / m)
                    .chain([
                        -g.signal_variance * h.signal_variance / m,
                        -g.noise_variance * h.noise_variance / m,
                    ])
                    .collect();
                state
                    .step(&adam, adam.learning_rate, t, &mut grad)
                    .context("Adam step")?;
                // Projected onto the lower bounds (the data are standardised,
                // so model units are data units), as `gp`'s own training
                // keeps them.
                let k = t.len() - 2;
                let lb = &config.lower_bounds;
                for (i, v) in t.iter_mut().enumerate() {
                    let bound = if i < k {
                        lb.lengthscale
                    } else if i == k {
                        lb.signal_variance
                    } else {
                        lb.noise_variance
                    };
                    *v = v.max((bound * (1.0 + 1e-9)).ln());
                }
            }
        }
        if checkpoints.contains(&epoch) {
            let (mut tl, mut vl) = (0.0, 0.0);
            for (a, (gp, t)) in full.iter_mut().zip(&theta).enumerate() {
                gp.set_hyperparameters(natural(t)).context("hyperparameters")?;
                tl -= gp
                    .log_marginal_likelihood()
                    .context("the training marginal likelihood")?
                    / n as f64;
                let p = gp
                    .predict(xvs.as_ref(), VarianceKind::Noisy)
                    .context("SE-GP validation prediction")?;
                vl += (0..yvs.nrows())
                    .map(|i| gaussian_nlpd(p.variance[(i, 0)], yvs[(i, a)] - p.mean[(i, 0)]))
                    .sum::<f64>()
                    / yvs.nrows() as f64;
            }
            train.push((epoch as f64, tl));
            validation.push((epoch as f64, vl));
        }
    }
    Ok(Curves {
        name: format!("SE-GP, mini-batch {batch} (Adam)"),
        train,
        validation,
    })
}

/// Every model's curves on one data set (`x` rows of inputs, `y` targets).
fn all_curves(ctx: &Ctx, x: &Mat<f64>, y: &Mat<f64>) -> Result<Vec<Curves>> {
    let epochs = if ctx.quick { 60 } else { 1000 };
    let scenarios = [
        ("DKL, mini-batch, batch norm", true, true),
        ("DKL, mini-batch, no batch norm", true, false),
        ("DKL, full batch, batch norm", false, true),
        ("DKL, full batch, no batch norm", false, false),
    ];
    let mut curves = Vec::new();
    for (name, mb, bn) in scenarios {
        curves.push(dkl_curves(name, x, y, mb, bn, epochs)?);
    }
    // The SE-GP on a fixed 80/20 split of its own (first 80% of a shuffled order).
    let n = x.nrows();
    let mut order: Vec<usize> = (0..n).collect();
    // A seeded Fisher-Yates shuffle.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2024);
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    let nt = n * 4 / 5;
    let pick = |idx: &[usize], m: &Mat<f64>| Mat::from_fn(idx.len(), m.ncols(), |i, j| m[(idx[i], j)]);
    let (xt, yt) = (pick(&order[..nt], x), pick(&order[..nt], y));
    let (xv, yv) = (pick(&order[nt..], x), pick(&order[nt..], y));
    let checkpoints: Vec<usize> = if ctx.quick {
        vec![1, 10, 60]
    } else {
        vec![1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]
    };
    let mut gp_train = Vec::new();
    let mut gp_val = Vec::new();
    for &c in &checkpoints {
        let (t, v) = gp_at(&xt, &yt, &xv, &yv, c)?;
        gp_train.push((c as f64, t));
        gp_val.push((c as f64, v));
    }
    curves.push(Curves {
        name: "SE-GP, full batch (Adam)".into(),
        train: gp_train,
        validation: gp_val,
    });
    curves.push(gp_minibatch_curves(&xt, &yt, &xv, &yv, 64, &checkpoints)?);
    Ok(curves)
}

/// The table rows, the figure (saved as `name`), the CSV rows and the
/// overfitting verdicts of one data set's curves.
struct Summary {
    rows: Vec<Vec<String>>,
    verdicts: Vec<String>,
}

fn summarise(curves: &[Curves], system: &str, name: &str, out: &OutDir, csv: &mut Vec<Vec<String>>) -> Result<Summary> {
    let mut rows = Vec::new();
    let mut panels = Vec::new();
    let mut verdicts = Vec::new();
    for c in curves {
        for (t, v) in c.train.iter().zip(&c.validation) {
            csv.push(vec![
                system.into(),
                c.name.clone(),
                t.0.to_string(),
                t.1.to_string(),
                v.1.to_string(),
            ]);
        }
        let last_t = c.train.last().map_or(f64::NAN, |p| p.1);
        let last_v = c.validation.last().map_or(f64::NAN, |p| p.1);
        let best_v = c.validation.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let best_at = c.validation.iter().find(|p| p.1 == best_v).map_or(f64::NAN, |p| p.0);
        verdicts.push(format!(
            "{} {}",
            c.name,
            if last_v > best_v + 0.1 {
                "overfits"
            } else {
                "does not overfit"
            }
        ));
        rows.push(vec![
            system.into(),
            c.name.clone(),
            format!("{last_t:.3}"),
            format!("{last_v:.3}"),
            format!("{best_v:.3} (epoch {best_at:.0})"),
            if last_v > best_v + 0.1 {
                "yes: validation loss rises after its minimum"
            } else {
                "no"
            }
            .into(),
        ]);
        panels.push(Panel::Line(LinePlot {
            title: c.name.clone(),
            x_label: "epoch (GP: iteration)".into(),
            y_label: "loss".into(),
            series: vec![
                Series::line("train", c.train.clone(), 0),
                Series::line("validation", c.validation.clone(), 1).with_style(if c.validation.len() < 20 {
                    Style::LinePoints
                } else {
                    Style::Line
                }),
            ],
            ..LinePlot::default()
        }));
    }
    Figure {
        panels,
        cols: 3,
        size: (1200, 700),
    }
    .save(&out.path(name))?;
    Ok(Summary { rows, verdicts })
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let epochs = if ctx.quick { 60 } else { 1000 };
    let mut csv = Vec::new();
    // Mountain car: 5 random 80-step trials (400 transitions).
    let mut env = MountainCar::new();
    let trials: Vec<_> = (0..5)
        .map(|k| random_rollout(&mut env, 80, 500 + k).context("a training trial"))
        .collect::<Result<_>>()?;
    let set = training_pairs(&trials).context("training pairs")?;
    let (x, y) = (to_mat(&set.inputs), to_mat(&set.targets));
    let mc = summarise(&all_curves(ctx, &x, &y)?, "mountain car", "loss_curves", out, &mut csv)?;
    // Swimmer (Figure 4-28): 5 random 100-step rollouts (500 transitions,
    // 10 inputs, 8 outputs).
    let mut env = envs::EnvConfig {
        system: envs::SystemConfig::Swimmer(envs::SwimmerConfig::default()),
        disturbances: envs::Disturbances::default(),
    }
    .build()
    .context("building the swimmer")?;
    let steps = if ctx.quick { 20 } else { 100 };
    let trials: Vec<_> = (0..5)
        .map(|k| random_rollout(env.as_mut(), steps, 600 + k).context("a swimmer trial"))
        .collect::<Result<_>>()?;
    let set = training_pairs(&trials).context("swimmer training pairs")?;
    let (x, y) = (to_mat(&set.inputs), to_mat(&set.targets));
    let sw = summarise(
        &all_curves(ctx, &x, &y)?,
        "swimmer",
        "loss_curves_swimmer",
        out,
        &mut csv,
    )?;
    out.csv(
        "loss_curves.csv",
        &["system", "model", "epoch", "train_loss", "validation_loss"],
        &csv,
    )?;
    let rows: Vec<Vec<String>> = mc.rows.into_iter().chain(sw.rows).collect();
    let verdicts = mc.verdicts;
    let mut body = table(
        &[
            "system",
            "model",
            "final training loss",
            "final validation loss",
            "best validation loss",
            "overfits",
        ],
        &rows,
    );
    body.push_str(&figure(
        "mountain car: training and validation loss (Figure 4-27)",
        "loss_curves.png",
    ));
    body.push_str(&figure(
        "swimmer: training and validation loss (Figure 4-28)",
        "loss_curves_swimmer.png",
    ));
    body.push_str(&format!(
        "The thesis shows these curves without numbers. On the mountain car it finds the DKL \
         without batch norm overfitting in full batch (the validation loss oscillates while the \
         training loss falls), partly mitigated by mini-batching, batch norm removing it (and \
         allowing the larger learning rate), and the regular GP not overfitting. Ours, by the test \
         of the \"overfits\" column (final validation loss more than 0.1 above its minimum): {}. \
         Losses are per point and summed over the two outputs; {epochs} epochs of 320 training \
         points (5 mini-batch steps or 1 full-batch step per epoch). The GPs are trained by \
         maximum likelihood on standardised data, like the DKL: in full batch by Adam for as many \
         iterations as the x axis says; with mini-batching (the thesis's \"GP with mini-batching\") \
         by one Adam step per batch of 64 on that batch's own exact marginal likelihood, the \
         training loss being the whole training set's under the current hyperparameters. On the swimmer (Figure 4-28) the \
         thesis finds that mini-batching and batch norm together are needed against overfitting \
         and that the regular GP overfits too; ours: {}. Swimmer losses are summed over its 8 \
         outputs ({} random transitions, 10 inputs).\n",
        verdicts.join("; "),
        sw.verdicts.join("; "),
        x.nrows()
    ));
    Ok(Section {
        id: "loss-curves".into(),
        title: "Loss curves of the dynamics models".into(),
        thesis: "Figures 4-27, 4-28".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: vec!["loss_curves.png".into(), "loss_curves_swimmer.png".into()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standardised_columns_have_zero_mean_and_unit_sd() {
        let m = Mat::from_fn(50, 2, |i, j| (i as f64).powi(j as i32 + 1) * 0.1 + j as f64);
        let s = standardised(&m, &m);
        for j in 0..2 {
            let mean = (0..50).map(|i| s[(i, j)]).sum::<f64>() / 50.0;
            let var = (0..50).map(|i| (s[(i, j)] - mean).powi(2)).sum::<f64>() / 49.0;
            assert!(
                mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-12,
                "column {j}: {mean} {var}"
            );
        }
    }

    #[test]
    fn mini_batch_training_lowers_both_losses_of_a_smooth_function() {
        let mut r = Xoshiro256PlusPlus::seed_from_u64(5);
        let x = Mat::from_fn(160, 2, |_, _| r.random_range(-2.0f64..2.0));
        let y = Mat::from_fn(160, 1, |i, _| {
            (x[(i, 0)]).sin() + 0.5 * x[(i, 1)] + 0.01 * r.random_range(-1.0..1.0)
        });
        let pick = |m: &Mat<f64>, lo: usize, hi: usize| Mat::from_fn(hi - lo, m.ncols(), |i, j| m[(lo + i, j)]);
        let c = gp_minibatch_curves(
            &pick(&x, 0, 128),
            &pick(&y, 0, 128),
            &pick(&x, 128, 160),
            &pick(&y, 128, 160),
            32,
            &[1, 40],
        )
        .unwrap();
        assert_eq!(c.train.len(), 2);
        assert!(c.train[1].1 < c.train[0].1 - 0.5, "{:?}", c.train);
        assert!(c.validation[1].1 < c.validation[0].1 - 0.5, "{:?}", c.validation);
    }
}
