//! Thesis Table 4-4 and Figure 4-3: the environment's reward on mountain
//! car after each learning iteration (the policy of that iteration run for
//! 5 full Gymnasium episodes per seed, 200 decisions of 5 steps, truncated
//! at 999 steps), for DKL-PILCO and PILCO, and the final reward after 4
//! iterations over seeds x 5 episodes.

use anyhow::Result;

use super::Ctx;
use super::runs::{Episode, Method, Noise, Start, evaluate, par_returns, runs};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

/// The thesis's Table 4-4: mean and sd of the final reward.
fn thesis(method: Method) -> (f64, f64) {
    match method {
        Method::Dkl => (95.1, 0.72),
        Method::Pilco => (74.4, 39.6),
    }
}

/// Evaluation episodes per seed and iteration.
const EPISODES: usize = 5;

/// Evaluation episodes per seed of the final policy in the wider check (the
/// first [`EPISODES`] of them are the thesis protocol's own): five starts
/// per seed can miss a policy that fails from part of the start range.
const WIDE_EPISODES: usize = 100;

/// [`WIDE_EPISODES`] under `--quick`.
const WIDE_EPISODES_QUICK: usize = 20;

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let mut rows = Vec::new();
    let mut csv = Vec::new();
    let mut series = Vec::new();
    let mut notes = Vec::new();
    let mut wide_csv = Vec::new();
    let wide_episodes = if ctx.quick { WIDE_EPISODES_QUICK } else { WIDE_EPISODES };
    for method in [Method::Dkl, Method::Pilco] {
        let (tm, ts) = thesis(method);
        let rs = match runs(ctx, method, Start::Valley)? {
            Err(why) => {
                rows.push(vec![
                    method.name().into(),
                    format!("not run: PILCO config not available ({why})"),
                    "".into(),
                    "".into(),
                    "".into(),
                    format!("{tm} +- {ts}"),
                ]);
                notes.push(format!("{}: not run, {why}.", method.name()));
                continue;
            }
            Ok(rs) => rs,
        };
        // policies[k + 1] is the policy after learning iteration k (k = 0:
        // the random trial, which leaves the initial policy unchanged).
        let iterations = rs[0].policies.len() - 2;
        // (run, iteration) jobs.
        let jobs: Vec<(usize, usize)> = (0..rs.len())
            .flat_map(|i| (0..=iterations).map(move |k| (i, k)))
            .collect();
        let results = par_returns(&jobs, |&(i, k)| {
            let r = &rs[i];
            evaluate(
                &r.config,
                &r.policies[k + 1],
                Start::Valley,
                Noise::default(),
                EPISODES,
                r.seed,
                None,
            )
        })?;
        let mut per_iter: Vec<Vec<f64>> = vec![Vec::new(); iterations + 1];
        let mut seed_means_final = Vec::new();
        let mut successes_final = 0;
        for (&(i, k), eps) in jobs.iter().zip(&results) {
            let rets: Vec<f64> = eps.iter().map(|e: &Episode| e.ret).collect();
            for (e, ep) in eps.iter().enumerate() {
                csv.push(vec![
                    method.name().into(),
                    rs[i].seed.to_string(),
                    k.to_string(),
                    e.to_string(),
                    format!("{:.4}", ep.ret),
                    ep.success.to_string(),
                ]);
            }
            per_iter[k].extend(&rets);
            if k == iterations {
                seed_means_final.push(mean_sd(&rets).0);
                successes_final += eps.iter().filter(|e| e.success).count();
            }
        }
        let (fm, fs) = mean_sd(&per_iter[iterations]);
        let (sm, ss) = mean_sd(&seed_means_final);
        let wide = par_returns(&rs, |r| {
            evaluate(
                &r.config,
                r.policy(),
                Start::Valley,
                Noise::default(),
                wide_episodes,
                r.seed,
                None,
            )
        })?;
        let wide_returns: Vec<f64> = wide.iter().flatten().map(|e| e.ret).collect();
        let wide_successes = wide.iter().flatten().filter(|e| e.success).count();
        for (r, eps) in rs.iter().zip(&wide) {
            for (e, ep) in eps.iter().enumerate() {
                wide_csv.push(vec![
                    method.name().into(),
                    r.seed.to_string(),
                    e.to_string(),
                    format!("{:.4}", ep.ret),
                    ep.success.to_string(),
                ]);
            }
        }
        let (wm, ws) = mean_sd(&wide_returns);
        rows.push(vec![
            method.name().into(),
            format!("{fm:.1} +- {fs:.2}"),
            format!("{sm:.1} +- {ss:.2}"),
            format!("{successes_final} of {}", per_iter[iterations].len()),
            format!(
                "{wm:.1} +- {ws:.2} ({wide_successes} of {} at the goal)",
                wide_returns.len()
            ),
            format!("{tm} +- {ts}"),
        ]);
        let curve: Vec<(f64, f64, f64)> = (0..=iterations)
            .map(|k| {
                let (m, s) = mean_sd(&per_iter[k]);
                (k as f64, m, s)
            })
            .collect();
        series.push(
            Series::line(
                format!("{} (mean +- sd over seeds x episodes)", method.name()),
                curve.iter().map(|c| (c.0, c.1)).collect(),
                method.colour(),
            )
            .with_style(Style::LinePoints)
            .with_band(curve.iter().map(|c| (c.0, c.1 - c.2, c.1 + c.2)).collect()),
        );
        series.push(
            Series::line(
                format!("thesis {} after {iterations}", method.name()),
                vec![(0.0, tm), (iterations as f64, tm)],
                method.colour(),
            )
            .with_style(Style::Dashed),
        );
        let verdict = if fm >= tm {
            format!(
                "our final reward {fm:.1} is at least the thesis's {tm} (difference {:+.1})",
                fm - tm
            )
        } else {
            let failing: Vec<u64> = rs
                .iter()
                .zip(&seed_means_final)
                .filter(|(_, m)| **m < 80.0)
                .map(|(r, _)| r.seed)
                .collect();
            let total = per_iter[iterations].len();
            let why = if successes_final == 0 {
                "no evaluation episode reaches the goal within 999 steps".to_string()
            } else if successes_final < total {
                format!(
                    "{} of {total} evaluation episodes miss the goal within 999 steps (the seeds whose \
                     mean is under 80: {failing:?}), which also makes our spread larger than the thesis's",
                    total - successes_final
                )
            } else {
                "every episode reaches the goal, but later or with more control effort than the thesis's".to_string()
            };
            format!(
                "our final reward {fm:.1} is below the thesis's {tm} by {:.1}: {why}",
                tm - fm
            )
        };
        notes.push(format!("{}: {verdict}.", method.name()));
        let missed: Vec<String> = rs
            .iter()
            .zip(&wide)
            .filter_map(|(r, eps)| {
                let misses = eps.iter().filter(|e| !e.success).count();
                (misses > 0).then(|| format!("seed {} misses {misses}", r.seed))
            })
            .collect();
        notes.push(format!(
            "{} over {wide_episodes} episodes per seed of the final policy: {wm:.1} +- {ws:.2}, {}.",
            method.name(),
            if missed.is_empty() {
                "every episode at the goal".to_string()
            } else {
                format!(
                    "{} of {} at the goal ({})",
                    wide_successes,
                    wide_returns.len(),
                    missed.join(", ")
                )
            }
        ));
    }
    out.csv(
        "rewards_final_wide.csv",
        &["method", "seed", "episode", "return", "success"],
        &wide_csv,
    )?;
    out.csv(
        "rewards.csv",
        &["method", "seed", "iteration", "episode", "return", "success"],
        &csv,
    )?;
    let mut figures = Vec::new();
    if !series.is_empty() {
        Figure::single(Panel::Line(LinePlot {
            title: "environment reward after each iteration".into(),
            x_label: "learning iteration (0: the initial policy)".into(),
            y_label: "episode reward".into(),
            series,
            ..LinePlot::default()
        }))
        .save(&out.path("reward_per_iteration"))?;
        figures.push("reward_per_iteration.png".to_string());
    }
    let wide_header = format!("final reward over {wide_episodes} episodes per seed (ours)");
    let mut body = table(
        &[
            "method",
            "final reward, mean +- sd over all episodes (ours)",
            "mean +- sd of the seed means (ours)",
            "episodes at the goal",
            &wide_header,
            "thesis",
        ],
        &rows,
    );
    if !figures.is_empty() {
        body.push_str(&figure("reward against iteration", "reward_per_iteration.png"));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(&format!(
        "\nSetup: {} seeds x {EPISODES} evaluation episodes after each iteration, each a full \
         Gymnasium episode (at most 999 system steps; the learned trials themselves are 40 \
         decisions = 200 steps). The reward is Gymnasium's: 100 at the goal minus 0.1 per squared \
         action. The thesis does not say over what its standard deviation is taken; we give both \
         the spread of all episodes and that of the seed means. The wider check runs each seed's \
         final policy for {wide_episodes} episodes from the same start range (the first {EPISODES} \
         are the protocol's own), mean +- sd over all of them.\n",
        ctx.seeds
    ));
    Ok(Section {
        id: "mc-reward".into(),
        title: "Mountain car: reward after four iterations".into(),
        thesis: "Table 4-4, Figure 4-3".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}
