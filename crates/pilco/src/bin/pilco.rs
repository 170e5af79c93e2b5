//! The `pilco` program: `pilco run` (also draws `returns.{png,svg}` in the
//! run directory), `pilco eval`, `pilco predict`, `pilco sweep`, `pilco
//! summary`.
//!
//! Any error is one line on standard error and exit code 2; a sweep whose
//! every cell ran but some failed ends with exit code 1.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use ad_core::optim::Control;
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use pilco::{Event, IterationMetrics, Learner, PilcoError, RunConfig, RunDir, Stage};

#[derive(Parser, Debug)]
#[command(
    name = "pilco",
    version,
    about = "Data-efficient model-based RL: DKL-PILCO and PILCO"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// A cluster script `pilco sweep --emit` writes.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum Emit {
    /// A Slurm job array (`slurm.sh`), one array task per cell.
    Slurm,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Learn a policy (no config: the default mountain-car run).
    Run {
        /// The TOML config.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Overrides the config's seed.
        #[arg(long)]
        seed: Option<u64>,
        /// The run directory (default `runs/<config name>-<seed>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Continue the run in `--out`.
        #[arg(long)]
        resume: bool,
    },
    /// Run the learned policy of a run directory on the system.
    Eval {
        /// The run directory.
        #[arg(long)]
        run: PathBuf,
        /// Number of episodes.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Decisions per episode (default: the task's `episode_steps`, the
        /// length of a learned trial). The system's own time limit still
        /// ends an episode (mountain car: 999 system steps), so a large
        /// value runs full Gymnasium episodes, as the thesis scores them.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        decisions: Option<u64>,
        /// Half-width of uniform action noise.
        #[arg(long)]
        action_noise: Option<f64>,
        /// Half-width of uniform observation noise (the policy reads each
        /// noisy observation clipped to the system's own observation box).
        #[arg(long)]
        obs_noise: Option<f64>,
        /// Per-coordinate multipliers of `--obs-noise`, one per observation
        /// (e.g. `1 0`: noise on the position only).
        #[arg(long, num_args = 1.., allow_negative_numbers = true)]
        obs_noise_weights: Option<Vec<f64>>,
        /// Initial-state range of the first state coordinate (the others keep
        /// the system's reset), as `A B`.
        #[arg(long, num_args = 2, allow_negative_numbers = true)]
        init_range: Option<Vec<f64>>,
        /// Act on the state filtered by the run's model (a Kalman update of
        /// the model's prediction by each observation, the noise variance
        /// that of `--obs-noise`) instead of on the raw observation.
        #[arg(long)]
        filter: bool,
    },
    /// Every cell of a sweep file (base configs x a grid of overrides x
    /// seeds), each an ordinary run directory under one sweep directory;
    /// rerun, it skips finished cells and resumes interrupted ones. Ends
    /// with the sweep's summary (`summary.{csv,md}`, `learning_curves.*`).
    Sweep {
        /// The sweep file (TOML; docs/sweeps.md).
        file: PathBuf,
        /// The sweep directory (default `sweeps/<file name>`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Cells run side by side, each in its share of the cores.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        jobs: u64,
        /// Write a cluster script over the cells instead of running them.
        #[arg(long, value_enum)]
        emit: Option<Emit>,
    },
    /// Aggregates run and sweep directories: one row per setting (runs
    /// whose configs differ only by the seed) in `summary.csv` and
    /// `summary.md`, and `learning_curves.{png,svg}`.
    Summary {
        /// Run directories, or directories holding them (searched below).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the files go (default: the one directory given).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Multi-step prediction of a run's model and policy against fresh real
    /// rollouts: writes `prediction.csv` and `prediction.{png,svg}` into the
    /// run directory.
    Predict {
        /// The run directory.
        #[arg(long)]
        run: PathBuf,
        /// Number of real rollouts.
        #[arg(long, default_value_t = 5)]
        episodes: usize,
        /// Seed of the real rollouts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            config,
            seed,
            out,
            resume,
        } => run(config, seed, out, resume).map(|()| Outcome::Complete),
        Command::Eval {
            run,
            episodes,
            decisions,
            action_noise,
            obs_noise,
            obs_noise_weights,
            init_range,
            filter,
        } => eval(
            run,
            episodes,
            decisions,
            Disturbance {
                action_noise,
                obs_noise,
                obs_noise_weights,
                init_range,
            },
            filter,
        )
        .map(|()| Outcome::Complete),
        Command::Predict { run, episodes, seed } => predict(run, episodes, seed).map(|()| Outcome::Complete),
        Command::Sweep { file, out, jobs, emit } => sweep(file, out, jobs, emit),
        Command::Summary { dirs, out } => summarise(dirs, out).map(|()| Outcome::Complete),
    };
    match result {
        Ok(Outcome::Complete) => ExitCode::SUCCESS,
        Ok(Outcome::CellsFailed) => ExitCode::from(1),
        Err(e) => {
            eprintln!("pilco: {e}");
            ExitCode::from(2)
        }
    }
}

/// How a command that did not fail ended.
enum Outcome {
    /// Everything asked was done.
    Complete,
    /// A sweep ran every cell, and some failed.
    CellsFailed,
}

fn sweep(file: PathBuf, out: Option<PathBuf>, jobs: u64, emit: Option<Emit>) -> Result<Outcome, PilcoError> {
    let name = file
        .file_stem()
        .map_or("sweep".to_string(), |s| s.to_string_lossy().into_owned());
    let dir = out.unwrap_or_else(|| PathBuf::from("sweeps").join(name));
    let sweep = pilco::sweep::Sweep::from_file(&file, &dir)?;
    if let Some(Emit::Slurm) = emit {
        let program = std::env::current_exe().map_err(|source| PilcoError::Io {
            path: PathBuf::from("<the pilco program>"),
            source,
        })?;
        let script = sweep.emit_slurm(&program)?;
        println!(
            "wrote {} ({} cells, cells.txt and their configs beside it); submit with:\n{}",
            script.display(),
            sweep.cells().len(),
            sweep.sbatch_line()
        );
        return Ok(Outcome::Complete);
    }
    let jobs = usize::try_from(jobs).unwrap_or(usize::MAX);
    let total = sweep.cells().len();
    eprintln!(
        "pilco: sweep of {total} cells in {}, {jobs} side by side",
        sweep.dir().display()
    );
    let done = std::sync::atomic::AtomicUsize::new(0);
    let report = sweep.run(jobs, &|cell, status| {
        let k = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        println!("[{k}/{total}] {}: {status}", cell.name);
    })?;
    let runs = pilco::summary::read_runs(&[sweep.dir().to_path_buf()])?;
    let settings = pilco::summary::settings(&runs);
    pilco::summary::write(sweep.dir(), &settings)?;
    print!("{}", pilco::summary::to_markdown(&settings));
    println!(
        "sweep done in {:.1} s; summary in {}",
        report.seconds,
        sweep.dir().join("summary.{csv,md}").display()
    );
    match report.failed() {
        0 => Ok(Outcome::Complete),
        n => {
            eprintln!(
                "pilco: {n} of {total} cells failed (each says why in <cell>.failed); rerun the sweep to retry them"
            );
            Ok(Outcome::CellsFailed)
        }
    }
}

fn summarise(dirs: Vec<PathBuf>, out: Option<PathBuf>) -> Result<(), PilcoError> {
    let out = match (out, dirs.as_slice()) {
        (Some(o), _) => o,
        (None, [one]) => one.clone(),
        (None, _) => return Err(PilcoError::value("--out", "is needed with more than one directory")),
    };
    let runs = pilco::summary::read_runs(&dirs)?;
    if runs.is_empty() {
        return Err(PilcoError::RunDir {
            path: dirs[0].clone(),
            message: "holds no run directory (none below it has a run.json)".into(),
        });
    }
    let settings = pilco::summary::settings(&runs);
    pilco::summary::write(&out, &settings)?;
    print!("{}", pilco::summary::to_markdown(&settings));
    println!(
        "{} runs in {} settings; wrote {}",
        runs.len(),
        settings.len(),
        out.join("summary.{csv,md}, learning_curves.{png,svg}").display()
    );
    Ok(())
}

fn summary(m: &IterationMetrics) -> String {
    format!(
        "iteration {:>2}: real return {:>9.3}  predicted {:>8}  success {:<5}  data {:>5}  {:>7.2} s{}{}{}",
        m.iteration,
        m.real_return,
        m.predicted_return.map_or("-".to_string(), |p| format!("{p:.3}")),
        m.success,
        m.data_size,
        m.seconds,
        if m.kept_previous_policy {
            "  (kept the previous policy)"
        } else {
            ""
        },
        match m.policy_failures.len() {
            0 => String::new(),
            k => format!("  ({k} optimisation start(s) failed; metrics.json says why)"),
        },
        if m.model_failure.is_some() {
            "  (the model training failed: the previous model was used; metrics.json says why)"
        } else {
            ""
        }
    )
}

fn run(config: Option<PathBuf>, seed: Option<u64>, out: Option<PathBuf>, resume: bool) -> Result<(), PilcoError> {
    let started = Instant::now();
    let name = config
        .as_ref()
        .and_then(|p| p.file_stem())
        .map_or("default".to_string(), |s| s.to_string_lossy().into_owned());
    let mut learner = if resume {
        let out = out.ok_or_else(|| PilcoError::value("--resume", "needs --out naming the run directory"))?;
        Learner::resume(RunDir::open(&out)?)?
    } else {
        let mut cfg = match &config {
            Some(path) => RunConfig::from_file(path)?,
            None => RunConfig::mountain_car_dkl(),
        };
        if let Some(s) = seed {
            cfg.seed = s;
        }
        let out = out.unwrap_or_else(|| PathBuf::from(format!("runs/{name}-{}", cfg.seed)));
        // The learner first: a config that cannot run (a dimension the
        // system does not have) writes nothing.
        let learner = Learner::new(cfg, None)?;
        let dir = RunDir::create(&out)?;
        eprintln!("pilco: writing to {}", dir.path().display());
        learner.with_run_dir(dir)?
    };
    let bar = ProgressBar::hidden();
    let style =
        ProgressStyle::with_template("{prefix} {spinner} {msg}").unwrap_or_else(|_| ProgressStyle::default_spinner());
    let visible = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let bar = if visible {
        ProgressBar::new_spinner().with_style(style)
    } else {
        bar
    };
    // Model training runs on worker threads: its progress reaches the bar
    // (which is thread-safe) through the learner's model observer.
    let model_bar = bar.clone();
    learner.set_model_observer(move |p| {
        model_bar.set_message(format!(
            "model training: output {} step {:>4}: objective {:.4}",
            p.output, p.step, p.objective
        ));
        model_bar.tick();
    });
    let mut observer = |e: Event<'_>| {
        match e {
            Event::Stage { iteration, stage } => {
                bar.set_prefix(format!("iteration {iteration}"));
                bar.set_message(stage.to_string());
                if stage == Stage::PolicyOptimisation {
                    bar.set_message("policy optimisation");
                }
            }
            Event::PolicyProgress { start, progress, .. } => {
                bar.set_message(format!(
                    "policy optimisation (start {start}) step {:>4}: predicted J = {:.4}",
                    progress.iteration, progress.value
                ));
                bar.tick();
            }
            Event::Iteration(m) => {
                bar.suspend(|| println!("{}", summary(m)));
            }
        }
        Control::Continue
    };
    learner.run(None, &mut observer)?;
    bar.finish_and_clear();
    if let Some(dir) = learner.run_dir() {
        pilco::figures::returns_figure(&dir.file("returns"), learner.metrics())?;
    }
    let solved = learner.metrics().iter().skip(1).filter(|m| m.success).count();
    println!(
        "done: {} iterations, {} successful trials, {:.1} s wall time",
        learner.metrics().len().saturating_sub(1),
        solved,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn predict(run: PathBuf, episodes: usize, seed: u64) -> Result<(), PilcoError> {
    let dir = RunDir::open(&run)?;
    let mut learner = Learner::resume(dir)?;
    let cmp = learner.compare_prediction(episodes, seed)?;
    let dir = RunDir::open(&run)?;
    dir.write_atomic("prediction.csv", cmp.to_csv().as_bytes())?;
    let d = cmp.predicted.means.first().map_or(0, Vec::len);
    let labels: Vec<String> = (0..d).map(|k| format!("observation {k}")).collect();
    pilco::figures::prediction_figure(
        &dir.file("prediction"),
        &labels,
        &cmp.predicted,
        &cmp.real_observations(),
        cmp.dt,
    )?;
    let predicted_return: f64 = cmp.predicted.rewards.iter().skip(1).sum();
    println!(
        "{} steps predicted (predicted return {predicted_return:.3}); {:.1}% of the real observations of {} rollouts inside the 95% band; wrote {}",
        cmp.predicted.means.len().saturating_sub(1),
        100.0 * cmp.coverage(),
        cmp.real.len(),
        dir.file("prediction.{csv,png,svg}").display()
    );
    Ok(())
}

/// What `pilco eval` changes about the run's environment.
struct Disturbance {
    action_noise: Option<f64>,
    obs_noise: Option<f64>,
    obs_noise_weights: Option<Vec<f64>>,
    init_range: Option<Vec<f64>>,
}

fn eval(
    run: PathBuf,
    episodes: usize,
    decisions: Option<u64>,
    disturbance: Disturbance,
    filter: bool,
) -> Result<(), PilcoError> {
    let Disturbance {
        action_noise,
        obs_noise,
        obs_noise_weights,
        init_range,
    } = disturbance;
    let dir = RunDir::open(&run)?;
    let learner = Learner::resume(dir)?;
    let mut config = learner.config().clone();
    let d = &mut config.env.disturbances;
    if let Some(a) = action_noise {
        d.action_noise = a;
    }
    if let Some(o) = obs_noise {
        d.observation_noise = o;
    }
    if let Some(w) = obs_noise_weights {
        d.observation_noise_weights = Some(w);
    }
    let mut env_probe = config.env.build()?;
    if let Some(r) = init_range {
        let state = env_probe.reset(0)?;
        let _ = state;
        let mut low = env_probe.state().to_vec();
        let mut high = low.clone();
        low[0] = r[0];
        high[0] = r[1];
        config.env.disturbances.initial_state = Some(envs::StateRange { low, high });
    }
    let mut env = config.env.build()?;
    let mut filter = if filter {
        Some(pilco::BeliefFilter::for_config(
            learner.trained_model()?,
            learner.features(),
            &config,
        )?)
    } else {
        None
    };
    let steps = match decisions {
        // Clamped only on a target whose usize is narrower than u64.
        Some(d) => usize::try_from(d).unwrap_or(usize::MAX),
        None => config.task.episode_steps,
    };
    let mut returns = Vec::with_capacity(episodes);
    let mut successes = 0;
    for e in 0..episodes {
        let seed = envs::derive_seed(config.seed, 900_000 + e as u64);
        let trial = match filter.as_mut() {
            Some(f) => pilco::run_filtered_policy_on(env.as_mut(), learner.policy(), f, seed, steps)?,
            None => pilco::run_policy_on(env.as_mut(), learner.policy(), learner.features(), seed, steps)?,
        };
        successes += usize::from(pilco::succeeded(&config.success_test(), &trial));
        returns.push(trial.total_reward());
    }
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let sd = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    println!(
        "{episodes} episodes of at most {steps} decisions: return {mean:.3} +- {sd:.3} (sd), {successes} successful"
    );
    Ok(())
}
