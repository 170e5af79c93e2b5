//! Thesis Table 4-3 and Figure 4-2: data efficiency on mountain car, the
//! number of trials (and system steps) until the first successful trial,
//! over seeds, for DKL-PILCO and PILCO.
//!
//! Each run is the shipped config (one random trial of 30 decisions, then
//! learned trials of 40 decisions, 5 system steps per decision, 4 learning
//! iterations) from the nominal start `U[-0.6, -0.4]`. "Trials until
//! success" counts every trial on the system, the random one included; a
//! seed that never succeeds within the budget is reported separately (not
//! averaged in).
//!
//! The thesis's own count reads differently: its step counts are exactly 100
//! times its trial counts (240 = 2.4 x 100, 470 = 4.7 x 100), so its
//! "random trials" are random rollouts of 100 system steps, gathered before
//! a learned policy succeeds. The second measurement here follows that
//! reading: for `J = 1, 2, ...` random trials of 20 decisions (100 system
//! steps) the shipped config learns once (one model, one policy
//! optimisation) and runs the policy for one learned trial; the count is the
//! smallest `J` whose learned trial reaches the goal.

use anyhow::{Result, anyhow};
use rayon::prelude::*;

use super::Ctx;
use super::runs::{Method, RunOutcome, Start, run_config, run_one, runs, seed_bar};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};

/// The thesis's Table 4-3 (trials) and its text (steps): mean, sd, steps.
fn thesis(method: Method) -> (f64, f64, f64) {
    match method {
        Method::Dkl => (2.4, 1.07, 240.0),
        Method::Pilco => (4.7, 0.95, 470.0),
    }
}

/// Per-method summary: trials and steps of the solved seeds, unsolved seeds.
pub struct Efficiency {
    /// Trials until success of each solved seed.
    pub trials: Vec<f64>,
    /// System steps until success of each solved seed.
    pub steps: Vec<f64>,
    /// Seeds that did not succeed within the budget.
    pub unsolved: Vec<u64>,
}

/// Summarises runs.
pub fn efficiency(runs: &[std::sync::Arc<RunOutcome>]) -> Efficiency {
    let mut e = Efficiency {
        trials: Vec::new(),
        steps: Vec::new(),
        unsolved: Vec::new(),
    };
    for r in runs {
        let repeat = r.config.env.disturbances.action_repeat.max(1);
        match (r.first_success(), r.steps_to_success(repeat)) {
            (Some(k), Some(s)) => {
                e.trials.push(k as f64);
                e.steps.push(s as f64);
            }
            _ => e.unsolved.push(r.seed),
        }
    }
    e
}

/// Decisions of a random trial in the thesis protocol (x 5 = 100 system
/// steps).
const PROTOCOL_DECISIONS: usize = 20;

/// The thesis protocol gives up after this many random trials.
const MAX_RANDOM_TRIALS: usize = 8;

/// The thesis protocol for one seed: the fewest random trials of 100
/// system steps after which one learning iteration gives a policy whose
/// trial reaches the goal (`None`: not within [`MAX_RANDOM_TRIALS`]).
fn random_trials_needed(ctx: &Ctx, method: Method, seed: u64) -> Result<std::result::Result<Option<usize>, String>> {
    let max = if ctx.quick { 2 } else { MAX_RANDOM_TRIALS };
    for j in 1..=max {
        let mut c = match run_config(ctx, method, Start::Valley, seed) {
            Ok(c) => c,
            Err(why) => return Ok(Err(why)),
        };
        c.task.initial_rollouts = j;
        c.task.random_rollout_steps = PROTOCOL_DECISIONS;
        c.task.iterations = 1;
        let r = run_one(method, Start::Valley, c)?;
        let learned = r
            .metrics
            .last()
            .ok_or_else(|| anyhow!("{} seed {seed}: no learned iteration", method.name()))?;
        if learned.success {
            return Ok(Ok(Some(j)));
        }
    }
    Ok(Ok(None))
}

/// The thesis protocol over seeds `0..ctx.seeds`, in parallel.
fn thesis_protocol(ctx: &Ctx, method: Method) -> Result<std::result::Result<Vec<Option<usize>>, String>> {
    let bar = seed_bar(ctx.seeds, format!("{}: random trials needed", method.name()))?;
    let per_seed: Vec<Result<std::result::Result<Option<usize>, String>>> = (0..ctx.seeds as u64)
        .into_par_iter()
        .map(|s| {
            let r = random_trials_needed(ctx, method, s);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let mut out = Vec::with_capacity(per_seed.len());
    for r in per_seed {
        match r? {
            Ok(j) => out.push(j),
            Err(why) => return Ok(Err(why)),
        }
    }
    Ok(Ok(out))
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let mut rows = Vec::new();
    let mut csv = Vec::new();
    let mut series = Vec::new();
    let mut notes = Vec::new();
    let mut means = Vec::new();
    let mut protocol_csv = Vec::new();
    for method in [Method::Dkl, Method::Pilco] {
        let (tm, ts, tsteps) = thesis(method);
        match runs(ctx, method, Start::Valley)? {
            Err(why) => {
                rows.push(vec![
                    method.name().into(),
                    format!("not run: PILCO config not available ({why})"),
                    "".into(),
                    "".into(),
                    format!("{tm} +- {ts}"),
                    format!("{tsteps}"),
                ]);
                notes.push(format!("{}: not run, {why}.", method.name()));
            }
            Ok(rs) => {
                let e = efficiency(&rs);
                for r in &rs {
                    let repeat = r.config.env.disturbances.action_repeat.max(1);
                    csv.push(vec![
                        method.name().into(),
                        r.seed.to_string(),
                        r.first_success().map_or(String::new(), |k| k.to_string()),
                        r.steps_to_success(repeat).map_or(String::new(), |k| k.to_string()),
                        format!("{:.2}", r.seconds),
                    ]);
                }
                let (m, s) = mean_sd(&e.trials);
                let (sm, ss) = mean_sd(&e.steps);
                rows.push(vec![
                    method.name().into(),
                    if e.trials.is_empty() {
                        "none solved".into()
                    } else {
                        format!("{m:.2} +- {s:.2}")
                    },
                    format!("{} of {}", e.trials.len(), rs.len()),
                    if e.steps.is_empty() {
                        "".into()
                    } else {
                        format!("{sm:.0} +- {ss:.0}")
                    },
                    format!("{tm} +- {ts}"),
                    format!("{tsteps}"),
                ]);
                series.push(
                    Series::line(
                        format!("{} (seeds that succeeded)", method.name()),
                        rs.iter()
                            .filter_map(|r| {
                                let repeat = r.config.env.disturbances.action_repeat.max(1);
                                r.steps_to_success(repeat).map(|s| (r.seed as f64, s as f64))
                            })
                            .collect(),
                        method.colour(),
                    )
                    .with_style(Style::Points),
                );
                series.push(
                    Series::line(
                        format!("thesis {} mean", method.name()),
                        vec![(0.0, tsteps), ((rs.len() - 1).max(1) as f64, tsteps)],
                        method.colour(),
                    )
                    .with_style(Style::Dashed),
                );
                let unsolved = if e.unsolved.is_empty() {
                    "every seed succeeded within the budget".to_string()
                } else {
                    format!("seeds {:?} did not succeed within the budget", e.unsolved)
                };
                let verdict = if e.trials.is_empty() {
                    "no seed succeeded".to_string()
                } else if m <= tm {
                    format!("ours needs {m:.2} trials on average against the thesis's {tm}: at least as data-efficient")
                } else {
                    format!(
                        "ours needs {m:.2} trials on average against the thesis's {tm}: less data-efficient by {:.2} trials",
                        m - tm
                    )
                };
                notes.push(format!("{}: {verdict}; {unsolved}.", method.name()));
                means.push((method, m));
            }
        }
    }
    out.csv(
        "efficiency.csv",
        &[
            "method",
            "seed",
            "trials_until_success",
            "steps_until_success",
            "run_seconds",
        ],
        &csv,
    )?;
    let mut figures = Vec::new();
    if !series.is_empty() {
        Figure::single(Panel::Line(LinePlot {
            title: "system steps until the first successful trial".into(),
            x_label: "seed".into(),
            y_label: "steps".into(),
            log_y: true,
            series,
            ..LinePlot::default()
        }))
        .save(&out.path("steps_to_success"))?;
        figures.push("steps_to_success.png".to_string());
    }
    let mut body = table(
        &[
            "method",
            "trials until success (ours)",
            "seeds solved",
            "system steps until success (ours)",
            "trials (thesis)",
            "steps (thesis)",
        ],
        &rows,
    );
    if !figures.is_empty() {
        body.push_str(&figure("steps until success per seed", "steps_to_success.png"));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(
        "\nWhat differs in the setup: the thesis counts \"random trials\" without saying whether \
         the learned trials are included; the table above counts every trial on the system, the one \
         random trial of 30 decisions included, so a seed solved by its first learned trial scores 2. \
         Steps are system steps (5 per decision); the learned trials stop at the goal. The thesis's \
         step counts (240 and 470) are from its text on Figure 4-2.\n",
    );
    let mut protocol_rows = Vec::new();
    for method in [Method::Dkl, Method::Pilco] {
        let (tm, ts, tsteps) = thesis(method);
        match thesis_protocol(ctx, method)? {
            Err(why) => protocol_rows.push(vec![
                method.name().into(),
                format!("not run ({why})"),
                "".into(),
                "".into(),
                format!("{tm} +- {ts}"),
                format!("{tsteps}"),
            ]),
            Ok(per_seed) => {
                let solved: Vec<f64> = per_seed.iter().flatten().map(|&j| j as f64).collect();
                for (seed, j) in per_seed.iter().enumerate() {
                    protocol_csv.push(vec![
                        method.name().into(),
                        seed.to_string(),
                        j.map_or(String::new(), |j| j.to_string()),
                    ]);
                }
                let (m, sd) = mean_sd(&solved);
                protocol_rows.push(vec![
                    method.name().into(),
                    if solved.is_empty() {
                        "none solved".into()
                    } else {
                        format!("{m:.2} +- {sd:.2}")
                    },
                    format!("{} of {}", solved.len(), per_seed.len()),
                    if solved.is_empty() {
                        "".into()
                    } else {
                        format!("{:.0}", 100.0 * m)
                    },
                    format!("{tm} +- {ts}"),
                    format!("{tsteps}"),
                ]);
            }
        }
    }
    out.csv(
        "random_trials_needed.csv",
        &["method", "seed", "random_trials_needed"],
        &protocol_csv,
    )?;
    body.push_str(&format!(
        "\nThe thesis's step counts are exactly 100 times its trial counts (240 = 2.4 x 100, 470 = \
         4.7 x 100), which reads as random trials of 100 system steps gathered until a learned \
         policy succeeds. Measured that way (for J = 1, 2, ... up to {}: J random trials of 20 \
         decisions, one learning iteration of the shipped config, one learned trial; the count is the \
         smallest J whose learned trial reaches the goal; seeds not solved by then are not averaged):\n\n",
        if ctx.quick { 2 } else { MAX_RANDOM_TRIALS }
    ));
    body.push_str(&table(
        &[
            "method",
            "random trials needed (ours)",
            "seeds solved",
            "random steps (ours)",
            "trials (thesis)",
            "steps (thesis)",
        ],
        &protocol_rows,
    ));
    Ok(Section {
        id: "mc-efficiency".into(),
        title: "Mountain car: data efficiency".into(),
        thesis: "Table 4-3, Figure 4-2".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}
