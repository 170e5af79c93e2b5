//! `cargo xtask tasks`: the benchmark of tasks, each a short config of its
//! own (`configs/tasks/<task>.toml`: the system, the reward, the trial and,
//! where the system has none of its own, the success test), run by each
//! method's defaults (`configs/methods/<method>.toml`) over a range of
//! seeds, as one `pilco` sweep (`pilco::sweep`). Per task and method it
//! reports the seeds solved, the trials and the interaction seconds to the
//! first success, the return of the final policy over 20 episodes, the
//! one-step accuracy of every model on the next, unseen trial (NLPD and
//! SMSE, `pilco::summary::one_step_accuracy`), the wall time, and the
//! repairs, kept policies and failures; seeds 0-9 and 10-19 apart, so that
//! what was chosen on the first can be checked on the second.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use pilco::summary::{ModelAccuracy, RunRecord, SettingSummary, Stat};
use pilco::sweep::{CellStatus, Setting, Sweep};
use pilco::{Learner, RunConfig, RunDir};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::experiments::runs::shrink;
use crate::output::table;

/// A task of the benchmark.
struct Task {
    /// Its id and file stem in `configs/tasks/`.
    id: &'static str,
    /// Its name in the tables.
    name: &'static str,
    /// Decisions of an evaluation episode (`None`: the trial's length).
    eval_decisions: Option<usize>,
}

/// The tasks, in table order.
const TASKS: [Task; 5] = [
    Task {
        id: "mountain_car",
        name: "mountain car",
        // Full Gymnasium episodes (the system stops at 999 steps), as the
        // thesis scores mountain car.
        eval_decisions: Some(200),
    },
    Task {
        id: "pendulum",
        name: "pendulum swing-up",
        eval_decisions: None,
    },
    Task {
        id: "cartpole",
        name: "cart-pole swing-up",
        eval_decisions: None,
    },
    Task {
        id: "inverted_pendulum",
        name: "InvertedPendulum-v5 (Gymnasium)",
        eval_decisions: None,
    },
    Task {
        id: "swimmer",
        name: "swimmer",
        eval_decisions: None,
    },
];

/// The methods, in table order: file stem in `configs/methods/` and name.
const METHODS: [(&str, &str); 2] = [("dkl_pilco", "DKL-PILCO"), ("pilco", "PILCO")];

/// Episodes of the final policy's evaluation.
const EVAL_EPISODES: usize = 20;

/// The command line of `cargo xtask tasks`.
#[derive(clap::Args)]
pub struct Cli {
    /// The first seed.
    #[arg(long, default_value_t = 0)]
    first_seed: u64,
    /// How many seeds (default 10, quick 1).
    #[arg(long)]
    seeds: Option<u64>,
    /// Only these tasks (comma-separated ids: mountain_car, pendulum,
    /// cartpole, inverted_pendulum, swimmer).
    #[arg(long, value_delimiter = ',')]
    tasks: Vec<String>,
    /// Only these methods (dkl_pilco, pilco).
    #[arg(long, value_delimiter = ',')]
    methods: Vec<String>,
    /// Cells side by side.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Output directory (default `target/tasks`, quick `target/tasks-quick`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Budgets cut to a check of the tool (no result).
    #[arg(long)]
    quick: bool,
    /// Also write `docs/tasks.md`.
    #[arg(long)]
    docs: bool,
}

impl Cli {
    /// The run these arguments ask for, paths under the workspace `root`.
    pub fn args(self, root: &Path) -> Args {
        let n = self.seeds.unwrap_or(if self.quick { 1 } else { 10 });
        Args {
            seeds: (self.first_seed..self.first_seed + n).collect(),
            out: self.out.unwrap_or_else(|| {
                root.join(if self.quick {
                    "target/tasks-quick"
                } else {
                    "target/tasks"
                })
            }),
            tasks: self.tasks,
            methods: self.methods,
            jobs: self.jobs,
            quick: self.quick,
            docs: self.docs,
        }
    }
}

/// What `cargo xtask tasks` was asked.
pub struct Args {
    /// The seeds.
    pub seeds: Vec<u64>,
    /// Task ids (empty: all).
    pub tasks: Vec<String>,
    /// Method ids (empty: both).
    pub methods: Vec<String>,
    /// Cells side by side.
    pub jobs: usize,
    /// The output directory.
    pub out: PathBuf,
    /// Reduced budgets (the tool's own check, not a result).
    pub quick: bool,
    /// Also write `docs/tasks.md`.
    pub docs: bool,
}

/// Adds `overlay`'s keys to `base`; a value both set is an error.
fn merge(base: &mut toml::Table, overlay: &toml::Table, at: &str) -> Result<()> {
    for (k, v) in overlay {
        let path = if at.is_empty() { k.clone() } else { format!("{at}.{k}") };
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o, &path)?,
            (Some(_), _) => bail!("`{path}` is set by both the task and the method"),
            (None, _) => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
    Ok(())
}

fn read_table(path: &Path) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

/// The final policy's evaluation, kept in the cell's directory.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
struct Evaluation {
    episodes: usize,
    decisions: usize,
    returns: Vec<f64>,
    successes: usize,
}

fn evaluate(dir: &Path, decisions: Option<usize>) -> Result<Evaluation> {
    let file = dir.join("eval.json");
    let learner = Learner::resume(RunDir::open(dir)?)?;
    let decisions = decisions.unwrap_or(learner.config().task.episode_steps);
    if let Ok(text) = std::fs::read_to_string(&file)
        && let Ok(e) = serde_json::from_str::<Evaluation>(&text)
        && e.episodes == EVAL_EPISODES
        && e.decisions == decisions
    {
        return Ok(e);
    }
    let mut learner = learner;
    let test = learner.config().success_test();
    let seed = learner.config().seed;
    let mut e = Evaluation {
        episodes: EVAL_EPISODES,
        decisions,
        returns: Vec::new(),
        successes: 0,
    };
    for k in 0..EVAL_EPISODES {
        let t = learner.run_policy(envs::derive_seed(seed, 900_000 + k as u64), decisions)?;
        e.successes += usize::from(pilco::succeeded(&test, &t));
        e.returns.push(t.total_reward());
    }
    std::fs::write(&file, serde_json::to_string(&e)?).with_context(|| format!("writing {}", file.display()))?;
    Ok(e)
}

/// One run's numbers.
struct RunResult {
    record: RunRecord,
    eval: Option<Evaluation>,
    accuracy: Vec<ModelAccuracy>,
    failed: Option<String>,
}

/// Runs the benchmark and writes `<out>/tasks.md` (and `docs/tasks.md`).
pub fn run(root: &Path, args: &Args) -> Result<()> {
    let t0 = std::time::Instant::now();
    let python = std::env::var_os("PILCO_PYTHON").is_some();
    let tasks: Vec<&Task> = TASKS
        .iter()
        .filter(|t| args.tasks.is_empty() || args.tasks.iter().any(|a| a == t.id))
        .collect();
    if let Some(a) = args.tasks.iter().find(|a| !TASKS.iter().any(|t| t.id == a.as_str())) {
        bail!(
            "unknown task `{a}` (tasks: {})",
            TASKS.iter().map(|t| t.id).collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(a) = args.methods.iter().find(|a| !METHODS.iter().any(|m| m.0 == a.as_str())) {
        bail!("unknown method `{a}` (methods: dkl_pilco, pilco)");
    }
    let methods: Vec<(&str, &str)> = METHODS
        .iter()
        .copied()
        .filter(|m| args.methods.is_empty() || args.methods.iter().any(|a| a == m.0))
        .collect();
    let mut settings = Vec::new();
    let mut skipped = Vec::new();
    for task in &tasks {
        let file = root.join("configs/tasks").join(format!("{}.toml", task.id));
        let base = read_table(&file)?;
        let gym = base
            .get("env")
            .and_then(|e| e.get("system"))
            .and_then(|s| s.get("kind"))
            .and_then(|k| k.as_str())
            == Some("gymnasium");
        if gym && !python {
            skipped.push(format!(
                "{}: not run (a Gymnasium task needs PILCO_PYTHON: `bash .ci/python-env`)",
                task.name
            ));
            continue;
        }
        for (m, _) in &methods {
            let mfile = root.join("configs/methods").join(format!("{m}.toml"));
            let mut table = base.clone();
            merge(&mut table, &read_table(&mfile)?, "")
                .with_context(|| format!("{} with {}", file.display(), mfile.display()))?;
            if args.quick {
                let text = toml::to_string(&table)?;
                let mut c = RunConfig::from_toml(&text, &file.display().to_string())?;
                shrink(&mut c);
                table = toml::from_str(&c.to_toml()?)?;
            }
            settings.push(Setting {
                name: format!("{}+{m}", task.id),
                origin: format!("{} + {}", file.display(), mfile.display()),
                config: table,
            });
        }
    }
    let sweep = Sweep::from_settings(&args.out.join("runs"), settings, &args.seeds)?;
    let total = sweep.cells().len();
    eprintln!(
        "tasks: {total} cells in {}, {} side by side",
        sweep.dir().display(),
        args.jobs
    );
    let done = std::sync::atomic::AtomicUsize::new(0);
    let report = sweep.run(args.jobs, &|cell, status| {
        let k = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        eprintln!("[{k}/{total}] {}: {status}", cell.name);
    })?;
    let failures: std::collections::BTreeMap<String, String> = report
        .cells
        .iter()
        .filter_map(|(n, s)| match s {
            CellStatus::Failed { message } => Some((n.clone(), message.clone())),
            _ => None,
        })
        .collect();
    let results: Vec<(String, u64, Result<RunResult>)> = sweep
        .cells()
        .par_iter()
        .map(|cell| {
            let dir = sweep.cell_dir(cell);
            let task = TASKS
                .iter()
                .find(|t| cell.setting.starts_with(&format!("{}+", t.id)))
                .ok_or_else(|| anyhow!("cell {} of no task", cell.name));
            let r = task.and_then(|task| {
                let record = RunRecord::read(&dir)?;
                let failed = failures.get(&cell.name).cloned();
                let (eval, accuracy) = if failed.is_none() {
                    (
                        Some(evaluate(&dir, task.eval_decisions)?),
                        pilco::summary::one_step_accuracy(&dir)?,
                    )
                } else {
                    (None, Vec::new())
                };
                Ok(RunResult {
                    record,
                    eval,
                    accuracy,
                    failed,
                })
            });
            (cell.setting.clone(), cell.seed, r)
        })
        .collect();
    let mut by_setting: std::collections::BTreeMap<String, Vec<(u64, RunResult)>> = Default::default();
    for (setting, seed, r) in results {
        let r = r.with_context(|| format!("reading {setting} seed {seed}"))?;
        by_setting.entry(setting).or_default().push((seed, r));
    }
    let md = report_markdown(&tasks, &methods, &by_setting, args, &skipped);
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("tasks.md"), &md)?;
    if args.docs {
        std::fs::write(root.join("docs/tasks.md"), &md)?;
    }
    println!("{md}");
    let runs: Vec<RunRecord> = by_setting.values().flatten().map(|(_, r)| r.record.clone()).collect();
    pilco::summary::write(&args.out, &pilco::summary::settings(&runs))?;
    eprintln!(
        "wrote {} ({:.0} s)",
        args.out.join("tasks.md").display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Seeds below this are the ones settings may be chosen on.
const CHOSEN_BELOW: u64 = 10;

fn report_markdown(
    tasks: &[&Task],
    methods: &[(&str, &str)],
    by_setting: &std::collections::BTreeMap<String, Vec<(u64, RunResult)>>,
    args: &Args,
    skipped: &[String],
) -> String {
    let mut s = String::new();
    let first = args.seeds.first().copied().unwrap_or(0);
    let last = args.seeds.last().copied().unwrap_or(0);
    let _ = writeln!(s, "# Tasks\n");
    let _ = writeln!(
        s,
        "Each task is a short config of its own (`configs/tasks/<task>.toml`: the system, the reward, the trial and, where the system has none of its own, the success test); each method is its defaults (`configs/methods/<method>.toml`). Nothing in either was chosen on these results. Produced by\n\n    cargo xtask tasks --first-seed {first} --seeds {}{}{}{}\n\n(seeds {first} to {last}; the runs' iterations took {:.0} s of wall time in all, {} cells side by side on this machine). Settings may be chosen on seeds 0-9 only; seeds 10-19 are reported apart.\n",
        args.seeds.len(),
        if args.tasks.is_empty() {
            String::new()
        } else {
            format!(" --tasks {}", args.tasks.join(","))
        },
        if args.methods.is_empty() {
            String::new()
        } else {
            format!(" --methods {}", args.methods.join(","))
        },
        if args.quick { " --quick" } else { "" },
        by_setting
            .values()
            .flatten()
            .map(|(_, r)| r.record.summary().wall_seconds)
            .sum::<f64>(),
        args.jobs
    );
    if args.quick {
        let _ = writeln!(
            s,
            "**Quick mode**: budgets cut to a check of the tool (at most 2 iterations, 40 Adam or 15 L-BFGS steps, 150 epochs); these numbers are no result.\n"
        );
    }
    let header = [
        "task",
        "method",
        "seeds",
        "solved",
        "trials to first success",
        "interaction s to first success",
        "final return (20 episodes)",
        "episodes successful",
        "NLPD / SMSE (one step, next trial)",
        "wall s per run",
        "repairs / kept / failed starts / failed models / failed runs",
    ];
    let mut rows = Vec::new();
    for task in tasks {
        for (m, mname) in methods {
            let key = format!("{}+{m}", task.id);
            let Some(runs) = by_setting.get(&key) else { continue };
            for (label, part) in [
                (
                    "0-9",
                    runs.iter().filter(|(s, _)| *s < CHOSEN_BELOW).collect::<Vec<_>>(),
                ),
                (
                    "10-19",
                    runs.iter().filter(|(s, _)| *s >= CHOSEN_BELOW).collect::<Vec<_>>(),
                ),
            ] {
                if part.is_empty() {
                    continue;
                }
                let records: Vec<&RunRecord> = part.iter().map(|(_, r)| &r.record).collect();
                let g = SettingSummary::of(key.clone(), &records);
                let returns: Vec<f64> = part
                    .iter()
                    .filter_map(|(_, r)| r.eval.as_ref())
                    .map(|e| Stat::of(&e.returns).mean)
                    .collect();
                let (succ, eps) = part
                    .iter()
                    .filter_map(|(_, r)| r.eval.as_ref())
                    .fold((0, 0), |(a, b), e| (a + e.successes, b + e.episodes));
                let acc: Vec<&ModelAccuracy> = part.iter().flat_map(|(_, r)| &r.accuracy).collect();
                let nlpd = Stat::of(&acc.iter().map(|a| a.nlpd).collect::<Vec<_>>());
                let smse = Stat::of(&acc.iter().map(|a| a.smse).collect::<Vec<_>>());
                let failed = part.iter().filter(|(_, r)| r.failed.is_some()).count();
                rows.push(vec![
                    task.name.to_string(),
                    mname.to_string(),
                    label.to_string(),
                    format!("{} of {}", g.solved, g.runs()),
                    g.trials_to_success.mean_sd(2),
                    g.seconds_to_success.mean_sd(1),
                    Stat::of(&returns).mean_sd(2),
                    format!("{succ} of {eps}"),
                    if nlpd.n == 0 {
                        String::new()
                    } else {
                        format!("{:.2} / {:.3}", nlpd.mean, smse.mean)
                    },
                    g.wall_seconds.mean_sd(1),
                    format!(
                        "{} / {} / {} / {} / {failed}",
                        g.repairs, g.kept_policies, g.policy_failures, g.model_failures
                    ),
                ]);
            }
        }
    }
    s.push_str(&table(&header, &rows));
    s.push_str(
        "Trials count the random one; trials and interaction seconds are over the solved runs. The final return is each run's mean over 20 episodes of its final policy (the trial's length; mountain car: full Gymnasium episodes), then mean +- sd over runs. NLPD (per transition and output, under the predictive variance of a noisy observation) and SMSE are of every iteration's model on the trial that followed it, averaged over iterations and runs; the per-iteration table is below.\n\n",
    );
    for line in skipped {
        let _ = writeln!(s, "- {line}");
    }
    for t in TASKS.iter().filter(|t| !tasks.iter().any(|u| u.id == t.id)) {
        let _ = writeln!(s, "- {}: not in this measurement (`--tasks {}`).", t.name, t.id);
    }
    if !skipped.is_empty() || tasks.len() < TASKS.len() {
        s.push('\n');
    }
    let _ = writeln!(s, "## One-step accuracy per iteration\n");
    let _ = writeln!(
        s,
        "NLPD / SMSE of iteration k's model on trial k, mean over the runs of all seeds (lower is better).\n"
    );
    for task in tasks {
        let per_method: Vec<(&str, Vec<&ModelAccuracy>)> = methods
            .iter()
            .filter_map(|(m, name)| {
                by_setting
                    .get(&format!("{}+{m}", task.id))
                    .map(|runs| (*name, runs.iter().flat_map(|(_, r)| &r.accuracy).collect()))
            })
            .collect();
        let max_k = per_method
            .iter()
            .flat_map(|(_, a)| a.iter().map(|x| x.iteration))
            .max()
            .unwrap_or(0);
        if max_k == 0 {
            continue;
        }
        let mut header = vec!["iteration".to_string()];
        header.extend(per_method.iter().map(|(n, _)| n.to_string()));
        let header: Vec<&str> = header.iter().map(String::as_str).collect();
        let rows: Vec<Vec<String>> = (1..=max_k)
            .map(|k| {
                let mut r = vec![k.to_string()];
                for (_, acc) in &per_method {
                    let at: Vec<&&ModelAccuracy> = acc.iter().filter(|a| a.iteration == k).collect();
                    let nlpd = Stat::of(&at.iter().map(|a| a.nlpd).collect::<Vec<_>>());
                    let smse = Stat::of(&at.iter().map(|a| a.smse).collect::<Vec<_>>());
                    r.push(if nlpd.n == 0 {
                        String::new()
                    } else {
                        format!("{:.2} / {:.3} ({} runs)", nlpd.mean, smse.mean, nlpd.n)
                    });
                }
                r
            })
            .collect();
        let _ = writeln!(s, "### {}\n", task.name);
        s.push_str(&table(&header, &rows));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_method_adds_keys_and_may_not_set_the_task_s() {
        let mut task: toml::Table =
            toml::from_str("[env.system]\nkind = \"pendulum\"\n[task]\niterations = 2\n").unwrap();
        let method: toml::Table =
            toml::from_str("[model]\nkind = \"se_gp\"\n[task]\nstop_on_success = true\n").unwrap();
        merge(&mut task, &method, "").unwrap();
        assert_eq!(task["model"]["kind"].as_str(), Some("se_gp"));
        assert_eq!(task["task"]["iterations"].as_integer(), Some(2));
        let clash: toml::Table = toml::from_str("[task]\niterations = 3\n").unwrap();
        let err = merge(&mut task, &clash, "").unwrap_err().to_string();
        assert!(err.contains("`task.iterations`"), "{err}");
    }

    #[test]
    fn every_task_and_method_file_makes_a_valid_config() {
        let root = crate::experiments::workspace_root();
        for task in &TASKS {
            let base = read_table(&root.join(format!("configs/tasks/{}.toml", task.id))).unwrap();
            for (m, _) in METHODS {
                let mut t = base.clone();
                merge(
                    &mut t,
                    &read_table(&root.join(format!("configs/methods/{m}.toml"))).unwrap(),
                    "",
                )
                .unwrap();
                let text = toml::to_string(&t).unwrap();
                // Parsed, not validated: the Gymnasium task's checks start Python.
                let c: RunConfig = toml::from_str(&text).unwrap_or_else(|e| panic!("{} + {m}: {e}", task.id));
                if !matches!(c.env.system, envs::SystemConfig::Gymnasium(_)) {
                    c.validate().unwrap_or_else(|e| panic!("{} + {m}: {e}", task.id));
                }
            }
        }
    }
}
