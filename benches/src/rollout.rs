//! The model, policy, reward and initial belief of the `rollout` benchmark,
//! and one rollout through either propagator: the unscented transform
//! (`ut`, the model's predictions on the tape at the sigma points) or
//! moment matching (`mm`, the same GP's exact moments), and the unscented
//! transform without the model variance.
//!
//! The set-up is that of the GPflow PILCO and PyTorch UT peers of
//! `testdata/peer_timings.md`: `D` state dimensions, one action, one
//! SE-ARD GP per state dimension on `n` random inputs `[x, u]`
//! (`E = D + 1`, lengthscales in `[1, 2]`, `sf2 = 0.05`, noise `1e-3`:
//! "untrained GPs on random data"), a 25-basis RBF policy with sine
//! squashing (`a_max = 1`), an exponential reward on the position and
//! `E[r]` only (no reward variance).

use ad_core::{Mat, Tape, Var};
use gp::{GpConfig, Hyperparameters, MultiOutputGp, Predictive, VarianceKind};
use mm::{MmConfig, MmError, MmPropagator, SeGpModel};
use policies::{AnyPolicy, Leaf, Policy, PolicyVars, RbfOptions, RbfPolicy, Squash};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use ut::{
    Belief, ExponentialReward, ModelFn, PolicyFn, Prediction, Reward, RolloutOptions, StepConfig, UtError, UtPropagator,
};

/// Basis functions of the policy.
pub const BASIS: usize = 25;

/// The propagator a rollout runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Propagation {
    /// The unscented transform with `ut`'s default two-stage step (model
    /// variance included).
    Unscented,
    /// The same without the model variance (`model_variance = false`,
    /// thesis Algorithm 3 and the PyTorch peer: the model's means only).
    UnscentedMeanOnly,
    /// PILCO's moment matching.
    MomentMatching,
}

impl Propagation {
    /// All three, unscented first.
    pub const ALL: [Propagation; 3] = [
        Propagation::Unscented,
        Propagation::UnscentedMeanOnly,
        Propagation::MomentMatching,
    ];

    /// The short name benchmark ids use (`ut`, `ut_mean_only`, `mm`).
    pub fn name(self) -> &'static str {
        match self {
            Propagation::Unscented => "ut",
            Propagation::UnscentedMeanOnly => "ut_mean_only",
            Propagation::MomentMatching => "mm",
        }
    }

    /// The unscented step's settings (`None` for moment matching).
    fn step_config(self) -> Option<StepConfig> {
        let model_variance = match self {
            Propagation::Unscented => true,
            Propagation::UnscentedMeanOnly => false,
            Propagation::MomentMatching => return None,
        };
        Some(StepConfig {
            model_variance,
            ..StepConfig::default()
        })
    }
}

/// One GP model of the dynamics, as `gp` holds it (for the unscented
/// transform) and as `mm` does (the same hyperparameters and data), with
/// the policy, reward and initial belief.
pub struct RolloutCase {
    gp: MultiOutputGp,
    mm: SeGpModel,
    policy: AnyPolicy,
    reward: Reward,
    m0: Mat<f64>,
    s0: Mat<f64>,
    options: RolloutOptions,
}

impl RolloutCase {
    /// The set-up (module documentation) for `d` state dimensions and `n`
    /// training points.
    ///
    /// # Panics
    ///
    /// If a part rejects its settings (they are valid).
    pub fn new(d: usize, n: usize) -> Self {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let e = d + 1;
        let x = Mat::<f64>::from_fn(n, e, |_, _| rng.random_range(-2.0..2.0));
        let y = Mat::from_fn(n, d, |i, a| {
            0.1 * (x[(i, a)] + 0.5 * x[(i, e - 1)]).sin() + 0.01 * rng.random_range(-1.0..1.0)
        });
        let mut gp = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).expect("valid data");
        for a in 0..d {
            let lengthscales = (0..e).map(|_| rng.random_range(1.0..2.0)).collect();
            gp.output_mut(a)
                .set_hyperparameters(Hyperparameters::new(lengthscales, 0.05, 1e-3))
                .expect("valid hyperparameters");
        }
        gp.posteriors().expect("positive definite kernel matrices");
        let mm = SeGpModel::try_from(&gp).expect("an SE-GP on shared inputs");

        let centres = Mat::from_fn(BASIS, d, |_, _| rng.random_range(-1.0..1.0));
        let targets = Mat::from_fn(BASIS, 1, |_, _| 0.1 * rng.random_range(-1.0..1.0));
        let lengthscales = Mat::from_fn(1, d, |_, _| 1.0);
        let options = RbfOptions {
            squash: Squash::Sin,
            ..RbfOptions::default()
        };
        let policy = AnyPolicy::Rbf(
            RbfPolicy::new(centres, targets, lengthscales.as_ref(), vec![1.0], options).expect("valid policy"),
        );

        let mut target = vec![0.0; d];
        target[0] = 0.5;
        let mut widths = vec![f64::INFINITY; d];
        widths[0] = 1.0;
        let reward = Reward::Exponential(ExponentialReward::with_widths(&target, &widths).expect("valid reward"));
        Self {
            gp,
            mm,
            policy,
            reward,
            m0: Mat::from_fn(1, d, |_, j| if j == 0 { -0.5 } else { 0.0 }),
            s0: Mat::from_fn(d, d, |i, j| if i == j { 1e-2 } else { 0.0 }),
            options: RolloutOptions {
                reward_variance: false,
                ..RolloutOptions::default()
            },
        }
    }

    /// Number of policy parameters (the length of a gradient).
    pub fn num_params(&self) -> usize {
        self.policy.num_params()
    }

    /// The unscented step of `config` through the policy with `vars` and
    /// the GP.
    fn ut_propagator<'a>(
        &'a self,
        config: StepConfig,
        vars: PolicyVars,
    ) -> UtPropagator<impl PolicyFn + 'a, impl ModelFn + 'a> {
        let policy = move |t: &mut Tape, x: Var| -> ut::Result<Var> {
            self.policy
                .forward(t, &vars, x)
                .map_err(|e| UtError::external("policy", e))
        };
        let model = |t: &mut Tape, x: Var, want_variance: bool| -> ut::Result<Prediction> {
            let external = |e| UtError::external("SE-GP model", e);
            if !want_variance {
                let mean = self.gp.predict_mean_on_tape(t, x).map_err(external)?;
                return Ok(Prediction { mean, variance: None });
            }
            let p = self.gp.predict_on_tape(t, x, VarianceKind::Latent).map_err(external)?;
            Ok(Prediction {
                mean: p.mean,
                variance: Some(p.variance),
            })
        };
        UtPropagator::new(config, policy, model)
    }

    /// One rollout of `horizon` steps on a cleared tape, `J = sum E[r]`.
    /// Without `grad` the policy's parameters are constants (a
    /// prediction); with it they are parameters, and the reverse sweep
    /// writes `dJ/dtheta` into `grad`.
    pub fn pass(
        &self,
        tape: &mut Tape,
        propagation: Propagation,
        horizon: usize,
        grad: Option<&mut [f64]>,
    ) -> ut::Result<f64> {
        tape.clear();
        let leaf = if grad.is_some() { Leaf::Param } else { Leaf::Constant };
        let vars = self
            .policy
            .current_vars(tape, leaf)
            .map_err(|e| UtError::external("policy", e))?;
        let b0 = Belief::constant(tape, self.m0.as_ref(), self.s0.as_ref())?;
        let out = match propagation.step_config() {
            Some(config) => {
                let step = self.ut_propagator(config, vars.clone());
                ut::rollout(tape, &step, &b0, horizon, &self.reward, &self.options)?
            }
            None => {
                let step = MmPropagator::build(tape, &self.mm, &self.policy, &vars, &MmConfig::default())
                    .map_err(MmError::into_ut)?;
                ut::rollout(tape, &step, &b0, horizon, &self.reward, &self.options).map_err(MmError::into_ut)?
            }
        };
        if let Some(g) = grad {
            tape.backward(out.total)?;
            self.policy
                .grad_into(tape, &vars, g)
                .map_err(|e| UtError::external("policy", e))?;
        }
        Ok(tape.scalar_value(out.total)?)
    }

    /// One moment-matching call of the GP (`mm::gp_moments`, the kernel of
    /// a moment-matching step) at the input Gaussian over `[x, u]` with
    /// mean 0.1 and covariance 0.1 on the diagonal, 0.01 off it, on a
    /// cleared tape; with `backward` the mean and covariance are parameters
    /// and the reverse sweep runs from the sum of the output covariance.
    /// Returns the output covariance's first entry.
    pub fn gp_moments(&self, tape: &mut Tape, backward: bool) -> ut::Result<f64> {
        tape.clear();
        let e = self.mm.input_dim();
        let gp = self.mm.on_tape(tape);
        let m = Mat::from_fn(1, e, |_, _| 0.1);
        let s = Mat::from_fn(e, e, |i, j| if i == j { 0.1 } else { 0.01 });
        let (m, s) = if backward {
            (tape.param(m), tape.param(s))
        } else {
            (tape.constant(m), tape.constant(s))
        };
        let out = mm::gp_moments(tape, &gp, m, s).map_err(MmError::into_ut)?;
        if backward {
            let total = tape.sum(out.cov)?;
            tape.backward(total)?;
        }
        Ok(tape.value(out.cov)?[(0, 0)])
    }

    /// A forward-only rollout with the tape's size bounded whatever
    /// `horizon` is (`ut::rollout_values`, `mm::rollout_values`: the
    /// propagator rebuilt every [`RolloutOptions::clear_every`] steps);
    /// `J = sum E[r]`.
    pub fn values(&self, tape: &mut Tape, propagation: Propagation, horizon: usize) -> ut::Result<f64> {
        let (m0, s0) = (self.m0.as_ref(), self.s0.as_ref());
        let trajectory = match propagation.step_config() {
            Some(config) => {
                let build = |t: &mut Tape| -> ut::Result<_> {
                    let vars = self
                        .policy
                        .current_vars(t, Leaf::Constant)
                        .map_err(|e| UtError::external("policy", e))?;
                    Ok(self.ut_propagator(config, vars))
                };
                ut::rollout_values(tape, build, m0, s0, horizon, &self.reward, &self.options)?
            }
            None => mm::rollout_values(
                tape,
                &self.mm,
                &self.policy,
                &MmConfig::default(),
                m0,
                s0,
                horizon,
                &self.reward,
                &self.options,
            )
            .map_err(MmError::into_ut)?,
        };
        Ok(trajectory.total_reward())
    }
}
