//! The deep kernel `k(p, q) = k_base(Phi(p), Phi(q))` (maths.md section 3,
//! thesis eq. 3-5): any `gp` kernel over the features of an [`Mlp`].
//!
//! Two uses on the tape:
//!
//! - training: [`DeepKernel::neg_log_marginal_likelihood`] runs the batch
//!   through the network in train mode and into `gp`'s fused marginal
//!   likelihood node, so one backward pass reaches the network weights, the
//!   batch-norm parameters and the kernel hyperparameters together;
//! - evaluation: [`DeepKernel::matrix_on_tape`] is `k(Phi(A), Phi(B))` in
//!   eval mode as nodes, differentiable with respect to both row sets.

use ad_core::{Tape, Var};
use faer::{Mat, MatRef};
use gp::{GpVars, Hyperparameters, Kernel, KernelKind, KernelVars, MarginalLikelihood};

use crate::batchnorm::BatchStats;
use crate::error::{DklError, Result};
use crate::mlp::Mlp;

/// A base kernel over the features of a network.
///
/// ```
/// use dkl::{DeepKernel, Mlp};
/// use gp::{Hyperparameters, KernelKind};
/// let k = DeepKernel::new(KernelKind::SquaredExponential, Mlp::identity(2));
/// let x = faer::mat![[0.0, 0.0], [1.0, 0.0]];
/// let h = Hyperparameters::new(vec![1.0, 1.0], 2.0, 0.1);
/// let kxx = k.matrix(x.as_ref(), x.as_ref(), &h)?;
/// assert!((kxx[(0, 1)] - 2.0 * (-0.5f64).exp()).abs() < 1e-15);
/// # Ok::<(), dkl::DklError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct DeepKernel<K: Kernel = KernelKind> {
    base: K,
    network: Mlp,
}

impl<K: Kernel> DeepKernel<K> {
    /// `base` over the features of `network`.
    pub fn new(base: K, network: Mlp) -> Self {
        Self { base, network }
    }

    /// As [`new`](Self::new), checking that the network's output width is
    /// the kernel's input dimension `kernel_input_dim` (its number of
    /// lengthscales): [`DklError::ArchitectureMismatch`] otherwise.
    pub fn with_input_dim(base: K, network: Mlp, kernel_input_dim: usize) -> Result<Self> {
        check_architecture(&network, kernel_input_dim, "the kernel's declared input dimension")?;
        Ok(Self::new(base, network))
    }

    /// The base kernel.
    pub fn base(&self) -> &K {
        &self.base
    }

    /// The feature network.
    pub fn network(&self) -> &Mlp {
        &self.network
    }

    /// The feature network, mutably.
    pub fn network_mut(&mut self) -> &mut Mlp {
        &mut self.network
    }

    pub(crate) fn parts_mut(&mut self) -> (&K, &mut Mlp) {
        (&self.base, &mut self.network)
    }

    /// Input width `E` (the network's input).
    pub fn input_dim(&self) -> usize {
        self.network.input_dim()
    }

    /// Feature width (the network's output, the base kernel's input).
    pub fn feature_dim(&self) -> usize {
        self.network.output_dim()
    }

    /// `k(Phi(A), Phi(B))` (`n x m`) off the tape, eval mode.
    pub fn matrix(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>, hypers: &Hyperparameters) -> Result<Mat<f64>> {
        check_architecture(&self.network, hypers.lengthscales.len(), "the number of lengthscales")?;
        hypers.validate(self.feature_dim())?;
        let eval = self.network.eval_network();
        let pa = eval.forward(self.network_input(a)?);
        let pb = eval.forward(self.network_input(b)?);
        let mut out = Mat::zeros(a.nrows(), b.nrows());
        self.base.matrix_into(
            out.as_mut(),
            pa.as_ref(),
            pb.as_ref(),
            &hypers.lengthscales,
            hypers.signal_variance,
        );
        Ok(out)
    }

    fn network_input<'a>(&self, x: MatRef<'a, f64>) -> Result<MatRef<'a, f64>> {
        if x.ncols() != self.input_dim() {
            return Err(DklError::DimensionMismatch {
                what: "columns of the kernel's inputs (the network input width)",
                expected: self.input_dim(),
                got: x.ncols(),
            });
        }
        Ok(x)
    }

    /// `k(Phi(A), Phi(B))` as nodes, eval mode, with the network parameters
    /// given as nodes `net` (in the order of [`Mlp::param_vars`]) and the
    /// kernel hyperparameters as `hypers`. `a` and `b` may be the same node
    /// (its features are then computed once).
    pub fn matrix_on_tape(&self, tape: &mut Tape, a: Var, b: Var, net: &[Var], hypers: KernelVars) -> Result<Var> {
        let (_, l) = tape.shape(hypers.lengthscales)?;
        check_architecture(&self.network, l, "the number of lengthscales")?;
        let pa = self.network.forward_eval_on_tape(tape, a, net)?;
        let pb = if a == b {
            pa
        } else {
            self.network.forward_eval_on_tape(tape, b, net)?
        };
        Ok(self.base.matrix(tape, pa, pb, hypers)?)
    }

    /// The negative log marginal likelihood of a training batch (thesis
    /// Algorithm 5): the batch `x` (`m x E`) through the network in train
    /// mode (parameters `net`, in the order of [`Mlp::param_vars`]), then
    /// `gp`'s fused marginal likelihood of `y` (`m x 1`) under the base
    /// kernel with `hypers` (natural values). One `1 x 1` node whose
    /// gradient reaches every parameter, and the batch-norm statistics of
    /// the batch (the running averages are not touched).
    pub fn neg_log_marginal_likelihood(
        &self,
        tape: &mut Tape,
        mll: &MarginalLikelihood,
        x: Var,
        y: Var,
        net: &[Var],
        hypers: &GpVars,
    ) -> Result<(Var, Vec<BatchStats>)> {
        let (_, l) = tape.shape(hypers.lengthscales)?;
        check_architecture(&self.network, l, "the number of lengthscales")?;
        let (phi, stats) = self.network.forward_train_on_tape(tape, x, net)?;
        let nlml = mll.neg_log_marginal_likelihood(tape, &self.base, phi, y, hypers)?;
        Ok((nlml, stats))
    }
}

/// [`DklError::ArchitectureMismatch`] unless the network's output width is
/// `kernel_input`.
pub(crate) fn check_architecture(network: &Mlp, kernel_input: usize, what: &'static str) -> Result<()> {
    if network.output_dim() != kernel_input {
        return Err(DklError::ArchitectureMismatch {
            network_output: network.output_dim(),
            kernel_input,
            what,
        });
    }
    Ok(())
}
