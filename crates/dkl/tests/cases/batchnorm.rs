//! Batch norm against hand-computed values, in both modes.

use ad_core::Tape;
use dkl::{BatchNorm, DklError, Mlp, NetworkConfig};
use faer::{Mat, mat};

use super::common::max_abs_diff;

const EPS: f64 = 1e-5;

/// The batch of the hand computation: column means 3 and 6, biased
/// variances 8/3 and 32/3, unbiased 4 and 16.
fn batch() -> Mat<f64> {
    mat![[1.0, 2.0], [3.0, 6.0], [5.0, 10.0]]
}

fn layer() -> BatchNorm {
    let bn = BatchNorm::new(2, 0.1, EPS);
    assert_eq!(
        (bn.running_mean(), bn.running_var()),
        (&[0.0, 0.0][..], &[1.0, 1.0][..])
    );
    bn
}

#[test]
fn train_mode_matches_the_hand_computation() {
    let bn = layer();
    let x = batch();
    // y = gamma (x - mu) / sqrt(s2 + eps) + beta with gamma = (2, 0.5), beta = (1, -1).
    let s0 = (8.0f64 / 3.0 + EPS).sqrt();
    let s1 = (32.0f64 / 3.0 + EPS).sqrt();
    let want = mat![
        [2.0 * -2.0 / s0 + 1.0, 0.5 * -4.0 / s1 - 1.0],
        [1.0, -1.0],
        [2.0 * 2.0 / s0 + 1.0, 0.5 * 4.0 / s1 - 1.0],
    ];
    let mut tape = Tape::new();
    let xv = tape.constant(x.clone());
    let g = tape.param(mat![[2.0, 0.5]]);
    let b = tape.param(mat![[1.0, -1.0]]);
    let (y, stats) = bn.forward_train_on_tape(&mut tape, xv, g, b).unwrap();
    assert!(max_abs_diff(tape.value(y).unwrap(), want.as_ref()) < 1e-14);
    assert_eq!(stats.batch_size, 3);
    assert!((stats.mean[0] - 3.0).abs() < 1e-15 && (stats.mean[1] - 6.0).abs() < 1e-15);
    assert!((stats.variance[0] - 8.0 / 3.0).abs() < 1e-14);
    assert!((stats.variance[1] - 32.0 / 3.0).abs() < 1e-14);

    // Off the tape, with gamma = 1, beta = 0: the normalised activations.
    let (xhat, _) = bn.forward_train(x.as_ref()).unwrap();
    for (k, v) in [(0, 8.0f64 / 3.0), (1, 32.0 / 3.0)] {
        let mean: f64 = (0..3).map(|i| xhat[(i, k)]).sum::<f64>() / 3.0;
        let var: f64 = (0..3).map(|i| (xhat[(i, k)] - mean).powi(2)).sum::<f64>() / 3.0;
        assert!(mean.abs() < 1e-15, "feature {k}: batch mean {mean}");
        // Variance 1 up to eps: exactly s2 / (s2 + eps).
        assert!((var - v / (v + EPS)).abs() < 1e-14, "feature {k}: batch variance {var}");
        assert!((var - 1.0).abs() < 1e-5);
    }
}

#[test]
fn running_statistics_and_eval_mode() {
    let mut bn = layer();
    let (_, stats) = bn.forward_train(batch().as_ref()).unwrap();
    bn.update(&stats);
    // (1 - 0.1) * 0 + 0.1 * mean; (1 - 0.1) * 1 + 0.1 * unbiased variance.
    assert!((bn.running_mean()[0] - 0.3).abs() < 1e-15);
    assert!((bn.running_mean()[1] - 0.6).abs() < 1e-15);
    assert!((bn.running_var()[0] - 1.3).abs() < 1e-15);
    assert!((bn.running_var()[1] - 2.5).abs() < 1e-15);
    // Eval mode uses the running statistics, whatever the batch (even one row).
    let x = mat![[2.0, -1.0]];
    let want = mat![[
        (2.0 - 0.3) / (1.3f64 + EPS).sqrt(),
        (-1.0 - 0.6) / (2.5f64 + EPS).sqrt()
    ]];
    let y = bn.forward_eval(x.as_ref()).unwrap();
    assert!(max_abs_diff(y.as_ref(), want.as_ref()) < 1e-15);
    let mut tape = Tape::new();
    let xv = tape.param(x.clone());
    let g = tape.constant(mat![[1.0, 1.0]]);
    let b = tape.constant(mat![[0.0, 0.0]]);
    let yv = bn.forward_eval_on_tape(&mut tape, xv, g, b).unwrap();
    assert!(max_abs_diff(tape.value(yv).unwrap(), want.as_ref()) < 1e-15);
    // A second update: the same recursion again.
    bn.update(&stats);
    assert!((bn.running_mean()[0] - (0.9 * 0.3 + 0.3)).abs() < 1e-15);
    assert!((bn.running_var()[1] - (0.9 * 2.5 + 1.6)).abs() < 1e-14);
}

#[test]
fn a_batch_of_one_is_an_error_in_train_mode_only() {
    let bn = layer();
    let one = mat![[1.0, 2.0]];
    assert!(matches!(
        bn.forward_train(one.as_ref()),
        Err(DklError::BatchTooSmall { size: 1 })
    ));
    let mut tape = Tape::new();
    let xv = tape.constant(one.clone());
    let g = tape.param(mat![[1.0, 1.0]]);
    let b = tape.param(mat![[0.0, 0.0]]);
    let e = bn.forward_train_on_tape(&mut tape, xv, g, b).unwrap_err();
    assert!(e.to_string().contains("needs at least two"), "{e}");
    assert!(bn.forward_eval(one.as_ref()).is_ok());
}

#[test]
fn network_modes_on_and_off_the_tape_agree() {
    let mut net = Mlp::new(3, &NetworkConfig::default()).unwrap();
    let x = Mat::from_fn(10, 3, |i, j| ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0);
    // Train mode: the tape and the off-tape forward agree; the statistics move the running averages.
    let mut tape = Tape::new();
    let xv = tape.constant(x.clone());
    let vars = net.param_vars(&mut tape);
    let (phi, stats) = net.forward_train_on_tape(&mut tape, xv, &vars).unwrap();
    assert_eq!(stats.len(), 3);
    let off = net.features_train(x.as_ref()).unwrap();
    assert!(max_abs_diff(tape.value(phi).unwrap(), off.as_ref()) < 1e-12);
    let before = net.hidden_layers()[0].norm.as_ref().unwrap().running_mean()[0];
    net.update_running_stats(&stats).unwrap();
    let after = net.hidden_layers()[0].norm.as_ref().unwrap().running_mean()[0];
    assert!((after - (0.9 * before + 0.1 * stats[0].mean[0])).abs() < 1e-15);
    // Eval mode: the folded network equals the layer-by-layer map.
    let mut tape = Tape::new();
    let xv = tape.constant(x.clone());
    let vars = net.param_vars(&mut tape);
    let phi = net.forward_eval_on_tape(&mut tape, xv, &vars).unwrap();
    let folded = net.features(x.as_ref()).unwrap();
    assert!(max_abs_diff(tape.value(phi).unwrap(), folded.as_ref()) < 1e-12);
    let eval = net.eval_network();
    let xv2 = tape.constant(x.clone());
    let phi2 = eval.forward_on_tape(&mut tape, xv2).unwrap();
    assert!(max_abs_diff(tape.value(phi2).unwrap(), folded.as_ref()) < 1e-12);
    // Eval mode differs from train mode (running averages are not batch statistics yet).
    assert!(max_abs_diff(folded.as_ref(), off.as_ref()) > 1e-3);
}
