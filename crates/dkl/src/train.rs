//! Training by thesis Algorithm 5: Adam on mini-batches of the negative log
//! marginal likelihood, network weights `w` and kernel hyperparameters
//! `Omega` jointly.
//!
//! One step on a batch of rows: the batch through the network in train mode
//! (batch statistics), `gp`'s fused marginal likelihood of each output's
//! targets on the batch's features (the kernel matrix is that of the
//! batch), one reverse sweep, then Adam on the flat vector
//! `[w, u_1, ..., u_D]` (`u_a` the unconstrained hyperparameters of output
//! `a`, through the configured positive transform). The objective of a step
//! is the batch's negative log marginal likelihood (minus the log prior, with
//! priors) divided by the batch size, as GPyTorch's
//! `ExactMarginalLogLikelihood`. After the update the batch-norm running
//! statistics move towards the batch's.
//!
//! An epoch shuffles the training rows (seeded) and runs one step per batch
//! (one step on all of them in full-batch mode). With a validation split the
//! validation loss is recorded after every epoch: the negative log
//! predictive density per point of the held-out targets (model units, noisy
//! variance), given the training split, in eval mode. Early stopping
//! watches the validation loss (the training loss without a split).
//!
//! One [`Tape`] serves every step (cleared in between, its buffers
//! recycled: the `n x n` matrices of each output's [`MarginalLikelihood`]
//! node among them), so a step allocates nothing large.

use ad_core::optim::{AdamConfig, AdamState, Control};
use ad_core::{JitterPolicy, Tape, Var};
use faer::{Mat, MatRef};
use gp::prior::HyperPriors;
use gp::transform::PositiveTransform;
use gp::{FixedHyperparameters, GpVars, Hyperparameters, Kernel, LowerBounds, MarginalLikelihood, Posterior};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::config::DklConfig;
use crate::data::{batch_bounds, derive_seed, shuffle, split, stream};
use crate::error::{DklError, Result};
use crate::mlp::Mlp;

/// One epoch of training, as an observer sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpochRecord {
    /// Output dimension (0 for a single-output model or a shared network).
    pub output: usize,
    /// Epoch number, from 0.
    pub epoch: usize,
    /// Mean per-point objective over the epoch's steps (model units).
    pub train_loss: f64,
    /// Negative log predictive density per held-out point (model units),
    /// when there is a validation split.
    pub validation_loss: Option<f64>,
}

/// Why training stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopCause {
    /// Every configured epoch ran.
    Epochs,
    /// Early stopping: no improvement for `patience` epochs.
    EarlyStopping,
    /// The observer asked to stop.
    Observer,
}

/// What training did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// Output dimension (0 for a single-output model or a shared network).
    pub output: usize,
    /// Every epoch's losses, in order.
    pub epochs: Vec<EpochRecord>,
    /// Adam steps taken.
    pub steps: usize,
    /// Why training stopped.
    pub stop: StopCause,
    /// The epoch whose parameters the model holds when early stopping
    /// restored the best ones.
    pub best_epoch: Option<usize>,
    /// The learning rate used.
    pub learning_rate: f64,
    /// The batch size used (the training-set size in full-batch mode).
    pub batch_size: usize,
    /// Training points (after the validation split).
    pub train_size: usize,
    /// Held-out points.
    pub validation_size: usize,
    /// After the reset to the full data: `log p(y | X)` in eval mode, data
    /// units, summed over the outputs of the network.
    pub log_marginal_likelihood: f64,
    /// The hyperparameters found, per output of the network (lengthscales
    /// in feature units, variances in data units).
    pub hyperparameters: Vec<Hyperparameters>,
}

/// How the free hyperparameters of one output map to the optimiser's
/// `u = [u_l (if free), u_sf2 (if free), u_sn2 (if free)]`.
#[derive(Debug, Clone)]
pub(crate) struct HyperPack {
    pub(crate) dim: usize,
    pub(crate) fixed: FixedHyperparameters,
    pub(crate) transform: PositiveTransform,
    pub(crate) bounds: LowerBounds,
}

impl HyperPack {
    pub(crate) fn from_config(config: &DklConfig, dim: usize) -> Self {
        Self {
            dim,
            fixed: config.fixed,
            transform: config.transform,
            bounds: config.lower_bounds,
        }
    }

    pub(crate) fn len(&self) -> usize {
        let f = &self.fixed;
        (if f.lengthscales { 0 } else { self.dim }) + usize::from(!f.signal_variance) + usize::from(!f.noise_variance)
    }

    pub(crate) fn pack_into(&self, h: &Hyperparameters, u: &mut [f64]) -> Result<()> {
        let (t, b) = (self.transform, &self.bounds);
        let mut i = 0;
        if !self.fixed.lengthscales {
            for (k, &l) in h.lengthscales.iter().enumerate() {
                u[i] = t.inverse(l, b.lengthscale, &format!("lengthscales[{k}]"))?;
                i += 1;
            }
        }
        if !self.fixed.signal_variance {
            u[i] = t.inverse(h.signal_variance, b.signal_variance, "signal_variance")?;
            i += 1;
        }
        if !self.fixed.noise_variance {
            u[i] = t.inverse(h.noise_variance, b.noise_variance, "noise_variance")?;
        }
        Ok(())
    }

    pub(crate) fn unpack_into(&self, u: &[f64], h: &mut Hyperparameters) {
        let (t, b) = (self.transform, &self.bounds);
        let mut i = 0;
        if !self.fixed.lengthscales {
            for l in h.lengthscales.iter_mut() {
                *l = t.forward(u[i], b.lengthscale);
                i += 1;
            }
        }
        if !self.fixed.signal_variance {
            h.signal_variance = t.forward(u[i], b.signal_variance);
            i += 1;
        }
        if !self.fixed.noise_variance {
            h.noise_variance = t.forward(u[i], b.noise_variance);
        }
    }

    /// `d/du` from `d/dtheta` (`g` in the layout of [`Hyperparameters`]).
    pub(crate) fn chain(&self, u: &[f64], g: &Hyperparameters, out: &mut [f64]) {
        let t = self.transform;
        let mut i = 0;
        if !self.fixed.lengthscales {
            for &gl in &g.lengthscales {
                out[i] = gl * t.derivative(u[i]);
                i += 1;
            }
        }
        if !self.fixed.signal_variance {
            out[i] = g.signal_variance * t.derivative(u[i]);
            i += 1;
        }
        if !self.fixed.noise_variance {
            out[i] = g.noise_variance * t.derivative(u[i]);
        }
    }
}

/// What a training step works on: a network with one or more GP outputs
/// over its features (model units).
pub(crate) struct Parts<'a, K: Kernel> {
    pub(crate) base: &'a K,
    pub(crate) net: &'a mut Mlp,
    /// `n x E`.
    pub(crate) x: MatRef<'a, f64>,
    /// One `n x 1` target column per output.
    pub(crate) ys: &'a [Mat<f64>],
    /// One per output.
    pub(crate) hypers: &'a mut [Hyperparameters],
}

/// The optimiser's state and every reusable buffer of a training run.
pub(crate) struct Engine {
    output: usize,
    pack: HyperPack,
    priors: Option<HyperPriors>,
    policy: JitterPolicy,
    weight_decay: f64,
    full_batch: bool,
    n_net: usize,
    n_hyp: usize,
    heads: usize,
    theta: Vec<f64>,
    grad: Vec<f64>,
    adam: AdamState,
    adam_config: AdamConfig,
    learning_rate: f64,
    tape: Tape,
    /// The fused marginal likelihood of every output.
    mll: MarginalLikelihood,
    xb: Mat<f64>,
    yb: Vec<Mat<f64>>,
    grad_l: Vec<f64>,
    train_idx: Vec<usize>,
    val_idx: Vec<usize>,
    order: Vec<usize>,
    bounds: Vec<(usize, usize)>,
    rng: Xoshiro256PlusPlus,
    epoch: usize,
    steps: usize,
    batch_size: usize,
}

impl Engine {
    /// A fresh optimiser (Adam moments at zero) for `parts` under `config`.
    pub(crate) fn new<K: Kernel>(
        parts: &Parts<'_, K>,
        config: &DklConfig,
        policy: &JitterPolicy,
        output: usize,
    ) -> Result<Self> {
        let cfg = &config.training;
        cfg.validate()?;
        let (n, e) = (parts.x.nrows(), parts.x.ncols());
        let heads = parts.ys.len();
        let bn = parts.net.has_batch_norm();
        let out = output as u64;
        let (train_idx, val_idx) = split(n, cfg.validation_fraction, derive_seed(cfg.seed, &[out, stream::SPLIT]))?;
        let n_train = train_idx.len();
        let batch_size = if cfg.full_batch {
            n_train
        } else {
            cfg.batch_size.min(n_train)
        };
        if bn && batch_size < 2 {
            return Err(DklError::BatchTooSmall { size: batch_size });
        }
        let bounds = batch_bounds(n_train, batch_size, bn);
        let learning_rate = cfg.effective_learning_rate();
        let adam_config = AdamConfig {
            learning_rate,
            beta1: cfg.beta1,
            beta2: cfg.beta2,
            epsilon: cfg.epsilon,
            max_iters: 1,
            clip_grad_norm: cfg.clip_grad_norm,
            weight_decay: 0.0,
            grad_tolerance: 0.0,
        };
        let dim = parts.net.output_dim();
        let pack = HyperPack::from_config(config, dim);
        let (n_net, n_hyp) = (parts.net.num_parameters(), pack.len());
        let total = n_net + heads * n_hyp;
        let mut tape = Tape::new();
        tape.set_jitter_policy(policy.clone());
        let max_rows = bounds.iter().map(|(s, t)| t - s).max().unwrap_or(0);
        Ok(Self {
            output,
            pack,
            priors: config.priors,
            policy: policy.clone(),
            weight_decay: cfg.weight_decay,
            full_batch: cfg.full_batch,
            n_net,
            n_hyp,
            heads,
            theta: vec![0.0; total],
            grad: vec![0.0; total],
            adam: AdamState::new(total),
            adam_config,
            learning_rate,
            tape,
            mll: MarginalLikelihood::new().with_two_threads(cfg.two_threads),
            xb: Mat::zeros(max_rows, e),
            yb: (0..heads).map(|_| Mat::zeros(max_rows, 1)).collect(),
            grad_l: vec![0.0; dim],
            order: train_idx.clone(),
            train_idx,
            val_idx,
            bounds,
            rng: Xoshiro256PlusPlus::seed_from_u64(derive_seed(cfg.seed, &[out, stream::SHUFFLE])),
            epoch: 0,
            steps: 0,
            batch_size,
        })
    }

    /// Indices of the training split.
    pub(crate) fn train_indices(&self) -> &[usize] {
        &self.train_idx
    }

    /// One Adam step on the rows `rows` of the data; returns the per-point
    /// objective before the step.
    pub(crate) fn step<K: Kernel>(&mut self, parts: &mut Parts<'_, K>, rows: &[usize]) -> Result<f64> {
        let m = rows.len();
        if parts.net.has_batch_norm() && m < 2 {
            return Err(DklError::BatchTooSmall { size: m });
        }
        if m == 0 {
            return Err(DklError::NoData {
                what: "the training batch (0 rows)",
            });
        }
        let (n_net, n_hyp) = (self.n_net, self.n_hyp);
        // The optimiser's vector from the model (so edits between steps count).
        parts.net.parameters_into(&mut self.theta[..n_net])?;
        for (a, h) in parts.hypers.iter().enumerate() {
            let o = n_net + a * n_hyp;
            self.pack.pack_into(h, &mut self.theta[o..o + n_hyp])?;
        }
        if self.xb.nrows() < m {
            self.xb = Mat::zeros(m, parts.x.ncols());
            self.yb = (0..self.heads).map(|_| Mat::zeros(m, 1)).collect();
        }
        for (r, &i) in rows.iter().enumerate() {
            for k in 0..parts.x.ncols() {
                self.xb[(r, k)] = parts.x[(i, k)];
            }
            for (a, y) in parts.ys.iter().enumerate() {
                self.yb[a][(r, 0)] = y[(i, 0)];
            }
        }
        let tape = &mut self.tape;
        tape.clear();
        let xv = tape.constant_ref(self.xb.as_ref().subrows(0, m));
        let net_vars = parts.net.param_vars(tape);
        let (phi, stats) = parts.net.forward_train_on_tape(tape, xv, &net_vars)?;
        let d = parts.net.output_dim();
        let mut total: Option<Var> = None;
        let mut hvars = Vec::with_capacity(self.heads);
        for (a, h) in parts.hypers.iter().enumerate() {
            let vars = GpVars {
                lengthscales: tape.param_slice(1, d, &h.lengthscales)?,
                signal_variance: tape.param_scalar(h.signal_variance),
                noise_variance: tape.param_scalar(h.noise_variance),
            };
            let yv = tape.constant_ref(self.yb[a].as_ref().subrows(0, m));
            let nl = self.mll.neg_log_marginal_likelihood(tape, parts.base, phi, yv, &vars)?;
            total = Some(match total {
                None => nl,
                Some(t) => tape.add(t, nl)?,
            });
            hvars.push(vars);
        }
        let Some(total) = total else {
            return Err(DklError::NoData {
                what: "the outputs of the model (none)",
            });
        };
        let mut value = tape.scalar_value(total)?;
        tape.backward(total)?;
        parts.net.gradient_into(tape, &net_vars, &mut self.grad[..n_net])?;
        for (a, (h, vars)) in parts.hypers.iter().zip(&hvars).enumerate() {
            tape.grad_into(vars.lengthscales, &mut self.grad_l)?;
            let mut g = Hyperparameters::new(
                self.grad_l.clone(),
                tape.grad(vars.signal_variance).map_or(0.0, |g| g[(0, 0)]),
                tape.grad(vars.noise_variance).map_or(0.0, |g| g[(0, 0)]),
            );
            if let Some(p) = &self.priors {
                let (lp, glp) = h.log_prior(p);
                value -= lp;
                for (x, y) in g.lengthscales.iter_mut().zip(&glp.lengthscales) {
                    *x -= y;
                }
                g.signal_variance -= glp.signal_variance;
                g.noise_variance -= glp.noise_variance;
            }
            let o = n_net + a * n_hyp;
            self.pack
                .chain(&self.theta[o..o + n_hyp], &g, &mut self.grad[o..o + n_hyp]);
        }
        let inv_m = 1.0 / m as f64;
        let per_point = value * inv_m;
        self.grad.iter_mut().for_each(|g| *g *= inv_m);
        if self.weight_decay > 0.0 {
            for (g, w) in self.grad[..n_net].iter_mut().zip(&self.theta[..n_net]) {
                *g += self.weight_decay * w;
            }
        }
        if !per_point.is_finite() || self.grad.iter().any(|g| !g.is_finite()) {
            return Err(DklError::Diverged {
                epoch: self.epoch,
                step: self.steps,
            });
        }
        self.adam
            .step(&self.adam_config, self.learning_rate, &mut self.theta, &mut self.grad)?;
        if self.theta.iter().any(|t| !t.is_finite()) {
            return Err(DklError::Diverged {
                epoch: self.epoch,
                step: self.steps,
            });
        }
        parts.net.set_parameters_unchecked(&self.theta[..n_net]);
        for (a, h) in parts.hypers.iter_mut().enumerate() {
            let o = n_net + a * n_hyp;
            self.pack.unpack_into(&self.theta[o..o + n_hyp], h);
        }
        parts.net.update_running_stats(&stats)?;
        self.steps += 1;
        Ok(per_point)
    }

    /// One epoch: shuffled mini-batches (or one full-batch step), then the
    /// validation loss.
    pub(crate) fn epoch<K: Kernel>(&mut self, parts: &mut Parts<'_, K>) -> Result<EpochRecord> {
        if !self.full_batch {
            shuffle(&mut self.order, &mut self.rng);
        }
        let mut loss = 0.0;
        let mut count = 0;
        let order = std::mem::take(&mut self.order);
        let bounds = std::mem::take(&mut self.bounds);
        let mut result = Ok(());
        for &(s, t) in &bounds {
            match self.step(parts, &order[s..t]) {
                Ok(v) => {
                    loss += v * (t - s) as f64;
                    count += t - s;
                }
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        self.order = order;
        self.bounds = bounds;
        result?;
        let validation_loss = self.validation_loss(parts)?;
        let record = EpochRecord {
            output: self.output,
            epoch: self.epoch,
            train_loss: loss / count.max(1) as f64,
            validation_loss,
        };
        self.epoch += 1;
        Ok(record)
    }

    /// The negative log predictive density per held-out point (model
    /// units, noisy variance, summed over the outputs), in eval mode given
    /// the training split; `None` without a split.
    fn validation_loss<K: Kernel>(&self, parts: &Parts<'_, K>) -> Result<Option<f64>> {
        if self.val_idx.is_empty() {
            return Ok(None);
        }
        let e = parts.x.ncols();
        let xt = Mat::from_fn(self.train_idx.len(), e, |i, k| parts.x[(self.train_idx[i], k)]);
        let xv = Mat::from_fn(self.val_idx.len(), e, |i, k| parts.x[(self.val_idx[i], k)]);
        let eval = parts.net.eval_network();
        let (ft, fv) = (eval.forward(xt.as_ref()), eval.forward(xv.as_ref()));
        let mut total = 0.0;
        for (y, h) in parts.ys.iter().zip(parts.hypers.iter()) {
            let yt = Mat::from_fn(self.train_idx.len(), 1, |i, _| y[(self.train_idx[i], 0)]);
            let post = Posterior::new(parts.base.clone(), ft.clone(), yt, h.clone(), &self.policy)?;
            let (mean, var) = post.mean_and_variance(fv.as_ref())?;
            let mut s = 0.0;
            for (j, &i) in self.val_idx.iter().enumerate() {
                let v = var[j] + h.noise_variance;
                let r = y[(i, 0)] - mean[j];
                s += 0.5 * (2.0 * std::f64::consts::PI * v).ln() + 0.5 * r * r / v;
            }
            total += s / self.val_idx.len() as f64;
        }
        Ok(Some(total))
    }

    /// Adam steps so far.
    pub(crate) fn steps(&self) -> usize {
        self.steps
    }
}

/// A snapshot of everything training changes.
struct Snapshot {
    net: Mlp,
    hypers: Vec<Hyperparameters>,
}

/// Trains `parts` for the configured epochs (with early stopping and the
/// observer). The caller resets the data and recomputes the posterior, and
/// fills [`TrainReport::log_marginal_likelihood`] and
/// [`TrainReport::hyperparameters`].
pub(crate) fn run<K: Kernel>(
    parts: &mut Parts<'_, K>,
    config: &DklConfig,
    policy: &JitterPolicy,
    output: usize,
    observer: &mut dyn FnMut(&EpochRecord) -> Control,
) -> Result<TrainReport> {
    let mut engine = Engine::new(parts, config, policy, output)?;
    let es = config.training.early_stopping;
    let mut epochs = Vec::with_capacity(config.training.epochs);
    let mut best: Option<(f64, usize, Snapshot)> = None;
    let mut since_best = 0;
    let mut stop = StopCause::Epochs;
    for _ in 0..config.training.epochs {
        let record = engine.epoch(parts)?;
        epochs.push(record);
        if let Some(es) = &es {
            let monitored = record.validation_loss.unwrap_or(record.train_loss);
            let improved = best.as_ref().is_none_or(|(b, _, _)| monitored < b - es.min_delta);
            if improved {
                let snap = Snapshot {
                    net: parts.net.clone(),
                    hypers: parts.hypers.to_vec(),
                };
                best = Some((monitored, record.epoch, snap));
                since_best = 0;
            } else {
                since_best += 1;
            }
        }
        if observer(&record) == Control::Stop {
            stop = StopCause::Observer;
            break;
        }
        if es.is_some_and(|es| since_best >= es.patience) {
            stop = StopCause::EarlyStopping;
            break;
        }
    }
    let mut best_epoch = None;
    if let (Some(es), Some((_, epoch, snap))) = (&es, best)
        && es.restore_best
    {
        *parts.net = snap.net;
        parts.hypers.clone_from_slice(&snap.hypers);
        best_epoch = Some(epoch);
    }
    Ok(TrainReport {
        output,
        epochs,
        steps: engine.steps(),
        stop,
        best_epoch,
        learning_rate: engine.learning_rate,
        batch_size: engine.batch_size,
        train_size: engine.train_indices().len(),
        validation_size: engine.val_idx.len(),
        log_marginal_likelihood: f64::NAN,
        hyperparameters: Vec::new(),
    })
}

/// Training driven step by step, for custom loops and benchmarks: the
/// optimiser state (Adam moments, the tape, the marginal-likelihood
/// workspaces, the shuffling stream) of one [`DklGp`](crate::DklGp) lives
/// here between calls.
///
/// ```
/// use dkl::{DklConfig, DklGp, DklTrainer};
/// let x = faer::Mat::from_fn(20, 2, |i, j| ((i * (j + 3)) % 7) as f64);
/// let y = faer::Mat::from_fn(20, 1, |i, _| x[(i, 0)].sin());
/// let mut config = DklConfig::default();
/// config.network.hidden = vec![8];
/// let mut model = DklGp::new(config, x.as_ref(), y.as_ref())?;
/// let mut trainer = DklTrainer::new(&mut model)?;
/// let rows: Vec<usize> = (0..20).collect();
/// let loss = trainer.step(&mut model, &rows)?; // one full-batch step
/// let record = trainer.epoch(&mut model)?; // one pass of mini-batches
/// assert!(loss.is_finite() && record.train_loss.is_finite());
/// # Ok::<(), dkl::DklError>(())
/// ```
pub struct DklTrainer {
    engine: Engine,
}

impl std::fmt::Debug for DklTrainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DklTrainer")
            .field("steps", &self.engine.steps)
            .field("epoch", &self.engine.epoch)
            .field("batch_size", &self.engine.batch_size)
            .finish()
    }
}

impl DklTrainer {
    /// A fresh optimiser for `model` under its configuration (the
    /// validation split is drawn now).
    pub fn new<K: Kernel>(model: &mut crate::DklGp<K>) -> Result<Self> {
        let config = model.config.clone();
        let policy = model.jitter_policy().clone();
        let output = model.output_index();
        let parts = model.parts();
        Ok(Self {
            engine: Engine::new(&parts, &config, &policy, output)?,
        })
    }

    /// The rows of the training split (all rows without validation).
    pub fn train_indices(&self) -> &[usize] {
        self.engine.train_indices()
    }

    /// Adam steps taken.
    pub fn steps(&self) -> usize {
        self.engine.steps()
    }

    /// One Adam step on the given rows of the model's data (at least two
    /// with batch norm); returns the per-point objective before the step.
    pub fn step<K: Kernel>(&mut self, model: &mut crate::DklGp<K>, rows: &[usize]) -> Result<f64> {
        if let Some(&bad) = rows.iter().find(|&&i| i >= model.len()) {
            return Err(DklError::DimensionMismatch {
                what: "row index of the training batch (must be below the number of points)",
                expected: model.len(),
                got: bad,
            });
        }
        let r = self.engine.step(&mut model.parts(), rows);
        model.invalidate();
        r
    }

    /// One epoch (shuffled mini-batches, or one full-batch step) and the
    /// validation loss.
    pub fn epoch<K: Kernel>(&mut self, model: &mut crate::DklGp<K>) -> Result<EpochRecord> {
        let r = self.engine.epoch(&mut model.parts());
        model.invalidate();
        r
    }
}
