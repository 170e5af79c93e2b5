//! Thesis Table 4-6 (and Table 4-5): robustness to the initial state on
//! mountain car. Policies are learned from `U[-0.1, 0.1]` (the thesis's
//! section 4-2-1 setting), then run from the valley `U[-0.6, -0.4]`
//! (Table 4-6, 1000 episodes in total) and, for reference, from their own
//! training range (Table 4-5).

use anyhow::Result;

use super::Ctx;
use super::runs::{Method, Noise, Start, evaluate, par_returns, runs};
use crate::output::{OutDir, Section, mean_sd, table};

/// The thesis's Table 4-6 (valley start) and 4-5 (own range): mean, sd.
fn thesis(method: Method, start: Start) -> (f64, f64) {
    match (method, start) {
        (Method::Dkl, Start::Valley) => (93.513, 0.519),
        (Method::Pilco, Start::Valley) => (61.435, 24.794),
        (Method::Dkl, Start::Centre) => (94.18, 0.211),
        (Method::Pilco, Start::Centre) => (94.13, 0.234),
    }
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let total_episodes: usize = if ctx.quick { 20 } else { 1000 };
    let per_seed = total_episodes.div_ceil(ctx.seeds).max(1);
    let mut rows = Vec::new();
    let mut csv = Vec::new();
    let mut notes = Vec::new();
    for method in [Method::Dkl, Method::Pilco] {
        let rs = match runs(ctx, method, Start::Centre)? {
            Err(why) => {
                for start in [Start::Valley, Start::Centre] {
                    let (tm, ts) = thesis(method, start);
                    rows.push(vec![
                        method.name().into(),
                        start.label().into(),
                        format!("not run: PILCO config not available ({why})"),
                        "".into(),
                        format!("{tm} +- {ts}"),
                    ]);
                }
                notes.push(format!("{}: not run, {why}.", method.name()));
                continue;
            }
            Ok(rs) => rs,
        };
        for start in [Start::Valley, Start::Centre] {
            let (tm, ts) = thesis(method, start);
            let results = par_returns(&rs, |r| {
                evaluate(&r.config, r.policy(), start, Noise::default(), per_seed, r.seed, None)
            })?;
            let mut rets = Vec::new();
            let mut succ = 0;
            for (r, eps) in rs.iter().zip(&results) {
                for (e, ep) in eps.iter().enumerate() {
                    csv.push(vec![
                        method.name().into(),
                        start.label().replace(", ", ";"),
                        r.seed.to_string(),
                        e.to_string(),
                        format!("{:.4}", ep.ret),
                        ep.success.to_string(),
                    ]);
                    rets.push(ep.ret);
                    succ += usize::from(ep.success);
                }
            }
            let (m, s) = mean_sd(&rets);
            rows.push(vec![
                method.name().into(),
                start.label().into(),
                format!("{m:.2} +- {s:.2}"),
                format!("{succ} of {}", rets.len()),
                format!("{tm} +- {ts}"),
            ]);
            let table_name = if start == Start::Valley {
                "Table 4-6"
            } else {
                "Table 4-5"
            };
            notes.push(if m >= tm {
                format!(
                    "{} from {} ({table_name}): {m:.2} is at least the thesis's {tm}.",
                    method.name(),
                    start.label()
                )
            } else {
                let missed = rets.len() - succ;
                let why = if missed > 0 {
                    format!(
                        "{missed} of {} episodes do not reach the goal within 999 steps, which is also \
                         what widens our spread",
                        rets.len()
                    )
                } else {
                    "every episode reaches the goal, so the gap is time to the goal and control effort \
                     (the reward is 100 minus 0.1 per squared action)"
                        .to_string()
                };
                format!(
                    "{} from {} ({table_name}): {m:.2} is below the thesis's {tm} by {:.2}; {why}.",
                    method.name(),
                    start.label(),
                    tm - m
                )
            });
        }
    }
    out.csv(
        "episodes.csv",
        &["method", "start", "seed", "episode", "return", "success"],
        &csv,
    )?;
    let mut body = table(
        &[
            "method",
            "evaluated from",
            "reward mean +- sd (ours)",
            "episodes at the goal",
            "thesis",
        ],
        &rows,
    );
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    body.push_str(&format!(
        "\nSetup: one learning run per seed ({} seeds) of the shipped config with the initial \
         position drawn from U[-0.1, 0.1] (the planning belief centred there), then {per_seed} full \
         Gymnasium episodes per seed from each range. The thesis evaluates a single controller; we \
         pool the controllers of all seeds, so our spread includes the spread between seeds.\n",
        ctx.seeds
    ));
    Ok(Section {
        id: "mc-robust-init".into(),
        title: "Mountain car: robustness to the initial state".into(),
        thesis: "Table 4-6 (and Table 4-5)".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures: Vec::new(),
    })
}
