//! Gradient checks against finite differences (ad-core's `check_vjp`: a
//! random tangent and cotangent, central differences with Richardson
//! extrapolation): the mini-batch negative log marginal likelihood with
//! respect to the network weights, the batch-norm parameters and the kernel
//! hyperparameters; the eval-mode predictive mean and variance with respect
//! to the test inputs; the eval-mode deep kernel matrix.

use ad_core::testing::{CheckOptions, check_vjp, proptest_config, random_matrix, rng};
use ad_core::{Mat, Tape, Var};
use dkl::{Activation, DeepKernel, DklConfig, Mlp, MultiDkl, NetworkConfig};
use gp::{GpVars, KernelKind, KernelVars, MarginalLikelihood, Predictive, VarianceKind};
use proptest::prelude::*;

use super::common::{small_config, toy_data, trained_small};

const TOL: f64 = 1e-6;

fn activation(k: usize) -> Activation {
    [Activation::Relu, Activation::Tanh, Activation::Elu][k % 3]
}

/// Which parameters a check perturbs.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Group {
    Weights,
    BatchNorm,
    Hyperparameters,
}

/// For each network parameter matrix: whether it is a batch-norm parameter.
fn is_bn_param(net: &Mlp) -> Vec<bool> {
    let mut v = Vec::new();
    for h in net.hidden_layers() {
        v.extend([false, false]);
        if h.norm.is_some() {
            v.extend([true, true]);
        }
    }
    v.extend([false, false]);
    v
}

/// A perturbed network (gamma and beta away from 1 and 0) with `kernel`,
/// its input appended to its output with `skip`.
fn setup(seed: u64, act: usize, kernel: KernelKind, skip: bool) -> (DeepKernel, Mat<f64>, Mat<f64>, Vec<Mat<f64>>) {
    let cfg = NetworkConfig {
        hidden: vec![6, 5],
        activation: activation(act),
        seed,
        skip_input: skip,
        ..NetworkConfig::default()
    };
    let mut net = Mlp::new(3, &cfg).unwrap();
    let mut r = rng(seed ^ 0xabc);
    let noise = random_matrix(&mut r, net.num_parameters(), 1);
    let p: Vec<f64> = net
        .parameters()
        .iter()
        .enumerate()
        .map(|(i, v)| v + 0.2 * noise[(i, 0)])
        .collect();
    net.set_parameters(&p).unwrap();
    let x = random_matrix(&mut r, 8, 3);
    let y = random_matrix(&mut r, 8, 1);
    let p = net.output_dim();
    let u = random_matrix(&mut r, 1, p + 2);
    let hypers = vec![
        Mat::from_fn(1, p, |_, k| 1.0 + 0.5 * u[(0, k)]),
        Mat::from_fn(1, 1, |_, _| 1.2 + 0.5 * u[(0, p)]),
        Mat::from_fn(1, 1, |_, _| 0.06 + 0.04 * u[(0, p + 1)]),
    ];
    (DeepKernel::new(kernel, net), x, y, hypers)
}

/// The mini-batch NLML as a function of one group of parameters.
fn check_nlml(seed: u64, act: usize, kernel: KernelKind, group: Group, skip: bool) -> f64 {
    let (dk, x, y, hypers) = setup(seed, act, kernel, skip);
    let net_mats = dk.network().parameter_matrices();
    let bn = is_bn_param(dk.network());
    let in_group: Vec<bool> = bn
        .iter()
        .map(|&b| match group {
            Group::Weights => !b,
            Group::BatchNorm => b,
            Group::Hyperparameters => false,
        })
        .collect();
    let mut inputs: Vec<Mat<f64>> = net_mats
        .iter()
        .zip(&in_group)
        .filter(|(_, g)| **g)
        .map(|(m, _)| m.clone())
        .collect();
    if group == Group::Hyperparameters {
        inputs.extend(hypers.iter().cloned());
    }
    let f = |tape: &mut Tape, vars: &[Var]| {
        let mut it = vars.iter().copied();
        let net_vars: Vec<Var> = net_mats
            .iter()
            .zip(&in_group)
            .map(|(m, &g)| {
                if g {
                    it.next().unwrap()
                } else {
                    tape.constant(m.clone())
                }
            })
            .collect();
        let hv: Vec<Var> = if group == Group::Hyperparameters {
            it.collect()
        } else {
            hypers.iter().map(|h| tape.constant(h.clone())).collect()
        };
        let xv = tape.constant(x.clone());
        let yv = tape.constant(y.clone());
        let gv = GpVars {
            lengthscales: hv[0],
            signal_variance: hv[1],
            noise_variance: hv[2],
        };
        let (nl, _) = dk
            .neg_log_marginal_likelihood(tape, &MarginalLikelihood::new(), xv, yv, &net_vars, &gv)
            .map_err(|e| match e {
                dkl::DklError::Ad(a) => a,
                other => panic!("{other}"),
            })?;
        Ok(nl)
    };
    let opts = CheckOptions {
        step: 1e-5,
        seed,
        ..CheckOptions::default()
    };
    let c = check_vjp(f, &inputs, opts).unwrap();
    assert!(c.ad.abs() > 1e-8, "a trivial gradient is no check: {c:?}");
    c.rel_error
}

proptest! {
    #![proptest_config(proptest_config(10))]

    #[test]
    fn nlml_gradient_wrt_network_weights(seed in 0u64..10_000, act in 0usize..3) {
        let e = check_nlml(seed, act, KernelKind::SquaredExponential, Group::Weights, false);
        prop_assert!(e < TOL, "relative error {e:e}");
    }

    #[test]
    fn nlml_gradient_wrt_batch_norm_parameters(seed in 0u64..10_000, act in 0usize..3) {
        let e = check_nlml(seed, act, KernelKind::SquaredExponential, Group::BatchNorm, false);
        prop_assert!(e < TOL, "relative error {e:e}");
    }

    #[test]
    fn nlml_gradient_wrt_kernel_hyperparameters(seed in 0u64..10_000, act in 0usize..3) {
        let e = check_nlml(seed, act, KernelKind::SquaredExponential, Group::Hyperparameters, false);
        prop_assert!(e < TOL, "relative error {e:e}");
    }

    #[test]
    fn nlml_gradient_through_the_skipped_input(seed in 0u64..10_000, act in 0usize..3) {
        for g in [Group::Weights, Group::BatchNorm, Group::Hyperparameters] {
            let e = check_nlml(seed, act, KernelKind::SquaredExponential, g, true);
            prop_assert!(e < TOL, "{g:?}: relative error {e:e}");
        }
    }

    #[test]
    fn nlml_gradient_with_matern_kernels(seed in 0u64..10_000, m52 in proptest::bool::ANY) {
        let k = if m52 { KernelKind::Matern52 } else { KernelKind::Matern32 };
        for g in [Group::Weights, Group::BatchNorm, Group::Hyperparameters] {
            let e = check_nlml(seed, 1, k, g, false);
            prop_assert!(e < TOL, "{g:?}: relative error {e:e}");
        }
    }
}

/// The eval-mode prediction (means then variances) as a function of the
/// test inputs.
fn check_prediction<M: Predictive<Error = dkl::DklError>>(model: &M, seed: u64, kind: VarianceKind) -> f64 {
    let mut r = rng(seed);
    let x = random_matrix(&mut r, 4, model.input_dim());
    let f = |tape: &mut Tape, vars: &[Var]| {
        let p = model.predict_on_tape(tape, vars[0], kind).map_err(|e| match e {
            dkl::DklError::Ad(a) => a,
            other => panic!("{other}"),
        })?;
        tape.hcat(&[p.mean, p.variance])
    };
    let opts = CheckOptions {
        seed,
        ..CheckOptions::default()
    };
    let c = check_vjp(f, &[x], opts).unwrap();
    assert!(c.ad.abs() > 1e-10, "{c:?}");
    c.rel_error
}

proptest! {
    #![proptest_config(proptest_config(8))]

    #[test]
    fn eval_prediction_gradient_wrt_inputs(seed in 0u64..10_000, noisy in proptest::bool::ANY) {
        let model = trained_small(30, 3, seed);
        let kind = if noisy { VarianceKind::Noisy } else { VarianceKind::Latent };
        let e = check_prediction(&model, seed, kind);
        prop_assert!(e < TOL, "relative error {e:e}");
    }

    #[test]
    fn multi_output_prediction_gradient_wrt_inputs(seed in 0u64..10_000, shared in proptest::bool::ANY) {
        let (x, y1) = toy_data(30, 3, seed);
        let y = Mat::from_fn(30, 2, |i, a| if a == 0 { y1[(i, 0)] } else { x[(i, 1)] * x[(i, 2)] });
        let mut c: DklConfig = small_config();
        c.training.batch_size = 10;
        c.shared_network = shared;
        let mut model = MultiDkl::new(c, x.as_ref(), y.as_ref()).unwrap();
        model.fit().unwrap();
        let e = check_prediction(&model, seed, VarianceKind::Latent);
        prop_assert!(e < TOL, "relative error {e:e}");
    }

    #[test]
    fn prediction_gradient_wrt_inputs_through_the_skipped_input(seed in 0u64..10_000) {
        let (x, y) = toy_data(30, 3, seed);
        let mut c: DklConfig = small_config();
        c.training.batch_size = 10;
        c.network.skip_input = true;
        let mut model = MultiDkl::new(c, x.as_ref(), y.as_ref()).unwrap();
        model.fit().unwrap();
        for kind in [VarianceKind::Latent, VarianceKind::Noisy] {
            let e = check_prediction(&model, seed, kind);
            prop_assert!(e < TOL, "{kind:?}: relative error {e:e}");
        }
    }

    #[test]
    fn mean_alone_gradient_and_value(seed in 0u64..10_000, shared in proptest::bool::ANY, skip in proptest::bool::ANY) {
        let (x, y1) = toy_data(30, 3, seed);
        let y = Mat::from_fn(30, 2, |i, a| if a == 0 { y1[(i, 0)] } else { x[(i, 1)] * x[(i, 2)] });
        let mut c: DklConfig = small_config();
        c.training.batch_size = 10;
        c.shared_network = shared;
        c.network.skip_input = skip;
        let mut model = MultiDkl::new(c, x.as_ref(), y.as_ref()).unwrap();
        model.fit().unwrap();
        let xt = random_matrix(&mut rng(seed + 3), 4, 3);
        let f = |tape: &mut Tape, vars: &[Var]| {
            model.predict_mean_on_tape(tape, vars[0]).map_err(|e| match e {
                dkl::DklError::Ad(a) => a,
                other => panic!("{other}"),
            })
        };
        let c = check_vjp(f, std::slice::from_ref(&xt), CheckOptions { seed, ..CheckOptions::default() }).unwrap();
        prop_assert!(c.rel_error < TOL, "{c:?}");
        let mut tape = Tape::new();
        let xv = tape.constant(xt.clone());
        let full = model.predict_on_tape(&mut tape, xv, VarianceKind::Latent).unwrap();
        let alone = model.predict_mean_on_tape(&mut tape, xv).unwrap();
        prop_assert_eq!(tape.value(full.mean).unwrap(), tape.value(alone).unwrap());
    }

    #[test]
    fn eval_kernel_matrix_gradient(seed in 0u64..10_000, act in 0usize..3) {
        let (dk, x, _, hypers) = setup(seed, act, KernelKind::SquaredExponential, false);
        let mut r = rng(seed + 1);
        let b = random_matrix(&mut r, 5, 3);
        let net_mats = dk.network().parameter_matrices();
        let mut inputs = vec![x.clone(), b];
        inputs.extend(net_mats.iter().cloned());
        inputs.extend(hypers[..2].iter().cloned());
        let k = net_mats.len();
        let f = |tape: &mut Tape, vars: &[Var]| {
            let hv = KernelVars { lengthscales: vars[2 + k], signal_variance: vars[3 + k] };
            dk.matrix_on_tape(tape, vars[0], vars[1], &vars[2..2 + k], hv).map_err(|e| match e {
                dkl::DklError::Ad(a) => a,
                other => panic!("{other}"),
            })
        };
        let c = check_vjp(f, &inputs, CheckOptions { step: 1e-5, seed, ..CheckOptions::default() }).unwrap();
        prop_assert!(c.rel_error < TOL, "{c:?}");
    }
}

/// The largest relative errors over a fixed set of seeds, printed for the
/// record (`cargo test -p dkl -- --nocapture gradient_check_summary`).
#[test]
fn gradient_check_summary() {
    for (name, group) in [
        ("network weights", Group::Weights),
        ("batch-norm parameters", Group::BatchNorm),
        ("kernel hyperparameters", Group::Hyperparameters),
    ] {
        let mut worst: f64 = 0.0;
        for seed in 0..6 {
            for act in 0..3 {
                worst = worst.max(check_nlml(seed, act, KernelKind::SquaredExponential, group, false));
            }
        }
        println!("mini-batch NLML gradient w.r.t. {name}: max relative error {worst:.2e} (18 checks)");
        assert!(worst < TOL);
    }
    let mut worst: f64 = 0.0;
    for seed in 0..4 {
        let model = trained_small(30, 3, seed);
        for kind in [VarianceKind::Latent, VarianceKind::Noisy] {
            worst = worst.max(check_prediction(&model, seed, kind));
        }
    }
    println!("eval-mode predictive mean and variance w.r.t. the input: max relative error {worst:.2e} (8 checks)");
    assert!(worst < TOL);
}
