//! The feature network `Phi`: hidden layers `Linear -> BatchNorm ->
//! activation`, then a final `Linear` (maths.md section 3, thesis Table 3-1).
//!
//! # Parameters
//!
//! The learned parameters, in this order (each matrix row by row), make
//! the network's flat parameter vector and its list of parameter matrices:
//! for every hidden layer `W (in x out)`, `b (1 x out)`, then with batch
//! norm `gamma (1 x out)`, `beta (1 x out)`; last the output layer's `W`
//! and `b`. Running statistics are state, not parameters.
//!
//! # Modes
//!
//! Train mode normalises each batch by its own statistics (and reports them
//! so the trainer can update the running averages); eval mode uses the
//! running averages, so `Phi` is a fixed deterministic map, differentiable
//! with respect to its input. [`EvalNetwork`] is that map with every batch
//! norm folded into the linear layer before it, the form used for
//! predictions.

use ad_core::{Tape, Var};
use faer::{Mat, MatRef};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::batchnorm::{BatchNorm, BatchStats};
use crate::config::{Activation, NetworkConfig};
use crate::error::{DklError, Result};
use crate::linear::{Linear, affine};

/// One hidden layer: a linear map, optional batch norm, the activation.
#[derive(Debug, Clone, PartialEq)]
pub struct HiddenLayer {
    /// The linear map.
    pub linear: Linear,
    /// Batch normalisation of its output, if any.
    pub norm: Option<BatchNorm>,
}

/// A multilayer perceptron `R^E -> R^P` with optional batch norm.
///
/// ```
/// use dkl::{Mlp, NetworkConfig};
/// let net = Mlp::new(3, &NetworkConfig::default())?; // 3-32-64-16-3
/// assert_eq!((net.input_dim(), net.output_dim()), (3, 3));
/// let x = faer::Mat::from_fn(5, 3, |i, j| (i + j) as f64 / 7.0);
/// let phi = net.features(x.as_ref())?; // eval mode
/// assert_eq!((phi.nrows(), phi.ncols()), (5, 3));
/// # Ok::<(), dkl::DklError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    input_dim: usize,
    hidden: Vec<HiddenLayer>,
    output: Linear,
    activation: Activation,
    skip_input: bool,
}

fn apply_activation(tape: &mut Tape, a: Activation, h: Var) -> Result<Var> {
    Ok(match a {
        Activation::Relu => tape.relu(h)?,
        Activation::Tanh => tape.tanh(h)?,
        Activation::Elu => tape.elu(h)?,
    })
}

fn activate_in_place(a: Activation, m: &mut Mat<f64>) {
    let f = |x: f64| match a {
        Activation::Relu => x.max(0.0),
        Activation::Tanh => x.tanh(),
        Activation::Elu => {
            if x > 0.0 {
                x
            } else {
                x.exp_m1()
            }
        }
    };
    for j in 0..m.ncols() {
        for v in m.col_as_slice_mut(j) {
            *v = f(*v);
        }
    }
}

impl Mlp {
    /// A freshly initialised network from `input_dim` inputs (seeded by
    /// `config.seed`).
    pub fn new(input_dim: usize, config: &NetworkConfig) -> Result<Self> {
        Self::with_seed(input_dim, config, config.seed)
    }

    /// As [`new`](Self::new) with another seed.
    pub fn with_seed(input_dim: usize, config: &NetworkConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        if input_dim == 0 {
            return Err(DklError::NoData {
                what: "the network input (0 columns)",
            });
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut width = input_dim;
        let mut hidden = Vec::with_capacity(config.hidden.len());
        for &w in &config.hidden {
            let linear = Linear::new(width, w, config.init, &mut rng);
            let norm = config
                .batch_norm
                .then(|| BatchNorm::new(w, config.momentum, config.eps));
            hidden.push(HiddenLayer { linear, norm });
            width = w;
        }
        let out = config.output_dim.unwrap_or(input_dim);
        let output = Linear::new(width, out, config.init, &mut rng);
        Ok(Self {
            input_dim,
            hidden,
            output,
            activation: config.activation,
            skip_input: config.skip_input,
        })
    }

    /// The identity map on `dim` features: no hidden layers and an output
    /// layer `W = I`, `b = 0` (the deep kernel then is the plain kernel).
    pub fn identity(dim: usize) -> Self {
        Self {
            input_dim: dim,
            hidden: Vec::new(),
            output: Linear::identity(dim),
            activation: Activation::Relu,
            skip_input: false,
        }
    }

    /// A network from its layers; consecutive widths must chain.
    pub fn from_layers(hidden: Vec<HiddenLayer>, output: Linear, activation: Activation) -> Result<Self> {
        let input_dim = hidden.first().map_or(output.input_dim(), |h| h.linear.input_dim());
        let mut width = input_dim;
        for h in &hidden {
            if h.linear.input_dim() != width {
                return Err(DklError::DimensionMismatch {
                    what: "input width of a hidden layer (the previous layer's output)",
                    expected: width,
                    got: h.linear.input_dim(),
                });
            }
            width = h.linear.output_dim();
            if let Some(n) = &h.norm
                && n.width() != width
            {
                return Err(DklError::DimensionMismatch {
                    what: "batch-norm width (its linear layer's output)",
                    expected: width,
                    got: n.width(),
                });
            }
        }
        if output.input_dim() != width {
            return Err(DklError::DimensionMismatch {
                what: "input width of the output layer (the last hidden layer's output)",
                expected: width,
                got: output.input_dim(),
            });
        }
        Ok(Self {
            input_dim,
            hidden,
            output,
            activation,
            skip_input: false,
        })
    }

    /// The same network with its input appended to its output (or not):
    /// `Phi(x) = [f(x), x]` (see [`NetworkConfig::skip_input`]).
    pub fn with_skip_input(mut self, skip_input: bool) -> Self {
        self.skip_input = skip_input;
        self
    }

    /// Whether the input is appended to the output, `Phi(x) = [f(x), x]`.
    pub fn skip_input(&self) -> bool {
        self.skip_input
    }

    /// Input width `E`.
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    /// Output width (the kernel's input dimension): the output layer's
    /// width, plus the input width with [`skip_input`](Self::skip_input).
    pub fn output_dim(&self) -> usize {
        self.output.output_dim() + if self.skip_input { self.input_dim } else { 0 }
    }

    /// The activation of the hidden layers.
    pub fn activation(&self) -> Activation {
        self.activation
    }

    /// The hidden layers.
    pub fn hidden_layers(&self) -> &[HiddenLayer] {
        &self.hidden
    }

    /// The hidden layers, mutably (e.g. to set weights by hand).
    pub fn hidden_layers_mut(&mut self) -> &mut [HiddenLayer] {
        &mut self.hidden
    }

    /// The output layer.
    pub fn output_layer(&self) -> &Linear {
        &self.output
    }

    /// Whether any layer normalises by batch statistics in train mode (then
    /// training batches need two samples or more).
    pub fn has_batch_norm(&self) -> bool {
        self.hidden.iter().any(|h| h.norm.is_some())
    }

    /// Shapes of the parameter matrices, in the order of the module docs.
    pub fn parameter_shapes(&self) -> Vec<(usize, usize)> {
        let mut s = Vec::new();
        for h in &self.hidden {
            let (i, o) = (h.linear.input_dim(), h.linear.output_dim());
            s.push((i, o));
            s.push((1, o));
            if h.norm.is_some() {
                s.push((1, o));
                s.push((1, o));
            }
        }
        s.push((self.output.input_dim(), self.output.output_dim()));
        s.push((1, self.output.output_dim()));
        s
    }

    /// Number of learned parameters.
    pub fn num_parameters(&self) -> usize {
        self.parameter_shapes().iter().map(|(r, c)| r * c).sum()
    }

    fn matrices(&self) -> Vec<&Mat<f64>> {
        let mut v = Vec::new();
        for h in &self.hidden {
            v.push(&h.linear.weight);
            v.push(&h.linear.bias);
            if let Some(n) = &h.norm {
                v.push(&n.gamma);
                v.push(&n.beta);
            }
        }
        v.push(&self.output.weight);
        v.push(&self.output.bias);
        v
    }

    fn matrices_mut(&mut self) -> Vec<&mut Mat<f64>> {
        let mut v = Vec::new();
        for h in &mut self.hidden {
            v.push(&mut h.linear.weight);
            v.push(&mut h.linear.bias);
            if let Some(n) = &mut h.norm {
                v.push(&mut n.gamma);
                v.push(&mut n.beta);
            }
        }
        v.push(&mut self.output.weight);
        v.push(&mut self.output.bias);
        v
    }

    /// Copies of the parameter matrices, in order.
    pub fn parameter_matrices(&self) -> Vec<Mat<f64>> {
        self.matrices().into_iter().cloned().collect()
    }

    /// The flat parameter vector.
    pub fn parameters(&self) -> Vec<f64> {
        let mut v = vec![0.0; self.num_parameters()];
        self.write_parameters(&mut v);
        v
    }

    /// Writes the flat parameter vector into `out` (length
    /// [`num_parameters`](Self::num_parameters)).
    pub fn parameters_into(&self, out: &mut [f64]) -> Result<()> {
        self.check_len(out.len())?;
        self.write_parameters(out);
        Ok(())
    }

    fn write_parameters(&self, out: &mut [f64]) {
        let mut o = 0;
        for m in self.matrices() {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    out[o] = m[(i, j)];
                    o += 1;
                }
            }
        }
    }

    /// Sets every parameter from a flat vector (length
    /// [`num_parameters`](Self::num_parameters), finite).
    pub fn set_parameters(&mut self, p: &[f64]) -> Result<()> {
        self.check_len(p.len())?;
        if let Some(k) = p.iter().position(|v| !v.is_finite()) {
            return Err(DklError::NonFiniteData {
                what: "network parameters",
                row: k,
                col: 0,
                value: p[k],
            });
        }
        self.set_parameters_unchecked(p);
        Ok(())
    }

    pub(crate) fn set_parameters_unchecked(&mut self, p: &[f64]) {
        let mut o = 0;
        for m in self.matrices_mut() {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    m[(i, j)] = p[o];
                    o += 1;
                }
            }
        }
    }

    fn check_len(&self, got: usize) -> Result<()> {
        let expected = self.num_parameters();
        if got != expected {
            return Err(DklError::DimensionMismatch {
                what: "length of the network's parameter vector",
                expected,
                got,
            });
        }
        Ok(())
    }

    /// The parameters as parameter leaves of `tape`, in order.
    pub fn param_vars(&self, tape: &mut Tape) -> Vec<Var> {
        self.matrices()
            .into_iter()
            .map(|m| tape.param_ref(m.as_ref()))
            .collect()
    }

    /// The parameters as constant leaves of `tape`, in order.
    pub fn constant_vars(&self, tape: &mut Tape) -> Vec<Var> {
        self.matrices()
            .into_iter()
            .map(|m| tape.constant_ref(m.as_ref()))
            .collect()
    }

    /// Writes the gradients of the last backward pass with respect to
    /// `vars` (from [`param_vars`](Self::param_vars)) into `out`, flat.
    pub fn gradient_into(&self, tape: &Tape, vars: &[Var], out: &mut [f64]) -> Result<()> {
        self.check_len(out.len())?;
        self.check_vars(vars)?;
        let mut o = 0;
        for (v, (r, c)) in vars.iter().zip(self.parameter_shapes()) {
            tape.grad_into(*v, &mut out[o..o + r * c])?;
            o += r * c;
        }
        Ok(())
    }

    fn check_vars(&self, vars: &[Var]) -> Result<()> {
        let expected = self.parameter_shapes().len();
        if vars.len() != expected {
            return Err(DklError::DimensionMismatch {
                what: "number of parameter nodes for the network",
                expected,
                got: vars.len(),
            });
        }
        Ok(())
    }

    fn check_input(&self, c: usize) -> Result<()> {
        if c != self.input_dim {
            return Err(DklError::DimensionMismatch {
                what: "columns of the network input (its input width)",
                expected: self.input_dim,
                got: c,
            });
        }
        Ok(())
    }

    /// Train mode on the tape: `Phi(x)` for the batch `x` (`m x E`) with the
    /// parameters given as nodes `vars` (in order), and the statistics of
    /// every batch-norm layer (to pass to
    /// [`update_running_stats`](Self::update_running_stats)).
    pub fn forward_train_on_tape(&self, tape: &mut Tape, x: Var, vars: &[Var]) -> Result<(Var, Vec<BatchStats>)> {
        self.check_vars(vars)?;
        self.check_input(tape.shape(x)?.1)?;
        let mut stats = Vec::new();
        let mut h = x;
        let mut k = 0;
        for layer in &self.hidden {
            h = Linear::forward_on_tape(tape, h, vars[k], vars[k + 1])?;
            k += 2;
            if let Some(n) = &layer.norm {
                let (y, s) = n.forward_train_on_tape(tape, h, vars[k], vars[k + 1])?;
                h = y;
                stats.push(s);
                k += 2;
            }
            h = apply_activation(tape, self.activation, h)?;
        }
        let y = Linear::forward_on_tape(tape, h, vars[k], vars[k + 1])?;
        Ok((append_input_on_tape(tape, self.skip_input, y, x)?, stats))
    }

    /// Eval mode on the tape: `Phi(x)` with the running statistics, the
    /// parameters given as nodes `vars` (in order).
    pub fn forward_eval_on_tape(&self, tape: &mut Tape, x: Var, vars: &[Var]) -> Result<Var> {
        self.check_vars(vars)?;
        self.check_input(tape.shape(x)?.1)?;
        let mut h = x;
        let mut k = 0;
        for layer in &self.hidden {
            h = Linear::forward_on_tape(tape, h, vars[k], vars[k + 1])?;
            k += 2;
            if let Some(n) = &layer.norm {
                h = n.forward_eval_on_tape(tape, h, vars[k], vars[k + 1])?;
                k += 2;
            }
            h = apply_activation(tape, self.activation, h)?;
        }
        let y = Linear::forward_on_tape(tape, h, vars[k], vars[k + 1])?;
        append_input_on_tape(tape, self.skip_input, y, x)
    }

    /// Applies the batch statistics of one training step to the running
    /// averages (one entry per batch-norm layer, in order).
    pub fn update_running_stats(&mut self, stats: &[BatchStats]) -> Result<()> {
        let norms: Vec<&mut BatchNorm> = self.hidden.iter_mut().filter_map(|h| h.norm.as_mut()).collect();
        if norms.len() != stats.len() {
            return Err(DklError::DimensionMismatch {
                what: "batch statistics (one per batch-norm layer)",
                expected: norms.len(),
                got: stats.len(),
            });
        }
        for (n, s) in norms.into_iter().zip(stats) {
            n.update(s);
        }
        Ok(())
    }

    /// Eval-mode features `Phi(x)` (`m x P`) off the tape.
    pub fn features(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        self.check_input(x.ncols())?;
        Ok(self.eval_network().forward(x))
    }

    /// Train-mode features of the batch `x` (its own statistics), off the
    /// tape, without touching the running averages.
    pub fn features_train(&self, x: MatRef<'_, f64>) -> Result<Mat<f64>> {
        self.check_input(x.ncols())?;
        let mut h = x.to_owned();
        for layer in &self.hidden {
            h = layer.linear.forward(h.as_ref());
            if let Some(n) = &layer.norm {
                h = n.forward_train(h.as_ref())?.0;
            }
            activate_in_place(self.activation, &mut h);
        }
        let y = self.output.forward(h.as_ref());
        Ok(append_input(self.skip_input, y, x))
    }

    /// The eval-mode network with every batch norm folded into its linear
    /// layer: `x W + b` followed by `x diag(a) + t` is `x (W diag(a)) + (b a + t)`.
    pub fn eval_network(&self) -> EvalNetwork {
        let mut layers = Vec::with_capacity(self.hidden.len() + 1);
        for h in &self.hidden {
            let (mut w, mut b) = (h.linear.weight.clone(), h.linear.bias.clone());
            if let Some(n) = &h.norm {
                let (a, t) = n.eval_affine();
                for k in 0..w.ncols() {
                    for i in 0..w.nrows() {
                        w[(i, k)] *= a[k];
                    }
                    b[(0, k)] = b[(0, k)] * a[k] + t[k];
                }
            }
            layers.push(Linear { weight: w, bias: b });
        }
        layers.push(self.output.clone());
        EvalNetwork {
            layers,
            activation: self.activation,
            skip_input: self.skip_input,
        }
    }
}

/// The eval-mode network as plain affine layers (batch norm folded in),
/// with the activation between them: a fixed map, for predictions on and
/// off the tape.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalNetwork {
    layers: Vec<Linear>,
    activation: Activation,
    skip_input: bool,
}

/// `[y, x]` with `skip` (the columns of `x` after those of `y`), else `y`.
fn append_input(skip: bool, y: Mat<f64>, x: MatRef<'_, f64>) -> Mat<f64> {
    if !skip {
        return y;
    }
    let p = y.ncols();
    Mat::from_fn(
        y.nrows(),
        p + x.ncols(),
        |i, j| if j < p { y[(i, j)] } else { x[(i, j - p)] },
    )
}

/// [`append_input`] on the tape: one concatenation node.
fn append_input_on_tape(tape: &mut Tape, skip: bool, y: Var, x: Var) -> Result<Var> {
    Ok(if skip { tape.hcat(&[y, x])? } else { y })
}

impl EvalNetwork {
    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.layers[0].input_dim()
    }

    /// Output width (with the appended input, if any).
    pub fn output_dim(&self) -> usize {
        self.layers[self.layers.len() - 1].output_dim() + if self.skip_input { self.input_dim() } else { 0 }
    }

    /// `Phi(x)` off the tape (`x`: `m x E`).
    pub fn forward(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let mut h = affine(x, self.layers[0].weight(), self.layers[0].bias());
        for layer in &self.layers[1..] {
            activate_in_place(self.activation, &mut h);
            h = affine(h.as_ref(), layer.weight(), layer.bias());
        }
        append_input(self.skip_input, h, x)
    }

    /// `Phi(x)` on the tape with the weights as constants: only `x` carries
    /// gradient. Three nodes per layer (product, bias, activation).
    pub fn forward_on_tape(&self, tape: &mut Tape, x: Var) -> Result<Var> {
        let (_, c) = tape.shape(x)?;
        if c != self.input_dim() {
            return Err(DklError::DimensionMismatch {
                what: "columns of the network input (its input width)",
                expected: self.input_dim(),
                got: c,
            });
        }
        let mut h = x;
        for (l, layer) in self.layers.iter().enumerate() {
            if l > 0 {
                h = apply_activation(tape, self.activation, h)?;
            }
            let w = tape.constant_ref(layer.weight());
            let b = tape.constant_ref(layer.bias());
            h = Linear::forward_on_tape(tape, h, w, b)?;
        }
        append_input_on_tape(tape, self.skip_input, h, x)
    }
}
