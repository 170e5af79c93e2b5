//! Thesis Figures 4-14 and 4-15: numerical stability, measured by the
//! condition number `lambda_max / lambda_min` of the predicted state
//! covariance `S_t` (`ut::spectrum`, via `pilco::Planner::predict`).
//!
//! - Figure 4-14 (a): along the horizon of the final policy's prediction,
//!   after model and policy optimisation (every seed of the nominal runs).
//! - Figure 4-14 (b): the largest condition number along the horizon at
//!   every step of one policy optimisation (seed 0, first learning
//!   iteration: the model of the random trial, the initial policy, Adam).
//! - Figure 4-15: along the horizon when the model's likelihood noise is
//!   fixed at several levels (the model retrained on seed 0's final data,
//!   the final policy kept).
//! - Where the condition numbers come from: each final policy's belief
//!   predicted by the run's propagation, against a deterministic
//!   Gauss-Hermite propagation and Monte Carlo through the same model, and
//!   Monte Carlo on the system itself.

use ad_core::Mat;
use ad_core::Tape;
use ad_core::optim::{AdamConfig, AdamState, Control};
use anyhow::{Context, Result, anyhow};
use envs::derive_seed;
use pilco::RunConfig;
use pilco::{
    DynamicsModel, Learner, ModelConfig, ModelStage, OptimizerConfig, PolicyStage, PropagationConfig, StagePoints,
    UtPropagationConfig,
};
use policies::{AnyPolicy, Policy};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

use super::Ctx;
use super::runs::{Method, RunOutcome, Start, features_of, run_config, runs};
use crate::output::{OutDir, Section, figure, mean_sd, table};
use crate::plot::{Figure, LinePlot, Panel, Series, Style};
use envs::standard_normal as normal;

/// The largest condition number along the horizon of `policy` under
/// `model`: of `S_t` itself and in the scaled coordinates `x / scale`.
fn max_condition(
    learner: &Learner,
    model: &DynamicsModel,
    policy: &policies::AnyPolicy,
    scale: &[f64],
    tape: &mut Tape,
) -> Result<(f64, f64)> {
    let pred = learner
        .planner(model)
        .predict(tape, policy)
        .map_err(|e| anyhow!("predicting during policy optimisation: {e}"))?;
    let scaled = scaled_conditions(&pred.covs, scale);
    Ok((
        max_over(&pred.condition_numbers, pred.condition_numbers.len()),
        max_over(&scaled, scaled.len()),
    ))
}

/// Figure 4-14 (b): the max condition number at each Adam step of the first
/// policy optimisation of seed 0.
/// `(step, max condition number, the same in scaled coordinates, predicted
/// return)` per Adam step, or why the method's config is not available.
type OptimisationTrace = std::result::Result<Vec<(f64, f64, f64, f64)>, String>;

fn during_optimisation(ctx: &Ctx, method: Method) -> Result<OptimisationTrace> {
    let config = match run_config(ctx, method, Start::Valley, 0) {
        Ok(c) => c,
        Err(why) => return Ok(Err(why)),
    };
    let adam = match &config.planning.optimiser {
        OptimizerConfig::Adam(a) => a.clone(),
        OptimizerConfig::Lbfgs(_) => AdamConfig {
            learning_rate: 0.05,
            max_iters: if ctx.quick { 40 } else { 150 },
            ..AdamConfig::default()
        },
    };
    let mut learner = Learner::new(config.clone(), None).context("building the learner")?;
    learner
        .iteration(&mut |_| Control::Continue)
        .context("the random trial")?;
    let (x, y) = learner.training_data().context("training data")?;
    let (model, _) = DynamicsModel::train(&config.model, &x, &y, derive_seed(config.seed, 3001))
        .context("training the first model")?;
    let mut policy = learner.policy().clone();
    let mut theta = policy.params();
    let mut grad = vec![0.0; theta.len()];
    let mut state = AdamState::new(theta.len());
    let (mut tape, mut tape2) = (Tape::new(), Tape::new());
    let mut out = Vec::new();
    // With turned or random points the optimisation draws them as a run's
    // does (the planner's default rotation seed).
    let rotate = matches!(&config.propagation, PropagationConfig::Ut(u) if u.draws_points());
    for it in 0..adam.max_iters {
        let draw = rotate.then_some(it as u64 + 1);
        let j = match learner
            .planner(&model)
            .objective_turned(&mut tape, &policy, &theta, Some(&mut grad), draw)
        {
            Ok(j) => j,
            Err(e) => return Ok(Err(format!("the objective failed at step {it}: {e}"))),
        };
        policy.set_params(&theta).context("setting policy parameters")?;
        let (c, c_scaled) = match max_condition(&learner, &model, &policy, &config.features.scale, &mut tape2) {
            Ok(c) => c,
            Err(e) => return Ok(Err(format!("the prediction failed at step {it}: {e}"))),
        };
        out.push((it as f64, c, c_scaled, j));
        grad.iter_mut().for_each(|g| *g = -*g);
        state
            .step(&adam, adam.learning_rate, &mut theta, &mut grad)
            .context("Adam step")?;
    }
    Ok(Ok(out))
}

/// Figure 4-15: condition numbers along the horizon for fixed noise levels.
/// Per noise level: the condition numbers along the horizon, or why the
/// prediction failed (a failure is a finding here, not an error).
type NoiseSweep = Vec<(f64, std::result::Result<Vec<f64>, String>)>;

fn versus_noise(ctx: &Ctx, r: &RunOutcome, levels: &[f64]) -> Result<NoiseSweep> {
    // Only its features, reward and planning settings are used: the model
    // and policy come from the finished run.
    let learner = Learner::new(closed_loop(&r.config), None).context("building the learner")?;
    let (x, y) = r.training_data()?;
    let mut out = Vec::new();
    for &level in levels {
        let mut mc = r.config.model.clone();
        match &mut mc {
            ModelConfig::Dkl(d) => {
                d.dkl.initial.noise_variance = Some(level);
                d.dkl.fixed.noise_variance = true;
                if ctx.quick {
                    d.dkl.training.epochs = d.dkl.training.epochs.min(150);
                }
            }
            ModelConfig::SeGp(g) => {
                g.gp.initial.noise_variance = Some(level);
                g.gp.fixed.noise_variance = true;
            }
        }
        let (model, _) = DynamicsModel::train(&mc, &x, &y, derive_seed(r.seed, 3000 + r.metrics.len() as u64))
            .with_context(|| format!("training with noise variance {level:e}"))?;
        let mut tape = Tape::new();
        let pred = learner
            .planner(&model)
            .predict(&mut tape, r.policy())
            .map(|p| p.condition_numbers)
            .map_err(|e| e.to_string());
        out.push((level, pred));
    }
    Ok(out)
}

/// The condition number of `S` in the scaled coordinates `x_i / scale_i`
/// the policy and model see (`diag(1/scale) S diag(1/scale)`).
fn scaled_condition(s: &ad_core::Mat<f64>, scale: &[f64]) -> f64 {
    let k = |i: usize| scale.get(i).copied().unwrap_or(1.0);
    let m = ad_core::Mat::from_fn(s.nrows(), s.ncols(), |i, j| s[(i, j)] / (k(i) * k(j)));
    ut::spectrum::spectrum(m.as_ref()).map_or(f64::NAN, |sp| sp.condition_number)
}

/// [`scaled_condition`] of each of `covs`.
fn scaled_conditions(covs: &[ad_core::Mat<f64>], scale: &[f64]) -> Vec<f64> {
    covs.iter().map(|c| scaled_condition(c, scale)).collect()
}

/// `config` with the initial belief `var * I` in the scaled coordinates,
/// `var` the belief's position variance in scaled units, so that the belief
/// has its position spread in every scaled coordinate (the DKL default's
/// own belief is this one; the PILCO config's has almost no velocity
/// spread and is nearly singular). GPflow PILCO's
/// mountain-car example likewise starts from the identity in its
/// standardised coordinates; the thesis gives no initial covariance.
fn isotropic_config(config: &RunConfig) -> RunConfig {
    let scale = &config.features.scale;
    let k = |i: usize| scale.get(i).copied().unwrap_or(1.0);
    let var = config.planning.initial_cov[0][0] / (k(0) * k(0));
    let mut c = config.clone();
    let d = c.planning.initial_mean.len();
    c.planning.initial_cov = (0..d)
        .map(|i| (0..d).map(|j| if i == j { var * k(i) * k(i) } else { 0.0 }).collect())
        .collect();
    c
}

/// Condition numbers along the horizon by a propagation made only for some
/// runs: `None` when not made, the error when it failed.
type OptionalTrace = Option<std::result::Result<Vec<f64>, String>>;

/// Condition numbers (scaled coordinates) along the horizon of a seed's
/// final policy from one initial belief, seven ways.
struct BeliefTraces {
    /// Predicted by the run's propagation (UT or moment matching) under the
    /// model trained on all the run's trials, or why the prediction failed.
    predicted: std::result::Result<Vec<f64>, String>,
    /// Predicted by the thesis's Algorithm 3 as printed (sigma points
    /// through the policy, its (3-24) to (3-26) uncorrected, no model
    /// variance) under the same model and policy: the propagation the
    /// thesis's own condition numbers describe. `None` unless the run's
    /// propagation is the unscented transform.
    thesis_algorithm3: OptionalTrace,
    /// Predicted by the run's two-stage step with the model stage's points
    /// replaced by the 3-point Gauss-Hermite product rule over the joint
    /// Gaussian of state and action (27 points for mountain car instead of
    /// the UT's 7): what more points over the same Gaussian change. `None`
    /// unless the run's propagation is the two-stage unscented step.
    joint_gauss_hermite: OptionalTrace,
    /// The deterministic propagation of [`gauss_hermite_covariances`] (3
    /// points per dimension) under the same model's mean.
    gauss_hermite: Vec<f64>,
    /// The Gaussian propagation of [`gaussian_closure_covariances`]: one
    /// Gaussian per decision, its step's moments by Monte Carlo through the
    /// same model's mean.
    gaussian_closure: Vec<f64>,
    /// Monte Carlo through the same model's mean: starts drawn from the
    /// belief, each moved by the predicted mean change under the policy.
    through_model: Vec<f64>,
    /// Monte Carlo on the system itself, up to the first decision at which
    /// a start reaches the goal (its episode ends there).
    system: Vec<f64>,
}

/// The goal position of mountain car: episodes end there, so the model has
/// no data beyond it and its prediction past it describes no real state.
const GOAL_POSITION: f64 = 0.45;

/// Starts drawn for the Monte Carlo condition numbers.
const MC_SAMPLES: usize = 2000;

/// [`BeliefTraces`] of `r`'s final policy from the belief of `config`
/// (`r`'s own config, or one with another initial belief).
fn belief_traces(
    ctx: &Ctx,
    r: &RunOutcome,
    config: &RunConfig,
    model: &DynamicsModel,
    stream: u64,
) -> Result<BeliefTraces> {
    let scale = &config.features.scale;
    let conditions = |covs: &[Mat<f64>]| scaled_conditions(covs, scale);
    let samples = if ctx.quick { 200 } else { MC_SAMPLES };
    let starts = draw_starts(config, samples, derive_seed(r.seed, stream))?;
    let system = conditions(&system_covariances(config, r.policy(), &starts)?);
    let through_model = conditions(&model_covariances(config, model, r.policy(), starts)?);
    let gauss_hermite = conditions(&gauss_hermite_covariances(config, model, r.policy(), 3)?);
    let gaussian_closure = conditions(&gaussian_closure_covariances(
        config,
        model,
        r.policy(),
        samples,
        derive_seed(r.seed, stream + 100),
    )?);
    let predict = |config: &RunConfig| -> Result<std::result::Result<Vec<f64>, String>> {
        // Only its features, reward, propagation and planning settings are used.
        let learner = Learner::new(config.clone(), None).context("building the learner")?;
        let mut tape = Tape::new();
        Ok(learner
            .planner(model)
            .predict(&mut tape, r.policy())
            .map(|p| conditions(&p.covs))
            .map_err(|e| e.to_string()))
    };
    let closed = closed_loop(config);
    let predicted = predict(&closed)?;
    let thesis_algorithm3 = thesis_propagation(&closed).map(|c| predict(&c)).transpose()?;
    let joint_gauss_hermite = joint_gauss_hermite_propagation(&closed)
        .map(|c| predict(&c))
        .transpose()?;
    Ok(BeliefTraces {
        predicted,
        thesis_algorithm3,
        joint_gauss_hermite,
        gauss_hermite,
        gaussian_closure,
        through_model,
        system,
    })
}

/// `config` with the policy reading the state itself, as in the real
/// trials: the final policy's prediction set beside the system's own (a
/// noisy reading shapes the optimisation only; the trace during the
/// optimisation, Figure 4-14 (b), keeps the optimiser's own).
fn closed_loop(config: &RunConfig) -> RunConfig {
    RunConfig {
        planning: config.planning.reading_the_state(),
        ..config.clone()
    }
}

/// `config` with its unscented propagation replaced by the thesis's
/// Algorithm 3 as printed (sigma-point policy stage, uncorrected, no model
/// variance), or `None` when `config` does not propagate by the UT.
fn thesis_propagation(config: &RunConfig) -> Option<RunConfig> {
    // Its policy reads the state itself.
    let mut c = closed_loop(config);
    match &mut c.propagation {
        PropagationConfig::Ut(u) => {
            *u = UtPropagationConfig {
                policy_stage: PolicyStage::ThesisAlgorithm3(ut::UtParams::default()),
                model_stage: ModelStage::default(),
                model_variance: false,
                ..*u
            };
            Some(c)
        }
        PropagationConfig::MomentMatching(_) => None,
    }
}

/// `config` with the model stage of its two-stage unscented step on the
/// 3-point Gauss-Hermite product rule over the joint Gaussian of state and
/// action, or `None` when `config` does not propagate by that step.
fn joint_gauss_hermite_propagation(config: &RunConfig) -> Option<RunConfig> {
    let mut c = config.clone();
    match &mut c.propagation {
        PropagationConfig::Ut(u) if u.step_config().scheme == ut::Scheme::TwoStage => {
            let points = StagePoints::GaussHermite {
                points_per_dim: 3,
                rotate: false,
            };
            match &mut u.model_stage {
                ModelStage::State(s) => s.points = points,
                ModelStage::Features(f) => f.points = points,
            }
            Some(c)
        }
        _ => None,
    }
}

/// `(from the run's belief, from the isotropic one)` for one seed, under
/// the run's model kind trained on all its trials.
fn seed_traces(ctx: &Ctx, r: &RunOutcome) -> Result<(BeliefTraces, BeliefTraces)> {
    let model = r.model_of_all_trials()?;
    Ok((
        belief_traces(ctx, r, &r.config, &model, 6100)?,
        belief_traces(ctx, r, &isotropic_config(&r.config), &model, 6101)?,
    ))
}

/// The per-seed maxima before the goal, in this order: predicted,
/// Gauss-Hermite over the state, Gaussian closure, through the model, the
/// system, the thesis's Algorithm 3, Gauss-Hermite over the joint Gaussian.
type BeforeGoal = [f64; 7];

/// What the means of the per-seed maxima ([`BeforeGoal`]) say about the
/// prediction.
fn closure_reading(m: &BeforeGoal) -> String {
    let (predicted, state_rule, closure, monte_carlo, joint_rule) = (m[0], m[1], m[2], m[3], m[6]);
    if predicted <= 1.5 * monte_carlo {
        return "The unscented prediction keeps the spread the closed loop has: the model and the \
                propagation agree with Monte Carlo."
            .into();
    }
    let gaussian = format!(
        "The model is not what makes S_t ill-conditioned, the propagation is: a Gaussian belief \
         alone, however its steps are computed, multiplies the closed loop's condition number by \
         {:.1}, and the unscented prediction is {:.1} times that again, most where the car turns.",
        closure / monte_carlo,
        predicted / closure
    );
    let points = if joint_rule.is_nan() {
        String::new()
    } else if joint_rule > 0.75 * predicted && state_rule < 0.75 * predicted {
        format!(
            " More points over the same Gaussian of state and action do not remove that (27 \
             Gauss-Hermite points instead of the UT's 7: {joint_rule:.1}), the same rule over the \
             state alone with the policy evaluated at every point brings it to {state_rule:.1}: what the \
             two-stage step loses is the Gaussian it forms over (x, u), which cannot follow a \
             policy that bends across the belief."
        )
    } else {
        format!(
            " With 27 Gauss-Hermite points over the same Gaussian of state and action instead of the \
             UT's 7: {joint_rule:.1}; with that rule over the state alone, the policy evaluated at \
             every point: {state_rule:.1}."
        )
    };
    gaussian + &points
}

/// What the thesis's own propagation on our policies (largest condition
/// number before the goal, mean over seeds) says beside the system's.
fn thesis_algorithm3_reading(thesis_alg3: f64, system: f64) -> String {
    format!(
        "The thesis's own propagation, its Algorithm 3 as printed (sigma points through the policy, \
         (3-24) to (3-26) uncorrected, no model variance), predicts the same final policies under the \
         same models with a largest condition number of {thesis_alg3:.1} before the goal, {} the \
         thesis's 20{}. Its (3-24) and (3-26) multiply the state-action and state-change covariances \
         by S (whose variances start at a few 1e-3 and 1e-5 here), which all but removes both: the next \
         belief is the current one plus a change independent of it. The thesis's <= 20 describes that \
         propagation; the corrected one (maths.md 4.1) keeps the correlations, and it \
         overstates the closed loop's elongation (above).",
        if thesis_alg3 <= 20.0 { "within" } else { "above" },
        if thesis_alg3 < system {
            format!(" (and below the system's own {system:.1}: a rounder belief than the real one)")
        } else {
            String::new()
        }
    )
}

/// The condition numbers of an optional prediction (none when it was not
/// made or failed).
fn optional_trace(trace: &OptionalTrace) -> &[f64] {
    match trace {
        Some(Ok(cs)) => cs,
        _ => &[],
    }
}

/// The largest of `cs[1..n]` (after the initial belief, before step `n`).
fn max_over(cs: &[f64], n: usize) -> f64 {
    cs.iter().take(n).skip(1).copied().fold(f64::NAN, f64::max)
}

/// `samples` states drawn from the initial belief `N(m_0, S_0)` of
/// `config`'s planning settings.
fn draw_starts(config: &RunConfig, samples: usize, seed: u64) -> Result<Vec<Vec<f64>>> {
    let p = &config.planning;
    let d = p.initial_mean.len();
    let s0 = Mat::from_fn(d, d, |i, j| p.initial_cov[i][j]);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    draw_gaussian(&p.initial_mean, &s0, samples, &mut rng).context("drawing from the initial belief")
}

/// `samples` states drawn from `N(mean, cov)`.
fn draw_gaussian(mean: &[f64], cov: &Mat<f64>, samples: usize, rng: &mut Xoshiro256PlusPlus) -> Result<Vec<Vec<f64>>> {
    let d = mean.len();
    let mut l = Mat::zeros(d, d);
    ad_core::linalg::cholesky_into(
        &mut l,
        cov.as_ref(),
        &ad_core::JitterPolicy::default(),
        &mut ad_core::linalg::Scratch::default(),
        faer::Par::Seq,
        "the belief drawn from",
    )
    .context("factorising the belief")?;
    let mut eps = vec![0.0; d];
    Ok((0..samples)
        .map(|_| {
            eps.iter_mut().for_each(|e| *e = normal(rng));
            from_standard(mean, &l, &eps)
        })
        .collect())
}

/// `mean + L xi`: a point `xi` of `N(0, I)` carried to `N(mean, L L^T)`
/// (`L` lower triangular).
fn from_standard(mean: &[f64], l: &Mat<f64>, xi: &[f64]) -> Vec<f64> {
    (0..mean.len())
        .map(|i| mean[i] + (0..=i).map(|j| l[(i, j)] * xi[j]).sum::<f64>())
        .collect()
}

/// The state covariances of a Gaussian propagation whose one-step moments
/// are Monte Carlo's: at each decision `samples` states are drawn afresh
/// from the current Gaussian belief, moved by the model's mean change under
/// the policy, and their sample mean and covariance are the next belief.
/// Against the Monte Carlo of the whole closed loop it shows what the
/// Gaussian belief alone costs; against the unscented prediction, what the
/// unscented transform's few points cost on top.
fn gaussian_closure_covariances(
    config: &RunConfig,
    model: &DynamicsModel,
    policy: &AnyPolicy,
    samples: usize,
    seed: u64,
) -> Result<Vec<Mat<f64>>> {
    let p = &config.planning;
    let d = p.initial_mean.len();
    let features = features_of(config);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut mean = p.initial_mean.clone();
    let mut cov = Mat::from_fn(d, d, |i, j| p.initial_cov[i][j]);
    let mut covs = vec![cov.clone()];
    for t in 0..config.horizon() {
        let mut xs =
            draw_gaussian(&mean, &cov, samples, &mut rng).with_context(|| format!("the belief at decision {t}"))?;
        closed_loop_step(&features, model, policy, &mut xs, t)?;
        (mean, cov) = sample_moments(&xs);
        covs.push(cov.clone());
    }
    Ok(covs)
}

/// The system's own state covariances along the horizon under `policy`:
/// each start run on the system (the config's environment with its action
/// repeat, undisturbed), the sample covariance of the states after each
/// decision. The trace stops before the first decision at which a start
/// has reached the goal: the episode ends there, the model's prediction
/// does not.
fn system_covariances(config: &RunConfig, policy: &AnyPolicy, starts: &[Vec<f64>]) -> Result<Vec<Mat<f64>>> {
    let horizon = config.horizon();
    let mut env = config.env.build().context("building the system")?;
    let features = features_of(config);
    let (mut z, mut u, mut obs) = (Vec::new(), vec![0.0; env.action_dim()], vec![0.0; env.obs_dim()]);
    // states[t][i]: start i after t decisions, while no start has ended.
    let mut states: Vec<Vec<Vec<f64>>> = vec![Vec::with_capacity(starts.len()); horizon + 1];
    let mut reached = horizon + 1;
    for x0 in starts {
        obs.copy_from_slice(&env.reset_to(x0).context("starting from a drawn state")?);
        states[0].push(obs.clone());
        for t in 1..reached {
            features.apply(&obs, &mut z);
            policy.act(&z, &mut u).context("the policy's action")?;
            let step = env.step_into(&u, &mut obs).context("a system step")?;
            if step.terminated || step.truncated {
                reached = t;
                break;
            }
            states[t].push(obs.clone());
        }
    }
    Ok(states[..reached].iter().map(|xs| sample_covariance(xs)).collect())
}

/// The state covariances along the horizon when each start is moved by the
/// model's predicted mean change under `policy` (no sampling of the model's
/// own uncertainty): what the propagation approximates, without its
/// Gaussian assumption.
fn model_covariances(
    config: &RunConfig,
    model: &DynamicsModel,
    policy: &AnyPolicy,
    mut xs: Vec<Vec<f64>>,
) -> Result<Vec<Mat<f64>>> {
    let features = features_of(config);
    let mut covs = vec![sample_covariance(&xs)];
    for t in 0..config.horizon() {
        closed_loop_step(&features, model, policy, &mut xs, t)?;
        covs.push(sample_covariance(&xs));
    }
    Ok(covs)
}

/// Moves every state of `xs` one decision on by the model's mean change
/// under `policy` (`t` names the decision in errors).
fn closed_loop_step(
    features: &pilco::Features,
    model: &DynamicsModel,
    policy: &AnyPolicy,
    xs: &mut [Vec<f64>],
    t: usize,
) -> Result<()> {
    let d = xs.first().map_or(0, |x| x.len());
    let (mut z, mut u) = (Vec::new(), vec![0.0; policy.action_dim()]);
    let mut data = Vec::with_capacity(xs.len() * (d + u.len()));
    for x in xs.iter() {
        features.apply(x, &mut z);
        policy.act(&z, &mut u).context("the policy's action")?;
        data.extend_from_slice(x);
        data.extend_from_slice(&u);
    }
    let inputs = envs::Matrix {
        rows: xs.len(),
        cols: d + u.len(),
        data,
    };
    let (delta, _) = model
        .predict(&features.model_inputs(&inputs))
        .with_context(|| format!("the model's mean at decision {t}"))?;
    for (i, x) in xs.iter_mut().enumerate() {
        x.iter_mut().enumerate().for_each(|(j, v)| *v += delta[(i, j)]);
    }
    Ok(())
}

/// The state covariances of a deterministic Gauss-Hermite propagation of
/// the closed loop: at each decision the Gaussian belief is replaced by the
/// product rule's `q^d` nodes, each moved by the model's mean change under
/// the policy, and the next belief is the weighted moments of the moved
/// nodes (the unscented step with a denser point set and the policy
/// evaluated at every node).
fn gauss_hermite_covariances(
    config: &RunConfig,
    model: &DynamicsModel,
    policy: &AnyPolicy,
    q: usize,
) -> Result<Vec<Mat<f64>>> {
    let p = &config.planning;
    let d = p.initial_mean.len();
    let features = features_of(config);
    let (nodes, weights) = ut::gauss_hermite_nodes(q, d, "condition").context("the Gauss-Hermite rule")?;
    let mut mean = p.initial_mean.clone();
    let mut cov = Mat::from_fn(d, d, |i, j| p.initial_cov[i][j]);
    let mut covs = vec![cov.clone()];
    let (mut l, mut scratch) = (Mat::zeros(d, d), ad_core::linalg::Scratch::default());
    for t in 0..config.horizon() {
        ad_core::linalg::cholesky_into(
            &mut l,
            cov.as_ref(),
            &ad_core::JitterPolicy::default(),
            &mut scratch,
            faer::Par::Seq,
            "the Gauss-Hermite belief",
        )
        .with_context(|| format!("factorising the belief at decision {t}"))?;
        let mut xs: Vec<Vec<f64>> = (0..nodes.nrows())
            .map(|r| {
                let xi: Vec<f64> = (0..d).map(|j| nodes[(r, j)]).collect();
                from_standard(&mean, &l, &xi)
            })
            .collect();
        closed_loop_step(&features, model, policy, &mut xs, t)?;
        mean = (0..d)
            .map(|j| xs.iter().zip(&weights).map(|(x, w)| w * x[j]).sum())
            .collect();
        cov = Mat::from_fn(d, d, |i, j| {
            xs.iter()
                .zip(&weights)
                .map(|(x, w)| w * (x[i] - mean[i]) * (x[j] - mean[j]))
                .sum()
        });
        covs.push(cov.clone());
    }
    Ok(covs)
}

/// The sample covariance (divisor `n - 1`) of the rows `xs`.
fn sample_covariance(xs: &[Vec<f64>]) -> Mat<f64> {
    sample_moments(xs).1
}

/// The sample mean and covariance (divisor `n - 1`) of the rows `xs`.
fn sample_moments(xs: &[Vec<f64>]) -> (Vec<f64>, Mat<f64>) {
    let n = xs.len() as f64;
    let d = xs.first().map_or(0, |x| x.len());
    let mean: Vec<f64> = (0..d).map(|j| xs.iter().map(|x| x[j]).sum::<f64>() / n).collect();
    let cov = Mat::from_fn(d, d, |i, j| {
        xs.iter().map(|x| (x[i] - mean[i]) * (x[j] - mean[j])).sum::<f64>() / (n - 1.0)
    });
    (mean, cov)
}

/// Runs the experiment.
pub fn run(ctx: &Ctx, out: &OutDir) -> Result<Section> {
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let mut horizon_series = Vec::new();
    let mut opt_series = Vec::new();
    let mut noise_panels = Vec::new();
    let mut csv = Vec::new();
    let mut mc_csv = Vec::new();
    let mut mc_rows = Vec::new();
    let levels: Vec<f64> = if ctx.quick {
        vec![1e-8, 1e-6]
    } else {
        vec![1e-10, 1e-9, 1e-8, 1e-7, 1e-6]
    };
    for method in [Method::Dkl, Method::Pilco] {
        let rs = match runs(ctx, method, Start::Valley)? {
            Err(why) => {
                notes.push(format!("{}: not run, {why}.", method.name()));
                rows.push(vec![
                    method.name().into(),
                    "not run".into(),
                    "".into(),
                    "".into(),
                    "".into(),
                    "".into(),
                    "".into(),
                    if method == Method::Dkl {
                        "<= 20"
                    } else {
                        "peaks 300-400"
                    }
                    .into(),
                ]);
                continue;
            }
            Ok(rs) => rs,
        };
        let mut maxima = Vec::new();
        let mut scaled_maxima = Vec::new();
        let mut before_goal_maxima = Vec::new();
        for r in rs.iter() {
            if let Some(p) = &r.predicted {
                let m = max_over(&p.condition_numbers, p.condition_numbers.len());
                maxima.push(m);
                let scaled = scaled_conditions(&p.covs, &r.config.features.scale);
                scaled_maxima.push(max_over(&scaled, scaled.len()));
                // Up to and including the first decision whose predicted
                // mean position is at the goal.
                let goal = p
                    .means
                    .iter()
                    .position(|m| m[0] >= GOAL_POSITION)
                    .map_or(scaled.len(), |t| t + 1);
                before_goal_maxima.push(max_over(&scaled, goal));
                for (t, c) in p.condition_numbers.iter().enumerate() {
                    csv.push(vec![
                        method.name().into(),
                        r.seed.to_string(),
                        t.to_string(),
                        c.to_string(),
                    ]);
                }
                if r.seed == 0 {
                    horizon_series.push(
                        Series::line(
                            format!("{} seed 0", method.name()),
                            p.condition_numbers
                                .iter()
                                .enumerate()
                                .map(|(t, c)| (t as f64, *c))
                                .collect(),
                            method.colour(),
                        )
                        .with_style(Style::LinePoints),
                    );
                }
            }
        }
        let traces: Vec<_> = rs.par_iter().map(|r| seed_traces(ctx, r)).collect::<Result<_>>()?;
        let mut iso_maxima = Vec::new();
        // Per belief: per seed the maxima over the decisions before the first
        // start reaches the goal (predicted, Gauss-Hermite, Gaussian closure,
        // through the model, the system's own).
        let mut maxima_before_goal: [Vec<BeforeGoal>; 2] = [Vec::new(), Vec::new()];
        for (r, (reset, iso)) in rs.iter().zip(&traces) {
            for (b, (label, tr)) in [("run", reset), ("isotropic", iso)].into_iter().enumerate() {
                let n = tr.system.len();
                match &tr.predicted {
                    Ok(cs) => {
                        if b == 1 {
                            iso_maxima.push(max_over(cs, cs.len()));
                        }
                        maxima_before_goal[b].push([
                            max_over(cs, n),
                            max_over(&tr.gauss_hermite, n),
                            max_over(&tr.gaussian_closure, n),
                            max_over(&tr.through_model, n),
                            max_over(&tr.system, n),
                            max_over(optional_trace(&tr.thesis_algorithm3), n),
                            max_over(optional_trace(&tr.joint_gauss_hermite), n),
                        ]);
                    }
                    Err(why) => notes.push(format!(
                        "{} seed {}: the prediction from the {label} belief failed ({why}).",
                        method.name(),
                        r.seed
                    )),
                }
                for (what, trace) in [
                    ("the thesis's Algorithm 3", &tr.thesis_algorithm3),
                    ("the joint Gauss-Hermite rule", &tr.joint_gauss_hermite),
                ] {
                    if let Some(Err(why)) = trace {
                        notes.push(format!(
                            "{} seed {}: {what} from the {label} belief failed ({why}).",
                            method.name(),
                            r.seed
                        ));
                    }
                }
                let predicted = tr.predicted.as_deref().unwrap_or(&[]);
                for t in 0..tr.through_model.len() {
                    let cell = |v: Option<&f64>| v.map_or(String::new(), |c| c.to_string());
                    mc_csv.push(vec![
                        method.name().into(),
                        r.seed.to_string(),
                        label.into(),
                        t.to_string(),
                        cell(predicted.get(t)),
                        cell(tr.gauss_hermite.get(t)),
                        cell(tr.gaussian_closure.get(t)),
                        cell(tr.through_model.get(t)),
                        cell(tr.system.get(t)),
                        cell(optional_trace(&tr.thesis_algorithm3).get(t)),
                        cell(optional_trace(&tr.joint_gauss_hermite).get(t)),
                    ]);
                }
            }
        }
        if method == Method::Dkl {
            let means: Vec<BeforeGoal> = maxima_before_goal
                .iter()
                .map(|ts| std::array::from_fn(|k| mean_sd(&ts.iter().map(|t| t[k]).collect::<Vec<_>>()).0))
                .collect();
            if let [reset, iso] = means.as_slice() {
                // The joint rule exists only for a two-stage step.
                let joint = if reset[6].is_nan() {
                    String::new()
                } else {
                    format!(
                        " the same two-stage step with 27 Gauss-Hermite points over its Gaussian of state \
                         and action instead of 7 {:.1} / {:.1},",
                        reset[6], iso[6]
                    )
                };
                notes.push(format!(
                    "Where DKL-PILCO's condition numbers come from (table below; before the first start \
                     reaches the goal, from the run's belief / the isotropic one): Monte Carlo through the \
                     same model and policy {:.1} / {:.1}, the system's own {:.1} / {:.1}, the unscented \
                     prediction {:.1} / {:.1},{joint} a 3-point Gauss-Hermite \
                     product rule over the state through the same model (9 points, the policy at every \
                     point) {:.1} / {:.1}, and a Gaussian belief whose every step is Monte Carlo \
                     through the model {:.1} / {:.1}. {}",
                    reset[3],
                    iso[3],
                    reset[4],
                    iso[4],
                    reset[0],
                    iso[0],
                    reset[1],
                    iso[1],
                    reset[2],
                    iso[2],
                    closure_reading(reset)
                ));
                notes.push(format!(
                    "Before the first start reaches the goal (the stretch of the horizon the system's \
                     own episodes all still traverse), DKL-PILCO's predicted belief has a largest \
                     condition number of {:.1} in the scaled coordinates (mean of the per-seed maxima \
                     from the run's belief), {} the thesis's 20; the maxima over longer stretches \
                     (columns above) include decisions after episodes have ended at the goal, where \
                     the model has no data.",
                    reset[0],
                    if reset[0] <= 20.0 { "within" } else { "above" }
                ));
                notes.push(thesis_algorithm3_reading(reset[5], reset[4]));
            }
        }
        let (im, is) = mean_sd(&iso_maxima);
        let iso_largest = iso_maxima.iter().copied().fold(f64::NAN, f64::max);
        for (belief, ts) in ["the run's", "isotropic"].iter().zip(&maxima_before_goal) {
            let cell = |k: usize| {
                let (m, s) = mean_sd(&ts.iter().map(|t| t[k]).collect::<Vec<_>>());
                format!("{m:.1} +- {s:.1}")
            };
            let ut_only = |k: usize| {
                if method != Method::Dkl {
                    "not a UT method".to_string()
                } else if ts.iter().all(|t| t[k].is_nan()) {
                    "not the run's step".to_string()
                } else {
                    cell(k)
                }
            };
            let mut row = vec![method.name().into(), (*belief).into(), cell(0), ut_only(6)];
            row.extend((1..5).map(cell));
            row.push(ut_only(5));
            mc_rows.push(row);
        }
        let (mm, ms) = mean_sd(&maxima);
        let (sm, ss) = mean_sd(&scaled_maxima);
        let (gm, gs) = mean_sd(&before_goal_maxima);
        let largest = maxima.iter().copied().fold(f64::NAN, f64::max);
        let opt = during_optimisation(ctx, method)?;
        let opt_max = match &opt {
            Ok(v) => {
                out.csv(
                    &format!("during_optimisation_{}.csv", method.name().to_lowercase()),
                    &["step", "max_condition", "max_condition_scaled", "predicted_return"],
                    &v.iter()
                        .map(|p| vec![p.0.to_string(), p.1.to_string(), p.2.to_string(), p.3.to_string()])
                        .collect::<Vec<_>>(),
                )?;
                opt_series.push(Series::line(
                    method.name(),
                    v.iter().map(|p| (p.0, p.1)).collect(),
                    method.colour(),
                ));
                (
                    v.iter().map(|p| p.1).fold(f64::NAN, f64::max),
                    v.iter().map(|p| p.2).fold(f64::NAN, f64::max),
                )
            }
            Err(why) => {
                notes.push(format!("{} during optimisation: {why}.", method.name()));
                (f64::NAN, f64::NAN)
            }
        };
        rows.push(vec![
            method.name().into(),
            format!("{mm:.1} +- {ms:.1}"),
            format!("{largest:.1}"),
            format!("{:.1} ({:.1} scaled)", opt_max.0, opt_max.1),
            format!("{sm:.1} +- {ss:.1}"),
            format!("{gm:.1} +- {gs:.1}"),
            format!("{im:.1} +- {is:.1} (largest {iso_largest:.1})"),
            if method == Method::Dkl {
                "<= 20"
            } else {
                "peaks 300-400"
            }
            .into(),
        ]);
        let vs = versus_noise(ctx, &rs[0], &levels)?;
        let mut series = Vec::new();
        for (k, (level, cs)) in vs.iter().enumerate() {
            let Ok(cs) = cs else { continue };
            series.push(Series::line(
                format!("noise variance {level:.0e}"),
                cs.iter().enumerate().map(|(t, c)| (t as f64, *c)).collect(),
                k,
            ));
        }
        let worst = vs
            .iter()
            .map(|(l, cs)| match cs {
                Ok(cs) => format!("{l:.0e}: {:.1}", max_over(cs, cs.len())),
                Err(why) => format!("{l:.0e}: the prediction failed ({why})"),
            })
            .collect::<Vec<_>>()
            .join(", ");
        notes.push(format!(
            "{} with the likelihood noise fixed (largest condition number along the horizon per \
             noise variance): {worst}.",
            method.name()
        ));
        noise_panels.push(Panel::Line(LinePlot {
            title: format!("{}: condition number vs likelihood noise", method.name()),
            x_label: "decision".into(),
            y_label: "condition number of S_t".into(),
            log_y: true,
            series,
            ..LinePlot::default()
        }));
        if method == Method::Dkl {
            let c0 = &rs[0].config.planning.initial_cov;
            let s0 = ad_core::Mat::from_fn(c0.len(), c0.len(), |i, j| c0[i][j]);
            let init_cond = ut::spectrum::spectrum(s0.as_ref()).map_or(f64::NAN, |sp| sp.condition_number);
            let init_scaled = scaled_condition(&s0, &rs[0].config.features.scale);
            notes.push(if largest <= 20.0 {
                format!("DKL-PILCO's largest condition number over all seeds, {largest:.1}, is within the thesis's bound of 20.")
            } else {
                format!(
                    "DKL-PILCO's largest condition number over all seeds, {largest:.1}, exceeds the thesis's 20 \
                     (mean of the per-seed maxima {mm:.1}; in the scaled coordinates the model and policy \
                     work in, {sm:.1}). The initial belief itself has condition number {init_cond:.0} \
                     ({init_scaled:.1} scaled); the thesis does not give its initial covariance."
                )
            });
        }
    }
    out.csv(
        "condition_monte_carlo.csv",
        &[
            "method",
            "seed",
            "initial_belief",
            "t",
            "predicted",
            "gauss_hermite",
            "gaussian_closure",
            "through_the_model",
            "system",
            "thesis_algorithm3",
            "joint_gauss_hermite",
        ],
        &mc_csv,
    )?;
    out.csv(
        "condition_along_horizon.csv",
        &["method", "seed", "t", "condition"],
        &csv,
    )?;
    let mut figures = Vec::new();
    if !horizon_series.is_empty() {
        Figure::grid(
            vec![
                Panel::Line(LinePlot {
                    title: "along the horizon (final policy)".into(),
                    x_label: "decision".into(),
                    y_label: "condition number of S_t".into(),
                    log_y: true,
                    series: horizon_series,
                    ..LinePlot::default()
                }),
                Panel::Line(LinePlot {
                    title: "largest along the horizon, per Adam step".into(),
                    x_label: "policy optimisation step".into(),
                    y_label: "max condition number".into(),
                    log_y: true,
                    series: opt_series,
                    ..LinePlot::default()
                }),
            ],
            2,
        )
        .save(&out.path("condition"))?;
        figures.push("condition.png".to_string());
        let n = noise_panels.len();
        Figure {
            panels: noise_panels,
            cols: n.max(1),
            size: (if n > 1 { 1000 } else { 800 }, 450),
        }
        .save(&out.path("condition_vs_noise"))?;
        figures.push("condition_vs_noise.png".to_string());
    }
    let mut body = table(
        &[
            "method",
            "max along the horizon, mean +- sd over seeds (ours)",
            "largest over seeds (ours)",
            "largest during the first policy optimisation (ours)",
            "max along the horizon in scaled coordinates x / scale (ours)",
            "scaled, until the predicted mean reaches the goal (ours)",
            "scaled, from an isotropic initial belief (ours)",
            "thesis",
        ],
        &rows,
    );
    if !figures.is_empty() {
        body.push_str(&figure(
            "condition numbers along the horizon and during optimisation (Figure 4-14)",
            "condition.png",
        ));
        body.push_str(&figure(
            "condition numbers for fixed likelihood noise (Figure 4-15)",
            "condition_vs_noise.png",
        ));
    }
    for n in &notes {
        body.push_str(&format!("- {n}\n"));
    }
    if !mc_rows.is_empty() {
        body.push_str(&format!(
            "\nWhere the large condition numbers come from: the final policy's belief from the \
             run's planning belief and from the isotropic one, predicted by the run's propagation under \
             the model trained on all the run's trials, by the same two-stage step with the 3-point \
             Gauss-Hermite product rule over its joint Gaussian of state and action (27 points), \
             against a deterministic Gauss-Hermite propagation through the same model's mean (3 \
             points per state dimension, the policy evaluated at every point), a Gaussian belief whose every step is Monte Carlo through \
             the model ({0} states drawn afresh from the belief at each decision, their sample mean \
             and covariance the next belief) and Monte Carlo ({0} starts drawn from the initial \
             belief) through the same model's mean and on the system itself, and the same \
             policy and model predicted by the thesis's Algorithm 3 as printed; scaled \
             coordinates, largest over the decisions before the first start reaches the goal \
             (its episode ends there), mean +- sd over seeds.\n\n",
            if ctx.quick { 200 } else { MC_SAMPLES }
        ));
        body.push_str(&table(
            &[
                "method",
                "initial belief",
                "predicted",
                "the same step, Gauss-Hermite over (x, u) (27 points)",
                "Gauss-Hermite over the state, 3 points per dimension, through the model",
                "Gaussian at every decision, Monte Carlo step through the model",
                "Monte Carlo through the model",
                "the system's own (Monte Carlo)",
                "the thesis's Algorithm 3 as printed, same model and policy",
            ],
            &mc_rows,
        ));
    }
    body.push_str(
        "\nThe condition number is that of the belief over the raw state (position, velocity), as \
         `ut::spectrum` computes it (`lambda_max / lambda_min`); the scaled column divides the \
         coordinates by the feature scales (0.5, 0.03) first; the next stops at the first decision \
         whose predicted mean position is at the goal (0.45): the real episode ends there and the \
         model has no data beyond it. The isotropic column predicts the \
         final policy again under the model trained on all of the run's trials, from the belief \
         `s I` in the scaled coordinates (`s` the planning belief's position variance in scaled \
         units), so that S_0 itself has condition number 1 (for DKL-PILCO that is its \
         own planning belief): GPflow PILCO's mountain-car \
         example starts from the identity in its standardised coordinates in the same way, and \
         the thesis does not give its own. Figure 4-14 (b) re-runs the first \
         policy optimisation of seed 0 (the model of the random trial, Adam from the initial policy) \
         and records the largest condition number along the predicted horizon at every step (the table gives it raw and scaled). The \
         noise levels of Figure 4-15 are variances in data units, the same for both outputs (the \
         thesis does not give its levels or units); the model is retrained with the noise fixed and \
         the final policy is kept. The thesis's values are read from its figures.\n",
    );
    Ok(Section {
        id: "condition".into(),
        title: "Numerical stability: condition numbers".into(),
        thesis: "Figures 4-14, 4-15".into(),
        body,
        command: String::new(),
        seconds: 0.0,
        figures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drawn_starts_have_the_belief_s_moments() {
        let mut c = RunConfig::mountain_car_dkl();
        c.planning.initial_mean = vec![-0.5, 0.01];
        c.planning.initial_cov = vec![vec![4e-3, 1e-4], vec![1e-4, 1e-5]];
        let xs = draw_starts(&c, 40_000, 3).unwrap();
        let s = sample_covariance(&xs);
        for (i, j) in [(0, 0), (0, 1), (1, 1)] {
            let want = c.planning.initial_cov[i][j];
            // Standard error of a sample (co)variance: about sqrt(2 / n) = 0.7% of the scale.
            let tol = 0.03 * (c.planning.initial_cov[i][i] * c.planning.initial_cov[j][j]).sqrt();
            assert!(
                (s[(i, j)] - want).abs() < tol,
                "S[{i}][{j}] = {} want {want}",
                s[(i, j)]
            );
            assert_eq!(s[(i, j)], s[(j, i)]);
        }
        let mean1 = xs.iter().map(|x| x[1]).sum::<f64>() / xs.len() as f64;
        assert!((mean1 - 0.01).abs() < 1e-4, "{mean1}");
    }

    #[test]
    fn the_reading_follows_the_numbers() {
        // [predicted, Gauss-Hermite over the state, Gaussian closure,
        // through the model, system, the thesis's Algorithm 3, Gauss-Hermite
        // over the joint Gaussian]
        assert!(closure_reading(&[4.3, 4.6, 4.8, 4.9, 4.9, 4.0, 4.4]).contains("agree with Monte Carlo"));
        let r = closure_reading(&[40.0, 15.0, 20.0, 8.0, 8.0, 4.0, 38.0]);
        assert!(r.contains("by 2.5, and") && r.contains("2.0 times that again"), "{r}");
        assert!(
            r.contains("7: 38.0), the same rule over the state") && r.contains("over (x, u)"),
            "{r}"
        );
        let r = closure_reading(&[40.0, 15.0, 20.0, 8.0, 8.0, 4.0, 16.0]);
        assert!(
            r.contains("instead of the UT's 7: 16.0; with") && !r.contains("over (x, u)"),
            "{r}"
        );
        let r = closure_reading(&[40.0, 15.0, 20.0, 8.0, 8.0, 4.0, f64::NAN]);
        assert!(!r.contains("Gauss-Hermite"), "{r}");
        let rounder = thesis_algorithm3_reading(3.8, 7.6);
        assert!(rounder.contains("3.8 before the goal, within") && rounder.contains("below the system's own 7.6"));
        let wider = thesis_algorithm3_reading(25.0, 7.6);
        assert!(wider.contains("25.0 before the goal, above") && !wider.contains("below the system"));
    }

    #[test]
    fn the_isotropic_belief_is_the_position_spread_in_every_scaled_coordinate() {
        let c = isotropic_config(&RunConfig::mountain_car_dkl());
        let scale = &c.features.scale;
        let s = Mat::from_fn(2, 2, |i, j| c.planning.initial_cov[i][j]);
        assert!((scaled_condition(&s, scale) - 1.0).abs() < 1e-12);
        assert_eq!(
            c.planning.initial_cov[0][0],
            RunConfig::mountain_car_dkl().planning.initial_cov[0][0]
        );
    }

    #[test]
    fn the_thesis_propagation_of_a_noisy_reading_run_is_a_valid_config() {
        let c = RunConfig::mountain_car_dkl();
        assert!(c.planning.reading_noise.is_some());
        c.validate().unwrap();
        let thesis = thesis_propagation(&c).unwrap();
        thesis.validate().unwrap();
        assert!(thesis.planning.reading_noise.is_none());
    }
}
