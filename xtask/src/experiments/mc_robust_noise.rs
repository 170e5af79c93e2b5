//! Thesis Figures 4-9 and 4-10: the reward on mountain car against the
//! level `sigma = 0.1 .. 1.0` of uniform noise `U[-sigma, sigma]` added to
//! the action (Figure 4-9) or to the observation (Figure 4-10), from both
//! start ranges, for the policies learned from `U[-0.1, 0.1]` (as in the
//! thesis's section 4-2-1), beside a random-action baseline; and Figure
//! 4-11, single episodes of seed 0's policies, nominal and disturbed.

use anyhow::{Context, Result};
use envs::{StateRange, derive_seed};
use pilco::DynamicsModel;
use rayon::prelude::*;

use super::Ctx;
use super::runs::{EVAL_DECISIONS, Method, Noise, Start, base_config, evaluate, par_returns, runs, trajectories};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

/// The noise levels (0 is the undisturbed reference).
fn levels(quick: bool) -> Vec<f64> {
    if quick {
        vec![0.0, 0.5, 1.0]
    } else {
        (0..=10).map(|k| k as f64 / 10.0).collect()
    }
}

/// Mean return of random-action episodes from `start` (the baseline).
fn random_baseline(ctx: &Ctx, start: Start, episodes: usize) -> Result<(f64, f64)> {
    let config = base_config(ctx, Method::Dkl).map_err(anyhow::Error::msg)?;
    let mut c = config.env.clone();
    let (lo, hi) = start.range();
    c.disturbances.initial_state = Some(StateRange {
        low: vec![lo, 0.0],
        high: vec![hi, 0.0],
    });
    let mut env = c.build().context("building the baseline environment")?;
    let rets: Vec<f64> = (0..episodes)
        .map(|e| {
            envs::random_rollout(env.as_mut(), EVAL_DECISIONS, derive_seed(4242, e as u64))
                .map(|t| t.total_reward())
                .context("random baseline episode")
        })
        .collect::<Result<_>>()?;
    Ok(mean_sd(&rets))
}

/// What a curve disturbs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NoiseKind {
    /// Each action the policy gives.
    Action,
    /// Each observation, both coordinates (the thesis's (4-3) as stated).
    Observation,
    /// Each observation's position only: a reading of (4-3) under which
    /// the velocity the policy sees stays clean.
    Position,
}

impl NoiseKind {
    const ALL: [NoiseKind; 3] = [NoiseKind::Action, NoiseKind::Observation, NoiseKind::Position];

    /// The disturbance of level `sigma`.
    fn noise(self, sigma: f64) -> Noise {
        match self {
            NoiseKind::Action => Noise {
                action: sigma,
                ..Noise::default()
            },
            NoiseKind::Observation => Noise {
                observation: sigma,
                ..Noise::default()
            },
            NoiseKind::Position => Noise {
                observation: sigma,
                observation_weights: Some([1.0, 0.0]),
                ..Noise::default()
            },
        }
    }

    /// Its name in the CSV.
    fn id(self) -> &'static str {
        match self {
            NoiseKind::Action => "action",
            NoiseKind::Observation => "observation",
            NoiseKind::Position => "position",
        }
    }

    /// Its panel title.
    fn label(self) -> &'static str {
        match self {
            NoiseKind::Action => "action noise",
            NoiseKind::Observation => "observation noise",
            NoiseKind::Position => "observation noise on the position only",
        }
    }

    /// What it disturbs, for tables and sentences.
    fn noise_on(self) -> &'static str {
        match self {
            NoiseKind::Action => "action",
            NoiseKind::Observation => "observation",
            NoiseKind::Position => "observation, position only",
        }
    }
}

/// A seed, its episodes short of the goal and all its episodes.
type Shortfall = (u64, usize, usize);

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let per_seed = if ctx.quick { 2 } else { 20 };
    let sigmas = levels(ctx.quick);
    let mut csv = Vec::new();
    // One row per seed and level: which policies a mean hides.
    let mut per_seed_csv = Vec::new();
    // Per DKL-PILCO position-noise curve (the policy alone): the seeds with
    // episodes short of the goal at some level, and how many.
    let mut short_of_goal: Vec<(Start, Vec<Shortfall>)> = Vec::new();
    let mut panels = Vec::new();
    let mut notes = Vec::new();
    let mut summary = Vec::new();
    let methods: Vec<(Method, _)> = [Method::Dkl, Method::Pilco]
        .into_iter()
        .map(|m| runs(ctx, m, Start::Centre).map(|r| (m, r)))
        .collect::<Result<_>>()?;
    // The observation filter's models: each run's model kind retrained on
    // all of its trials.
    let filter_models: Vec<Vec<DynamicsModel>> = methods
        .iter()
        .map(|(_, rs)| match rs {
            Ok(rs) => rs
                .par_iter()
                .map(|r| r.model_of_all_trials())
                .collect::<Result<Vec<_>>>(),
            Err(_) => Ok(Vec::new()),
        })
        .collect::<Result<_>>()?;
    for kind in NoiseKind::ALL {
        let label = kind.label();
        for start in [Start::Centre, Start::Valley] {
            let mut series = Vec::new();
            // Observation noise also with the policy acting on the filtered
            // state.
            let variants: &[bool] = if kind == NoiseKind::Action {
                &[false]
            } else {
                &[false, true]
            };
            for ((method, rs), models) in methods
                .iter()
                .zip(&filter_models)
                .flat_map(|(m, f)| variants.iter().map(move |&v| (m, if v { Some(f) } else { None })))
            {
                let rs = match rs {
                    Err(why) => {
                        notes.push(format!("{}: not run, {why}.", method.name()));
                        continue;
                    }
                    Ok(rs) => rs,
                };
                let name = match models {
                    Some(_) => format!("{}, filtered", method.name()),
                    None => method.name().to_string(),
                };
                let colour = method.colour() + if models.is_some() { 2 } else { 0 };
                let jobs: Vec<(usize, f64)> = (0..rs.len())
                    .flat_map(|i| sigmas.iter().map(move |&s| (i, s)))
                    .collect();
                let results = par_returns(&jobs, |&(i, s)| {
                    let noise = kind.noise(s);
                    let r = &rs[i];
                    evaluate(
                        &r.config,
                        r.policy(),
                        start,
                        noise,
                        per_seed,
                        r.seed,
                        models.map(|m| &m[i]),
                    )
                })?;
                for (&(i, s), eps) in jobs.iter().zip(&results) {
                    let rets: Vec<f64> = eps.iter().map(|e| e.ret).collect();
                    per_seed_csv.push(vec![
                        name.clone(),
                        kind.id().into(),
                        start.label().replace(", ", ";"),
                        format!("{s:.1}"),
                        rs[i].seed.to_string(),
                        format!("{:.4}", mean_sd(&rets).0),
                        eps.iter().filter(|e| e.success).count().to_string(),
                        eps.len().to_string(),
                    ]);
                }
                if *method == Method::Dkl && kind == NoiseKind::Position && models.is_none() {
                    let seeds = (0..rs.len())
                        .filter_map(|i| {
                            let eps = jobs
                                .iter()
                                .zip(&results)
                                .filter(|((j, _), _)| *j == i)
                                .flat_map(|(_, e)| e);
                            let (short, all) = eps.fold((0, 0), |(f, n), e| (f + usize::from(!e.success), n + 1));
                            (short > 0).then_some((rs[i].seed, short, all))
                        })
                        .collect();
                    short_of_goal.push((start, seeds));
                }
                let mut curve = Vec::new();
                for &s in &sigmas {
                    let rets: Vec<f64> = jobs
                        .iter()
                        .zip(&results)
                        .filter(|((_, sj), _)| *sj == s)
                        .flat_map(|(_, eps)| eps.iter().map(|e| e.ret))
                        .collect();
                    let (m, sd) = mean_sd(&rets);
                    csv.push(vec![
                        name.clone(),
                        kind.id().into(),
                        start.label().replace(", ", ";"),
                        format!("{s:.1}"),
                        format!("{m:.4}"),
                        format!("{sd:.4}"),
                        rets.len().to_string(),
                    ]);
                    curve.push((s, m, sd));
                }
                summary.push((*method, models.is_some(), name.clone(), kind, start, curve.clone()));
                series.push(
                    Series::line(&name, curve.iter().map(|c| (c.0, c.1)).collect(), colour)
                        .with_style(Style::LinePoints)
                        .with_band(curve.iter().map(|c| (c.0, c.1 - c.2, c.1 + c.2)).collect()),
                );
            }
            let (bm, _) = random_baseline(ctx, start, if ctx.quick { 5 } else { 50 })?;
            series.push(Series::line("random actions", vec![(0.0, bm), (1.0, bm)], 7).with_style(Style::Dashed));
            panels.push(Panel::Line(LinePlot {
                title: format!("{label}, start {}", start.label()),
                x_label: "sigma".into(),
                y_label: "episode reward".into(),
                series,
                ..LinePlot::default()
            }));
        }
    }
    out.csv(
        "noise.csv",
        &[
            "method",
            "noise",
            "start",
            "sigma",
            "reward_mean",
            "reward_sd",
            "episodes",
        ],
        &csv,
    )?;
    out.csv(
        "noise_per_seed.csv",
        &[
            "method",
            "noise",
            "start",
            "sigma",
            "seed",
            "reward_mean",
            "at_goal",
            "episodes",
        ],
        &per_seed_csv,
    )?;
    Figure {
        panels,
        cols: 2,
        size: (1000, 1050),
    }
    .save(&out.path("reward_vs_noise"))?;
    // Figure 4-11: one episode of seed 0's policy per case (nominal, action
    // noise, observation noise at sigma = 0.5), from the centre start it was
    // trained for; the true position, not the noisy observation.
    const SHOWN_SIGMA: f64 = 0.5;
    let cases = [
        ("nominal", Noise::default()),
        (
            "action noise 0.5",
            Noise {
                action: SHOWN_SIGMA,
                ..Noise::default()
            },
        ),
        (
            "observation noise 0.5",
            Noise {
                observation: SHOWN_SIGMA,
                ..Noise::default()
            },
        ),
    ];
    let mut traj_panels = Vec::new();
    let mut traj_rows = Vec::new();
    for (method, rs) in &methods {
        let Some(r) = rs.as_ref().ok().and_then(|rs| rs.first()) else {
            continue;
        };
        let mut series = Vec::new();
        for (k, (label, noise)) in cases.iter().enumerate() {
            let t = trajectories(&r.config, r.policy(), Start::Centre, *noise, 1, r.seed, None)?
                .pop()
                .context("one episode")?;
            series.push(Series::line(
                *label,
                t.states.iter().enumerate().map(|(i, x)| (i as f64, x[0])).collect(),
                k,
            ));
            traj_rows.push(vec![
                method.name().into(),
                (*label).into(),
                format!("{:.1}", t.total_reward()),
                t.terminated.to_string(),
                t.actions.len().to_string(),
            ]);
        }
        traj_panels.push(Panel::Line(LinePlot {
            title: format!("{} (seed {}), start [-0.1, 0.1]", method.name(), r.seed),
            x_label: "decision".into(),
            y_label: "position".into(),
            series,
            ..LinePlot::default()
        }));
    }
    if !traj_panels.is_empty() {
        Figure {
            panels: traj_panels,
            cols: 2,
            size: (1000, 380),
        }
        .save(&out.path("trajectories_under_noise"))?;
    }
    // The largest sigma up to which each curve stays within 5 of its
    // undisturbed reward.
    let mut rows = Vec::new();
    for (_, _, name, kind, start, curve) in &summary {
        let base = curve[0].1;
        let robust_to = curve
            .iter()
            .take_while(|c| c.1 >= base - 5.0)
            .last()
            .map_or(0.0, |c| c.0);
        let at = |s: f64| curve.iter().find(|c| (c.0 - s).abs() < 1e-9).map_or(f64::NAN, |c| c.1);
        rows.push(vec![
            name.clone(),
            kind.noise_on().into(),
            start.label().into(),
            format!("{base:.1}"),
            format!("{:.1}", at(0.5)),
            format!("{:.1}", at(1.0)),
            format!("{robust_to:.1}"),
        ]);
    }
    notes.sort();
    notes.dedup();
    let mut body = table(
        &[
            "method",
            "noise on",
            "start",
            "reward at sigma = 0",
            "at 0.5",
            "at 1.0",
            "within 5 of sigma = 0 up to sigma",
        ],
        &rows,
    );
    body.push_str(&figure("reward against noise level", "reward_vs_noise.png"));
    if !traj_rows.is_empty() {
        body.push_str(&figure(
            "single episodes, nominal and disturbed (Figure 4-11)",
            "trajectories_under_noise.png",
        ));
        body.push_str(&table(
            &["method", "case", "reward", "reached the goal", "decisions"],
            &traj_rows,
        ));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    let thesis_dkl = "the thesis's DKL-PILCO loses reward only for action noise above 0.4 from the valley \
                      and for observation noise from 0.7 on";
    let ours: Vec<String> = summary
        .iter()
        .filter(|s| s.0 == Method::Dkl)
        .map(|(_, filtered, _, kind, start, curve)| {
            let base = curve[0].1;
            let to = curve
                .iter()
                .take_while(|c| c.1 >= base - 5.0)
                .last()
                .map_or(0.0, |c| c.0);
            format!(
                "{} noise from {}{}: within 5 of the undisturbed reward up to sigma = {to:.1}",
                kind.noise_on(),
                start.label(),
                if *filtered { ", filtered" } else { "" }
            )
        })
        .collect();
    for (start, seeds) in &short_of_goal {
        let which = if seeds.is_empty() {
            "none: every episode at every level reaches the goal".to_string()
        } else {
            seeds
                .iter()
                .map(|(seed, short, all)| format!("seed {seed} ({short} of its {all})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        body.push_str(&format!(
            "- DKL-PILCO, position-only noise from {}: the seeds whose episodes fall short of the goal at \
             some level (`noise_per_seed.csv` per level): {which}.\n",
            start.label()
        ));
    }
    body.push_str(&format!(
        "\nThe thesis gives these as figures only (no numbers): {thesis_dkl}. Ours (DKL-PILCO): {}. \
         Setup: {} seeds x {per_seed} full episodes per level; noise is uniform, applied to each \
         action the policy gives (held for the 5 system steps) or to each observation the policy \
         sees (both coordinates, so sigma = 1 swamps the velocity, whose range is 0.14), as the \
         thesis's (4-3) states it; the rows 'observation, position only' add it to the position \
         alone (`env.disturbances.observation_noise_weights = [1, 0]`), a reading under which the \
         velocity the policy sees stays clean. The policy reads every observation clipped to the \
         system's own box ([-1.2, 0.6] x [-0.07, 0.07], `pilco::run_policy_on`): a reading the noise \
         puts beyond it is taken as the nearest one the system can give (undisturbed readings never \
         lie beyond it). The filtered rows run the same policies acting on the state \
         estimated by a Kalman update of the model's one-step prediction (the run's model kind \
         retrained on all of its trials; noise variance (w sigma)^2 / 3 on a coordinate of weight w; \
         `pilco::BeliefFilter`, `pilco eval --filter`): the thesis has no filter, so these rows \
         measure our policies with a state estimator, not the policy alone.\n",
        ours.join("; "),
        ctx.seeds
    ));
    Ok(Section {
        id: "mc-robust-noise".into(),
        title: "Mountain car: robustness to action and observation noise".into(),
        thesis: "Figures 4-9, 4-10, 4-11".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: if traj_rows.is_empty() {
            vec!["reward_vs_noise.png".into()]
        } else {
            vec!["reward_vs_noise.png".into(), "trajectories_under_noise.png".into()]
        },
    })
}
