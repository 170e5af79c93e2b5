//! The mountain-car learning runs that several experiments share (thesis
//! section 4-2): DKL-PILCO (`configs/mountain_car_dkl.toml`) and classic
//! PILCO (`configs/mountain_car_pilco.toml`, moment matching with an SE-GP),
//! from the nominal start `U[-0.6, -0.4]` (mc-efficiency, mc-reward,
//! mc-prediction, condition) or from `U[-0.1, 0.1]` (mc-robust-init,
//! mc-robust-noise, mc-policy-maps: the thesis's section 4-2-1 trains there).
//!
//! Runs are memoised per process in [`Ctx`](super::Ctx), run seeds in
//! parallel (rayon) behind a progress bar, and keep the policy after every
//! iteration so that the reward per iteration (Figure 4-3) can be measured
//! on the system. Evaluations ([`evaluate`]) use full Gymnasium episodes:
//! 200 decisions of 5 system steps, truncated by the system at 999 steps.

use std::sync::Arc;
use std::time::Instant;

use ad_core::Mat;
use ad_core::optim::Control;
use anyhow::{Context, Result, anyhow};
use envs::{StateRange, derive_seed};
use indicatif::{ProgressBar, ProgressStyle};
use pilco::{
    DynamicsModel, Features, IterationMetrics, Learner, ModelConfig, OptimizerConfig, PredictedTrajectory, RunConfig,
};
use policies::AnyPolicy;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::Ctx;

/// Decisions of an evaluation episode (x 5 system steps, the system stops
/// at its own limit of 999 steps).
pub const EVAL_DECISIONS: usize = 200;

/// The algorithm of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Deep-kernel model, unscented transform.
    Dkl,
    /// SE-GP model, moment matching.
    Pilco,
}

impl Method {
    /// Display name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Dkl => "DKL-PILCO",
            Method::Pilco => "PILCO",
        }
    }

    /// The shipped config file (relative to the workspace root).
    pub fn config_file(self) -> &'static str {
        match self {
            Method::Dkl => "configs/mountain_car_dkl.toml",
            Method::Pilco => "configs/mountain_car_pilco.toml",
        }
    }

    /// Palette colour in figures.
    pub fn colour(self) -> usize {
        match self {
            Method::Dkl => 0,
            Method::Pilco => 1,
        }
    }
}

/// The initial-position range of a run or an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Start {
    /// `U[-0.6, -0.4]`, the valley (Gymnasium's reset).
    Valley,
    /// `U[-0.1, 0.1]`.
    Centre,
}

impl Start {
    /// `(low, high)` of the position.
    pub fn range(self) -> (f64, f64) {
        match self {
            Start::Valley => (-0.6, -0.4),
            Start::Centre => (-0.1, 0.1),
        }
    }

    /// Display form.
    pub fn label(self) -> &'static str {
        match self {
            Start::Valley => "[-0.6, -0.4]",
            Start::Centre => "[-0.1, 0.1]",
        }
    }
}

/// One finished learning run.
#[derive(Debug)]
pub struct RunOutcome {
    /// The algorithm.
    pub method: Method,
    /// The seed.
    pub seed: u64,
    /// Where it trained from.
    pub start: Start,
    /// The config actually run.
    pub config: RunConfig,
    /// Per-iteration metrics (0 = the random trial).
    pub metrics: Vec<IterationMetrics>,
    /// The policy after each iteration (index 0: the initial policy).
    pub policies: Vec<AnyPolicy>,
    /// Every trial, random first.
    pub trials: Vec<envs::Trajectory>,
    /// The final policy's predicted trajectory under the last model.
    pub predicted: Option<PredictedTrajectory>,
    /// Wall time (s).
    pub seconds: f64,
}

impl RunOutcome {
    /// The features the policy sees.
    pub fn features(&self) -> Features {
        features_of(&self.config)
    }

    /// Model inputs `[z(x), u]` and targets `Delta` of every trial.
    pub fn training_data(&self) -> Result<(Mat<f64>, Mat<f64>)> {
        pilco::training_data(&self.features(), &self.trials).context("training pairs")
    }

    /// The run's model kind trained on every trial (the run's own last
    /// model saw all but the last), for the observation filter.
    pub fn model_of_all_trials(&self) -> Result<DynamicsModel> {
        let (x, y) = self.training_data()?;
        let (model, _) = DynamicsModel::train(&self.config.model, &x, &y, derive_seed(self.seed, 5000))
            .with_context(|| format!("training the filter's model (seed {})", self.seed))?;
        Ok(model)
    }

    /// The final policy.
    pub fn policy(&self) -> &AnyPolicy {
        self.policies.last().expect("a run keeps its initial policy")
    }

    /// What the run achieved, as `pilco summary` reads it from the
    /// metrics.
    pub fn summary(&self) -> pilco::summary::RunSummary {
        pilco::summary::RunSummary::from_metrics(&self.metrics)
    }

    /// The first learned trial (1-based count of all trials, the random
    /// ones included) that succeeded, if any.
    pub fn first_success(&self) -> Option<usize> {
        self.summary().trials_to_success
    }

    /// System steps (`repeat` per decision) up to and including the first
    /// successful trial.
    pub fn steps_to_success(&self, repeat: usize) -> Option<usize> {
        self.summary().steps_to_success.map(|s| s * repeat)
    }
}

/// The features of a config.
pub fn features_of(config: &RunConfig) -> Features {
    Features::new(
        config.planning.initial_mean.len(),
        &config.features.angles,
        &config.features.scale,
    )
}

/// The base config of a method (the shipped file, or the one given on the
/// command line), or why it is not available.
pub fn base_config(ctx: &Ctx, method: Method) -> std::result::Result<RunConfig, String> {
    let given = match method {
        Method::Dkl => ctx.configs.dkl.clone(),
        Method::Pilco => ctx.configs.pilco.clone(),
    };
    let path = given.unwrap_or_else(|| ctx.root.join(method.config_file()));
    if !path.exists() {
        return Err(format!("{} does not exist (yet)", path.display()));
    }
    RunConfig::from_file(&path).map_err(|e| format!("{} does not load: {e}", path.display()))
}

/// The config of one run: the method's file, the seed, the start range and,
/// in quick mode, fewer iterations, epochs and optimiser steps.
pub fn run_config(ctx: &Ctx, method: Method, start: Start, seed: u64) -> std::result::Result<RunConfig, String> {
    let mut c = base_config(ctx, method)?;
    c.seed = seed;
    if start == Start::Centre {
        let (lo, hi) = start.range();
        c.env.disturbances.initial_state = Some(StateRange {
            low: vec![lo, 0.0],
            high: vec![hi, 0.0],
        });
        c.planning.initial_mean = vec![0.5 * (lo + hi), 0.0];
    }
    if ctx.quick {
        shrink(&mut c);
    }
    Ok(c)
}

/// The quick-mode reduction of a config.
pub fn shrink(c: &mut RunConfig) {
    c.task.iterations = c.task.iterations.min(2);
    match &mut c.planning.optimiser {
        OptimizerConfig::Adam(a) => a.max_iters = a.max_iters.min(40),
        OptimizerConfig::Lbfgs(l) => l.max_iters = l.max_iters.min(15),
    }
    match &mut c.model {
        ModelConfig::Dkl(d) => d.dkl.training.epochs = d.dkl.training.epochs.min(150),
        ModelConfig::SeGp(_) => {}
    }
}

/// Runs one config to the end, keeping the policy after every iteration.
pub fn run_one(method: Method, start: Start, config: RunConfig) -> Result<RunOutcome> {
    let t0 = Instant::now();
    let seed = config.seed;
    let mut learner = Learner::new(config.clone(), None)
        .with_context(|| format!("{} seed {seed}: building the learner", method.name()))?;
    let mut policies = vec![learner.policy().clone()];
    while !learner.finished() {
        learner.iteration(&mut |_| Control::Continue).with_context(|| {
            format!(
                "{} seed {seed}, start {}: learning iteration",
                method.name(),
                start.label()
            )
        })?;
        policies.push(learner.policy().clone());
    }
    let model = learner.model().cloned();
    let predicted = match &model {
        Some(m) => Some(
            learner
                .predict(m)
                .with_context(|| format!("{} seed {seed}: predicting the final trajectory", method.name()))?,
        ),
        None => None,
    };
    Ok(RunOutcome {
        method,
        seed,
        start,
        config,
        metrics: learner.metrics().to_vec(),
        policies,
        trials: learner.trials().to_vec(),
        predicted,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// A predicted trajectory on file: means, covariances (row by row), rewards.
pub type CachedPrediction = (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>, Vec<f64>);

/// The file form of a predicted trajectory.
pub fn prediction_to_file(p: &PredictedTrajectory) -> CachedPrediction {
    (
        p.means.clone(),
        p.covs
            .iter()
            .map(|c| {
                (0..c.nrows())
                    .map(|i| (0..c.ncols()).map(|j| c[(i, j)]).collect())
                    .collect()
            })
            .collect(),
        p.rewards.clone(),
    )
}

/// A predicted trajectory from its file form (the condition numbers
/// recomputed from the covariances).
pub fn prediction_from_file((means, covs, rewards): CachedPrediction) -> PredictedTrajectory {
    let covs: Vec<ad_core::Mat<f64>> = covs
        .iter()
        .map(|c| ad_core::Mat::from_fn(c.len(), c.len(), |i, j| c[i][j]))
        .collect();
    let condition_numbers = covs
        .iter()
        .map(|c| ut::spectrum::spectrum(c.as_ref()).map_or(f64::NAN, |s| s.condition_number))
        .collect();
    PredictedTrajectory {
        means,
        covs,
        rewards,
        condition_numbers,
    }
}

/// The file form of a [`RunOutcome`] (`<out>/_runs/*.json`), so that a
/// later `reproduce` with the identical config reuses the run instead of
/// repeating it (the loop is deterministic given the config, so the
/// outcome is the same; the report then says the runs were reused).
#[derive(Serialize, Deserialize)]
struct CachedRun {
    config_toml: String,
    metrics: Vec<IterationMetrics>,
    policies: Vec<String>,
    trials: Vec<envs::Trajectory>,
    predicted: Option<CachedPrediction>,
    seconds: f64,
}

fn cache_path(ctx: &Ctx, method: Method, start: Start, seed: u64) -> std::path::PathBuf {
    let m = match method {
        Method::Dkl => "dkl",
        Method::Pilco => "pilco",
    };
    let s = match start {
        Start::Valley => "valley",
        Start::Centre => "centre",
    };
    let q = if ctx.quick { "_quick" } else { "" };
    ctx.out_root.join("_runs").join(format!("{m}_{s}_{seed}{q}.json"))
}

fn save_cached(ctx: &Ctx, r: &RunOutcome) -> Result<()> {
    let c = CachedRun {
        config_toml: r.config.to_toml().context("config as TOML")?,
        metrics: r.metrics.clone(),
        policies: r
            .policies
            .iter()
            .map(|p| p.to_json().map_err(|e| anyhow!("policy as JSON: {e}")))
            .collect::<Result<_>>()?,
        trials: r.trials.clone(),
        predicted: r.predicted.as_ref().map(prediction_to_file),
        seconds: r.seconds,
    };
    write_json(&cache_path(ctx, r.method, r.start, r.seed), &c)
}

fn load_cached(ctx: &Ctx, method: Method, start: Start, config: &RunConfig) -> Option<RunOutcome> {
    let c: CachedRun = read_json(&cache_path(ctx, method, start, config.seed))?;
    if c.config_toml != config.to_toml().ok()? {
        return None;
    }
    let policies = c
        .policies
        .iter()
        .map(|p| AnyPolicy::from_json(p).ok())
        .collect::<Option<Vec<_>>>()?;
    let predicted = c.predicted.map(prediction_from_file);
    Some(RunOutcome {
        method,
        seed: config.seed,
        start,
        config: config.clone(),
        metrics: c.metrics,
        policies,
        trials: c.trials,
        predicted,
        seconds: c.seconds,
    })
}

/// The runs of `method` from `start` for seeds `0..ctx.seeds` (memoised,
/// and reused from `<out>/_runs/` when the config is identical), or why
/// they cannot be made (config missing).
pub fn runs(ctx: &Ctx, method: Method, start: Start) -> Result<std::result::Result<Vec<Arc<RunOutcome>>, String>> {
    let configs: Vec<RunConfig> = match (0..ctx.seeds as u64)
        .map(|s| run_config(ctx, method, start, s))
        .collect::<std::result::Result<_, _>>()
    {
        Ok(c) => c,
        Err(why) => return Ok(Err(why)),
    };
    let mut missing = Vec::new();
    for c in configs {
        if ctx
            .cache
            .lock()
            .expect("run cache")
            .contains_key(&(method, start, c.seed))
        {
            continue;
        }
        match load_cached(ctx, method, start, &c).filter(|_| !ctx.fresh) {
            Some(r) => {
                ctx.reused.lock().expect("reuse log").push(r.seconds);
                ctx.cache
                    .lock()
                    .expect("run cache")
                    .insert((method, start, r.seed), Arc::new(r));
            }
            None => missing.push(c),
        }
    }
    if !missing.is_empty() {
        let bar = seed_bar(missing.len(), format!("{} from {}", method.name(), start.label()))?;
        let done: Vec<Result<RunOutcome>> = missing
            .into_par_iter()
            .map(|c| {
                let r = run_one(method, start, c);
                bar.inc(1);
                r
            })
            .collect();
        bar.finish_and_clear();
        let mut cache = ctx.cache.lock().expect("run cache");
        for r in done {
            let r = r?;
            save_cached(ctx, &r)?;
            cache.insert((method, start, r.seed), Arc::new(r));
        }
    }
    let cache = ctx.cache.lock().expect("run cache");
    Ok(Ok((0..ctx.seeds as u64)
        .map(|s| cache[&(method, start, s)].clone())
        .collect()))
}

/// The progress bar over `len` seeds, titled `message`.
pub fn seed_bar(len: usize, message: String) -> Result<ProgressBar> {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} seeds, {elapsed}")
            .map_err(|e| anyhow!("progress bar template: {e}"))?
            .progress_chars("=> "),
    );
    bar.set_message(message);
    Ok(bar)
}

/// One evaluation episode's outcome.
#[derive(Debug, Clone, Copy)]
pub struct Episode {
    /// The environment's return.
    pub ret: f64,
    /// Whether the goal was reached.
    pub success: bool,
}

/// Disturbances of an evaluation.
#[derive(Debug, Clone, Copy, Default)]
pub struct Noise {
    /// Half-width of the uniform action noise.
    pub action: f64,
    /// Half-width of the uniform observation noise.
    pub observation: f64,
    /// Multipliers of `observation` on (position, velocity); `None`: both 1.
    pub observation_weights: Option<[f64; 2]>,
}

/// Runs `policy` for `episodes` full episodes from `start` with `noise`;
/// episode `e` resets with seed `derive_seed(seed, 900_000 + e)` (as
/// `pilco eval`), the noise generators are seeded by `seed`. With a
/// `filter` model the policy acts on the state filtered by it
/// ([`pilco::BeliefFilter`], as `pilco eval --filter`).
pub fn trajectories(
    config: &RunConfig,
    policy: &AnyPolicy,
    start: Start,
    noise: Noise,
    episodes: usize,
    seed: u64,
    filter: Option<&DynamicsModel>,
) -> Result<Vec<envs::Trajectory>> {
    let mut c = config.clone();
    let d = &mut c.env.disturbances;
    let (lo, hi) = start.range();
    d.initial_state = Some(StateRange {
        low: vec![lo, 0.0],
        high: vec![hi, 0.0],
    });
    d.action_noise = noise.action;
    d.observation_noise = noise.observation;
    d.observation_noise_weights = noise.observation_weights.map(|w| w.to_vec());
    d.noise_seed = derive_seed(seed, 77);
    d.episode_length = None;
    let mut env = c.env.build().context("building the evaluation environment")?;
    let features = features_of(config);
    let mut filter = filter
        .map(|m| pilco::BeliefFilter::for_config(m, &features, &c))
        .transpose()
        .context("building the observation filter")?;
    (0..episodes)
        .map(|e| {
            let episode_seed = derive_seed(seed, 900_000 + e as u64);
            match filter.as_mut() {
                Some(f) => pilco::run_filtered_policy_on(env.as_mut(), policy, f, episode_seed, EVAL_DECISIONS),
                None => pilco::run_policy_on(env.as_mut(), policy, &features, episode_seed, EVAL_DECISIONS),
            }
            .with_context(|| format!("evaluation episode {e} (seed {seed})"))
        })
        .collect()
}

/// `count` rollouts of `policy` on `env`, `steps` decisions each (the
/// system may end one sooner), rollout `k` reset with seed `seed_of(k)`;
/// `what` names a failed rollout.
pub fn policy_rollouts(
    env: &mut dyn envs::Env,
    policy: &AnyPolicy,
    features: &Features,
    count: usize,
    steps: usize,
    seed_of: impl Fn(usize) -> u64,
    what: &str,
) -> Result<Vec<envs::Trajectory>> {
    (0..count)
        .map(|k| pilco::run_policy_on(env, policy, features, seed_of(k), steps).with_context(|| format!("{what} {k}")))
        .collect()
}

/// The value kept as JSON at `path`, if the file is there and parses.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// Keeps `value` as JSON at `path` (its directory made if needed).
pub fn write_json<T: Serialize>(path: &std::path::Path, value: &T) -> Result<()> {
    let dir = path.parent().context("the file's directory")?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let text = serde_json::to_string(value).context("serialising to JSON")?;
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// [`trajectories`], summarised.
pub fn evaluate(
    config: &RunConfig,
    policy: &AnyPolicy,
    start: Start,
    noise: Noise,
    episodes: usize,
    seed: u64,
    filter: Option<&DynamicsModel>,
) -> Result<Vec<Episode>> {
    Ok(trajectories(config, policy, start, noise, episodes, seed, filter)?
        .into_iter()
        .map(|t| Episode {
            ret: t.total_reward(),
            success: t.terminated,
        })
        .collect())
}

/// Returns of many evaluations in parallel: one job per item.
pub fn par_returns<T: Sync>(
    items: &[T],
    f: impl Fn(&T) -> Result<Vec<Episode>> + Sync + Send,
) -> Result<Vec<Vec<Episode>>> {
    items.par_iter().map(f).collect()
}
