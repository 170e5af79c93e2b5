//! A deep kernel whose network is the identity map is the plain GP: the
//! same marginal likelihood, gradients and predictions as `gp::ExactGp`,
//! to 1e-10.

use ad_core::Tape;
use ad_core::testing::{random_matrix, rng};
use dkl::{DeepKernel, DklConfig, DklGp, Mlp, Standardize};
use gp::{
    ExactGp, GpConfig, GpVars, Hyperparameters, KernelKind, MarginalLikelihood, Predictive, StandardizeConfig,
    VarianceKind,
};

use super::common::{max_abs_diff, toy_data};

const TOL: f64 = 1e-10;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= TOL * a.abs().max(b.abs()).max(1.0)
}

fn pair(standardize: bool, kernel: KernelKind) -> (ExactGp, DklGp) {
    let (x, y) = toy_data(40, 3, 11);
    let mut gc = GpConfig::with_kernel(kernel);
    gc.standardize = StandardizeConfig {
        inputs: standardize,
        targets: standardize,
    };
    let mut g = ExactGp::new(gc, x.as_ref(), y.as_ref()).unwrap();
    g.set_hyperparameters(Hyperparameters::new(vec![0.7, 1.3, 0.9], 1.4, 0.02))
        .unwrap();
    let dc = DklConfig {
        standardize: Standardize {
            inputs: standardize,
            targets: standardize,
        },
        ..DklConfig::default()
    };
    let dk = DeepKernel::new(kernel, Mlp::identity(3));
    let mut d = DklGp::with_kernel(dc, dk, x.as_ref(), y.as_ref()).unwrap();
    // Same model units (the lengthscales of the deep kernel live in feature
    // space, which for the identity network is the standardised input space).
    d.set_model_hyperparameters(g.model_hyperparameters().clone()).unwrap();
    (g, d)
}

#[test]
fn identity_network_matches_the_plain_gp() {
    for standardize in [false, true] {
        for kernel in [
            KernelKind::SquaredExponential,
            KernelKind::Matern32,
            KernelKind::Matern52,
        ] {
            let (g, d) = pair(standardize, kernel);
            let lg = g.log_marginal_likelihood().unwrap();
            let ld = d.log_marginal_likelihood().unwrap();
            println!("standardize {standardize} {kernel}: log marginal likelihood gp {lg:.15e} dkl {ld:.15e}");
            assert!(close(lg, ld), "{lg} vs {ld}");
            let mut r = rng(5);
            let xt = random_matrix(&mut r, 25, 3);
            for kind in [VarianceKind::Latent, VarianceKind::Noisy] {
                let pg = g.predict(xt.as_ref(), kind).unwrap();
                let pd = d.predict(xt.as_ref(), kind).unwrap();
                let dm = max_abs_diff(pg.mean.as_ref(), pd.mean.as_ref());
                let dv = max_abs_diff(pg.variance.as_ref(), pd.variance.as_ref());
                assert!(dm < TOL && dv < TOL, "{kind:?}: mean diff {dm:e}, variance diff {dv:e}");
            }
            let cg = g.predict_covariance(xt.as_ref()).unwrap();
            let cd = d.predict_covariance(xt.as_ref()).unwrap();
            assert!(max_abs_diff(cg.as_ref(), cd.as_ref()) < TOL);
            // On the tape: values and input gradients.
            let mut grads = Vec::new();
            for model in [&g as &dyn TapeModel, &d] {
                let mut tape = Tape::new();
                let xv = tape.param(xt.clone());
                let (m, v) = model.tape(&mut tape, xv);
                let s = tape.hcat(&[m, v]).unwrap();
                let total = tape.sum(s).unwrap();
                tape.backward(total).unwrap();
                grads.push((tape.value(s).unwrap().to_owned(), tape.grad(xv).unwrap().to_owned()));
            }
            assert!(max_abs_diff(grads[0].0.as_ref(), grads[1].0.as_ref()) < TOL);
            assert!(max_abs_diff(grads[0].1.as_ref(), grads[1].1.as_ref()) < TOL);
        }
    }
}

/// Both models through `Predictive` on the tape (different error types).
trait TapeModel {
    fn tape(&self, tape: &mut Tape, x: ad_core::Var) -> (ad_core::Var, ad_core::Var);
}

impl TapeModel for ExactGp {
    fn tape(&self, tape: &mut Tape, x: ad_core::Var) -> (ad_core::Var, ad_core::Var) {
        let p = self.predict_on_tape(tape, x, VarianceKind::Latent).unwrap();
        (p.mean, p.variance)
    }
}

impl TapeModel for DklGp {
    fn tape(&self, tape: &mut Tape, x: ad_core::Var) -> (ad_core::Var, ad_core::Var) {
        let p = self.predict_on_tape(tape, x, VarianceKind::Latent).unwrap();
        (p.mean, p.variance)
    }
}

#[test]
fn identity_network_marginal_likelihood_gradient_matches() {
    let (g, d) = pair(false, KernelKind::SquaredExponential);
    let (lg, grad_g) = g.log_marginal_likelihood_and_gradient().unwrap();
    // The deep kernel's mini-batch objective on the whole data set.
    let h = d.model_hyperparameters().clone();
    let mut tape = Tape::new();
    let x = tape.constant(d.inputs().to_owned());
    let y = tape.constant(d.targets().to_owned());
    let net = d.network().param_vars(&mut tape);
    let vars = GpVars {
        lengthscales: tape.param_slice(1, 3, &h.lengthscales).unwrap(),
        signal_variance: tape.param_scalar(h.signal_variance),
        noise_variance: tape.param_scalar(h.noise_variance),
    };
    let (nl, stats) = d
        .kernel()
        .neg_log_marginal_likelihood(&mut tape, &MarginalLikelihood::new(), x, y, &net, &vars)
        .unwrap();
    assert!(stats.is_empty());
    let v = tape.scalar_value(nl).unwrap();
    assert!(close(-v, lg), "{} vs {lg}", -v);
    tape.backward(nl).unwrap();
    let gl = tape.grad(vars.lengthscales).unwrap();
    for k in 0..3 {
        assert!(close(-gl[(0, k)], grad_g.lengthscales[k]), "lengthscale {k}");
    }
    assert!(close(
        -tape.grad(vars.signal_variance).unwrap()[(0, 0)],
        grad_g.signal_variance
    ));
    assert!(close(
        -tape.grad(vars.noise_variance).unwrap()[(0, 0)],
        grad_g.noise_variance
    ));
}
