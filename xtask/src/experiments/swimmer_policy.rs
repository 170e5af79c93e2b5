//! Thesis Figure 4-17 (section 4-4): DKL-PILCO learning to swim, and the
//! multi-step prediction of the policy it learns against the system.
//!
//! Each seed runs the shipped `configs/swimmer_dkl.toml` (the native
//! MuJoCo-faithful swimmer, one random trial and four learned trials of 100
//! decisions, planning horizon 30). Then:
//!
//! - the final policy runs for [`EVAL_EPISODES`] episodes of one trial's
//!   length and of Gymnasium's full episode (1000 steps), from the reset;
//! - the share of those steps at which a hinge is at its limit (within
//!   [`LIMIT_MARGIN`] of +-100 degrees): the thesis's failed policy drove
//!   the rotors to -1.5 and 1 rad, where the swimmer locks;
//! - Figure 4-17: the final policy's prediction under the model it was
//!   optimised with (the unscented transform, `pilco::Learner::predict`),
//!   with its 95% band, against the mean of real rollouts over the horizon
//!   (seed 0), and the hinge angles of full episodes against their limits.
//!
//! A hand-made travelling wave (module `gait`) is the yardstick for the
//! returns. Runs are kept in `<out>/_runs/swimmer_dkl_<seed>.json` and
//! reused when the config is identical (the loop is deterministic given
//! its config).

use ad_core::optim::Control;
use anyhow::{Context, Result, anyhow};
use envs::derive_seed;
use envs::swimmer::model::HINGE_RANGE;
use pilco::{IterationMetrics, Learner, OptimizerConfig, PredictedTrajectory, RunConfig};
use policies::AnyPolicy;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Ctx;
use super::gait::Gait;
use super::runs::{
    CachedPrediction, features_of, policy_rollouts, prediction_from_file, prediction_to_file, read_json, seed_bar,
    shrink, write_json,
};
use super::swimmer_prediction::{PredictionPanels, mean_observations, prediction_panels};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

/// The shipped config every seed runs.
const CONFIG: &str = "configs/swimmer_dkl.toml";

/// Evaluation episodes of the final policy per seed and length.
const EVAL_EPISODES: usize = 10;

/// Gymnasium's episode of `Swimmer-v5`, in steps (one decision each).
const FULL_EPISODE: usize = 1000;

/// A hinge within this many radians of its limit counts as at the limit.
const LIMIT_MARGIN: f64 = 0.05;

/// The hinge angles among the observations (`theta_1`, `theta_2`).
const HINGES: [usize; 2] = [1, 2];

/// One seed's learning run, as kept on file.
#[derive(Serialize, Deserialize)]
struct SwimRun {
    config_toml: String,
    metrics: Vec<IterationMetrics>,
    /// The final policy (JSON).
    policy: String,
    /// The final policy predicted under the model it was optimised with.
    predicted: CachedPrediction,
    seconds: f64,
}

/// One seed's learning run.
struct Outcome {
    seed: u64,
    metrics: Vec<IterationMetrics>,
    policy: AnyPolicy,
    predicted: PredictedTrajectory,
    seconds: f64,
}

/// The config of seed `seed` (smaller under `--quick`).
fn config(ctx: &Ctx, seed: u64) -> Result<RunConfig> {
    let path = ctx.root.join(CONFIG);
    let mut c = RunConfig::from_file(&path).with_context(|| format!("loading {}", path.display()))?;
    c.seed = seed;
    if ctx.quick {
        shrink(&mut c);
        c.task.iterations = 1;
        c.task.random_rollout_steps = 30;
        c.task.episode_steps = 30;
        c.planning.horizon = Some(8);
        if let OptimizerConfig::Adam(a) = &mut c.planning.optimiser {
            a.max_iters = a.max_iters.min(10);
        }
    }
    Ok(c)
}

fn cache_path(ctx: &Ctx, seed: u64) -> std::path::PathBuf {
    let q = if ctx.quick { "_quick" } else { "" };
    ctx.out_root.join("_runs").join(format!("swimmer_dkl_{seed}{q}.json"))
}

/// The run of `config` from file, if one with the identical config is
/// there.
fn load(ctx: &Ctx, config: &RunConfig) -> Option<Outcome> {
    let r: SwimRun = read_json(&cache_path(ctx, config.seed))?;
    if r.config_toml != config.to_toml().ok()? {
        return None;
    }
    Some(Outcome {
        seed: config.seed,
        metrics: r.metrics,
        policy: AnyPolicy::from_json(&r.policy).ok()?,
        predicted: prediction_from_file(r.predicted),
        seconds: r.seconds,
    })
}

fn save(ctx: &Ctx, config: &RunConfig, o: &Outcome) -> Result<()> {
    let r = SwimRun {
        config_toml: config.to_toml().context("config as TOML")?,
        metrics: o.metrics.clone(),
        policy: o.policy.to_json().map_err(|e| anyhow!("policy as JSON: {e}"))?,
        predicted: prediction_to_file(&o.predicted),
        seconds: o.seconds,
    };
    write_json(&cache_path(ctx, o.seed), &r)
}

/// Runs `config` to the end.
fn learn(config: &RunConfig) -> Result<Outcome> {
    let t0 = std::time::Instant::now();
    let seed = config.seed;
    let mut learner =
        Learner::new(config.clone(), None).with_context(|| format!("swimmer seed {seed}: the learner"))?;
    while !learner.finished() {
        learner
            .iteration(&mut |_| Control::Continue)
            .with_context(|| format!("swimmer seed {seed}: a learning iteration"))?;
    }
    let model = learner
        .model()
        .cloned()
        .with_context(|| format!("swimmer seed {seed}: no model was trained"))?;
    let predicted = learner
        .predict(&model)
        .with_context(|| format!("swimmer seed {seed}: predicting the final policy"))?;
    Ok(Outcome {
        seed,
        metrics: learner.metrics().to_vec(),
        policy: learner.policy().clone(),
        predicted,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The runs of seeds `0..ctx.seeds`, reused from file where possible.
fn outcomes(ctx: &Ctx) -> Result<Vec<Outcome>> {
    let configs: Vec<RunConfig> = (0..ctx.seeds as u64).map(|s| config(ctx, s)).collect::<Result<_>>()?;
    let mut done = Vec::new();
    let mut missing = Vec::new();
    for c in configs {
        match load(ctx, &c).filter(|_| !ctx.fresh) {
            Some(o) => {
                ctx.reused.lock().expect("reuse log").push(o.seconds);
                done.push(o);
            }
            None => missing.push(c),
        }
    }
    if !missing.is_empty() {
        let bar = seed_bar(missing.len(), "DKL-PILCO on the swimmer".into())?;
        let fresh: Vec<(RunConfig, Result<Outcome>)> = missing
            .into_par_iter()
            .map(|c| {
                let o = learn(&c);
                bar.inc(1);
                (c, o)
            })
            .collect();
        bar.finish_and_clear();
        for (c, o) in fresh {
            let o = o?;
            save(ctx, &c, &o)?;
            done.push(o);
        }
    }
    done.sort_by_key(|o| o.seed);
    Ok(done)
}

/// Episodes of the final policy (or of any `act`) and what they show.
struct Episodes {
    trajectories: Vec<envs::Trajectory>,
}

impl Episodes {
    fn returns(&self) -> Vec<f64> {
        self.trajectories.iter().map(envs::Trajectory::total_reward).collect()
    }

    /// Share of all steps at which a hinge is within [`LIMIT_MARGIN`] of
    /// its limit.
    fn at_limit(&self) -> f64 {
        let (mut at, mut all) = (0usize, 0usize);
        for t in &self.trajectories {
            for o in &t.observations {
                all += 1;
                at += usize::from(HINGES.iter().any(|&h| o[h].abs() >= HINGE_RANGE[1] - LIMIT_MARGIN));
            }
        }
        at as f64 / all.max(1) as f64
    }
}

/// `episodes` episodes of `steps` decisions of `policy` from the reset.
fn episodes(config: &RunConfig, policy: &AnyPolicy, episodes: usize, steps: usize) -> Result<Episodes> {
    let mut env = config.env.build().context("building the swimmer")?;
    let features = features_of(config);
    let trajectories = policy_rollouts(
        env.as_mut(),
        policy,
        &features,
        episodes,
        steps,
        |e| derive_seed(config.seed, 900_000 + e as u64),
        &format!("seed {}: evaluation episode", config.seed),
    )?;
    Ok(Episodes { trajectories })
}

/// `episodes` rollouts of the travelling wave of `steps` steps.
fn wave_episodes(config: &RunConfig, wave: &Gait, episodes: usize, steps: usize) -> Result<Episodes> {
    let mut env = config.env.build().context("building the swimmer")?;
    let trajectories = (0..episodes)
        .map(|e| wave.rollout(env.as_mut(), steps, derive_seed(55, e as u64)))
        .collect::<Result<_>>()?;
    Ok(Episodes { trajectories })
}

/// Ours beside the thesis's failed policy: the mean full-episode return of
/// the final policies, the wave's, and the share of steps at a hinge limit.
fn verdict(ours: f64, wave: f64, at_limit: f64) -> String {
    let locked = format!("a hinge is at its limit in {:.0}% of their steps", 100.0 * at_limit);
    if ours < wave {
        format!(
            "Here too DKL-PILCO does not learn to swim: its final policies return {ours:.1} over the \
             full episode against the open-loop wave's {wave:.1}, and {locked}."
        )
    } else {
        format!(
            "Here DKL-PILCO's final policies swim at least as far as the open-loop wave ({ours:.1} \
             against {wave:.1} over the full episode); {locked}."
        )
    }
}

/// The hinge angles at the last compared step, predicted against the
/// system's mean.
fn hinge_ends(pred: &PredictedTrajectory, real_mean: &[Vec<f64>], steps: usize) -> String {
    let Some(t) = steps.checked_sub(1) else {
        return "nothing to compare".into();
    };
    let angles = |o: &[f64]| {
        HINGES
            .iter()
            .map(|&h| format!("{:.2}", o[h]))
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        "at step {t} the prediction has the hinges at ({}) rad, the system's mean at ({}) rad",
        angles(&pred.means[t]),
        angles(&real_mean[t])
    )
}

/// `m +- s` of `xs`.
fn spread(xs: &[f64]) -> String {
    let (m, s) = mean_sd(xs);
    format!("{m:.1} +- {s:.1}")
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let runs = outcomes(ctx)?;
    let first = runs.first().context("no seeds")?;
    let base = config(ctx, first.seed)?;
    let trial = base.task.episode_steps;
    let full = if ctx.quick { 200 } else { FULL_EPISODE };
    let eval_episodes = if ctx.quick { 2 } else { EVAL_EPISODES };

    // The yardstick: the fastest travelling wave of a small grid.
    let mut env = base.env.build().context("building the swimmer")?;
    let (wave, _) = Gait::fastest(env.as_mut(), trial)?;
    let wave_trial = wave_episodes(&base, &wave, eval_episodes, trial)?;
    let wave_full = wave_episodes(&base, &wave, eval_episodes, full)?;

    let evaluated: Vec<(Episodes, Episodes)> = runs
        .par_iter()
        .map(|o| {
            // The seed's config: the base with its seed (not read again).
            let c = RunConfig {
                seed: o.seed,
                ..base.clone()
            };
            Ok((
                episodes(&c, &o.policy, eval_episodes, trial)?,
                episodes(&c, &o.policy, eval_episodes, full)?,
            ))
        })
        .collect::<Result<_>>()?;

    let mut rows = Vec::new();
    let mut csv = Vec::new();
    let (mut trial_means, mut full_means, mut limit_shares) = (Vec::new(), Vec::new(), Vec::new());
    for (o, (short, long)) in runs.iter().zip(&evaluated) {
        let per_iteration: Vec<String> = o.metrics.iter().map(|m| format!("{:.1}", m.real_return)).collect();
        let (tm, _) = mean_sd(&short.returns());
        let (fm, _) = mean_sd(&long.returns());
        let share = long.at_limit();
        trial_means.push(tm);
        full_means.push(fm);
        limit_shares.push(share);
        let predicted = o.metrics.last().and_then(|m| m.predicted_return);
        rows.push(vec![
            o.seed.to_string(),
            per_iteration.join(", "),
            predicted.map_or("-".into(), |p| format!("{p:.1}")),
            format!("{tm:.1}"),
            format!("{fm:.1}"),
            format!("{:.0}%", 100.0 * share),
        ]);
        csv.push(vec![
            o.seed.to_string(),
            per_iteration.join(" "),
            predicted.map_or(String::new(), |p| p.to_string()),
            tm.to_string(),
            fm.to_string(),
            share.to_string(),
        ]);
    }
    rows.push(vec![
        "mean +- sd".into(),
        String::new(),
        String::new(),
        spread(&trial_means),
        spread(&full_means),
        format!("{:.0}%", 100.0 * mean_sd(&limit_shares).0),
    ]);
    rows.push(vec![
        "travelling wave".into(),
        String::new(),
        String::new(),
        spread(&wave_trial.returns()),
        spread(&wave_full.returns()),
        format!("{:.0}%", 100.0 * wave_full.at_limit()),
    ]);
    out.csv(
        "swimmer_policy.csv",
        &[
            "seed",
            "return_per_iteration",
            "predicted_return",
            "trial_return",
            "full_episode_return",
            "share_at_hinge_limit",
        ],
        &csv,
    )?;

    // Figure 4-17: seed 0's prediction against its real rollouts.
    let mut env = base.env.build().context("building the swimmer")?;
    let features = features_of(&base);
    let real = policy_rollouts(
        env.as_mut(),
        &first.policy,
        &features,
        eval_episodes.max(10),
        base.horizon(),
        |k| derive_seed(99, k as u64),
        "a rollout of the final policy",
    )?;
    let real_mean = mean_observations(&real);
    let PredictionPanels {
        panels,
        steps,
        inside,
        abs_err,
    } = prediction_panels(&first.predicted, &real_mean, 0);
    Figure {
        panels,
        cols: 4,
        size: (1200, 550),
    }
    .save(&out.path("prediction"))?;
    // The step at which the system's mean first has a hinge at its limit.
    let locked = real_mean
        .iter()
        .position(|o| HINGES.iter().any(|&h| o[h].abs() >= HINGE_RANGE[1] - LIMIT_MARGIN));

    // The hinges over full episodes of seed 0's policy.
    let (_, long0) = evaluated.first().context("no evaluation")?;
    let mut hinge_panels = Vec::new();
    for (k, &h) in HINGES.iter().enumerate() {
        let mut series: Vec<Series> = long0
            .trajectories
            .iter()
            .take(3)
            .enumerate()
            .map(|(e, t)| {
                Series::line(
                    format!("episode {e}"),
                    t.observations
                        .iter()
                        .enumerate()
                        .map(|(s, o)| (s as f64, o[h]))
                        .collect(),
                    e,
                )
            })
            .collect();
        let len = long0.trajectories.first().map_or(0, |t| t.observations.len()) as f64;
        for limit in HINGE_RANGE {
            series.push(
                Series::line(
                    if limit > 0.0 { "hinge limit" } else { "" },
                    vec![(0.0, limit), (len, limit)],
                    7,
                )
                .with_style(Style::Dashed),
            );
        }
        hinge_panels.push(Panel::Line(LinePlot {
            title: format!("theta_{} over full episodes (seed 0's final policy)", k + 1),
            x_label: "step".into(),
            y_label: "angle (rad)".into(),
            series,
            ..LinePlot::default()
        }));
    }
    Figure::grid(hinge_panels, 2).save(&out.path("hinges"))?;

    let mut body = table(
        &[
            "seed",
            "environment return of each trial (random first)",
            "predicted return of the final policy",
            &format!("final policy, {trial}-step return (mean of {eval_episodes})"),
            &format!("final policy, {full}-step return (mean of {eval_episodes})"),
            "share of the full episodes' steps with a hinge at its limit",
        ],
        &rows,
    );
    body.push_str(&figure(
        "seed 0: the final policy's prediction under the model it was optimised with, 95% band, \
         against the mean of real rollouts (Figure 4-17)",
        "prediction.png",
    ));
    body.push_str(&figure(
        "seed 0: the hinge angles over full episodes of the final policy",
        "hinges.png",
    ));
    let (wt, _) = mean_sd(&wave_trial.returns());
    let (wf, _) = mean_sd(&wave_full.returns());
    let (tm, _) = mean_sd(&trial_means);
    let (fm, _) = mean_sd(&full_means);
    let (lm, _) = mean_sd(&limit_shares);
    let mut notes = vec![
        format!(
            "Over {} seeds the final policies return {tm:.1} in a {trial}-step trial (the travelling \
             wave: {wt:.1}) and {fm:.1} over Gymnasium's {full}-step episode (the wave: {wf:.1}); a \
             hinge is at its limit in {:.0}% of the full episodes' steps (the wave: {:.0}%).",
            runs.len(),
            100.0 * lm,
            100.0 * wave_full.at_limit()
        ),
        format!(
            "Seed 0's prediction over the {} decisions of the planning horizon: {:.0}% of the system's \
             means inside the 95% band, mean absolute gap {abs_err:.3}; {}; {}.",
            steps.saturating_sub(1),
            100.0 * inside,
            match locked {
                Some(t) => format!("the system's mean has a hinge at its limit from step {t} on"),
                None => "no hinge reaches its limit within the horizon".into(),
            },
            hinge_ends(&first.predicted, &real_mean, steps)
        ),
    ];
    notes.push(format!(
        "The thesis (Figure 4-17): neither DKL-PILCO nor PILCO learned to swim; the first rotor's \
         angle approached -1.5 rad and the second's 1 rad, and at those angles the swimmer locked \
         up. It reports no returns, so the comparison is of the behaviour. {}",
        verdict(fm, wf, lm)
    ));
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(&format!(
        "\nSetup: `{CONFIG}` per seed (reward: forward velocity minus Gaussian penalties at +-95 \
         degrees on both hinges; {} learned trials of {trial} decisions after one random one; \
         horizon {}), the final policy run {eval_episodes} times from the reset per length; hinge \
         limits +-100 degrees, 'at the limit' within {LIMIT_MARGIN} rad. The travelling wave is the \
         fastest of a small grid of open-loop sine gaits (`swimmer-prediction` clones it).\n",
        base.task.iterations,
        base.horizon()
    ));
    Ok(Section {
        id: "swimmer-policy".into(),
        title: "Swimmer: learning a policy".into(),
        thesis: "Figure 4-17".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: vec!["prediction.png".into(), "hinges.png".into()],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trajectory(angles: &[(f64, f64)]) -> envs::Trajectory {
        envs::Trajectory {
            observations: angles
                .iter()
                .map(|&(a, b)| vec![0.0, a, b, 0.0, 0.0, 0.0, 0.0, 0.0])
                .collect(),
            states: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: false,
            truncated: false,
        }
    }

    #[test]
    fn a_step_is_at_the_limit_when_either_hinge_is_within_the_margin() {
        let limit = HINGE_RANGE[1];
        let e = Episodes {
            trajectories: vec![
                trajectory(&[(0.0, 0.0), (limit - 0.01, 0.0)]),
                trajectory(&[(0.0, -limit), (limit - 0.2, 0.3)]),
            ],
        };
        assert_eq!(e.at_limit(), 0.5);
        assert_eq!(Episodes { trajectories: vec![] }.at_limit(), 0.0);
    }

    #[test]
    fn the_verdict_follows_the_numbers() {
        assert!(
            verdict(16.7, 134.4, 0.93).contains("does not learn to swim") && verdict(16.7, 134.4, 0.93).contains("93%")
        );
        assert!(verdict(150.0, 134.4, 0.1).contains("at least as far"));
    }
}
