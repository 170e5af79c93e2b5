//! `network.skip_input`: `Phi(x) = [f(x), x]` in every mode, on and off the
//! tape, and what it is for: predictive variance that grows away from the
//! data.

use ad_core::{Mat, Tape};
use dkl::{DklGp, Mlp, NetworkConfig};
use gp::{Predictive, VarianceKind};

use super::common::{max_abs_diff, small_config, toy_data};

fn nets() -> (Mlp, Mlp) {
    let cfg = NetworkConfig {
        hidden: vec![6, 5],
        output_dim: Some(2),
        ..NetworkConfig::default()
    };
    let plain = Mlp::new(3, &cfg).unwrap();
    let skip = Mlp::new(
        3,
        &NetworkConfig {
            skip_input: true,
            ..cfg
        },
    )
    .unwrap();
    (plain, skip)
}

/// `[a, b]` side by side.
fn hcat(a: &Mat<f64>, b: &Mat<f64>) -> Mat<f64> {
    Mat::from_fn(a.nrows(), a.ncols() + b.ncols(), |i, j| {
        if j < a.ncols() {
            a[(i, j)]
        } else {
            b[(i, j - a.ncols())]
        }
    })
}

#[test]
fn the_skipped_input_follows_the_features_in_every_mode() {
    let (plain, skip) = nets();
    assert_eq!((plain.output_dim(), skip.output_dim()), (2, 5));
    assert_eq!(plain.parameters(), skip.parameters(), "the option adds no parameters");
    let x = Mat::from_fn(7, 3, |i, j| ((i * 5 + j * 3) % 7) as f64 / 3.0 - 1.0);
    let eval = hcat(&plain.features(x.as_ref()).unwrap(), &x);
    assert_eq!(skip.features(x.as_ref()).unwrap(), eval);
    let train = hcat(&plain.features_train(x.as_ref()).unwrap(), &x);
    assert_eq!(skip.features_train(x.as_ref()).unwrap(), train);

    let mut tape = Tape::new();
    let xv = tape.constant(x.clone());
    let vars = skip.param_vars(&mut tape);
    let (phi, _) = skip.forward_train_on_tape(&mut tape, xv, &vars).unwrap();
    assert!(max_abs_diff(tape.value(phi).unwrap(), train.as_ref()) < 1e-12);
    let phi = skip.forward_eval_on_tape(&mut tape, xv, &vars).unwrap();
    assert!(max_abs_diff(tape.value(phi).unwrap(), eval.as_ref()) < 1e-12);
    let folded = skip.eval_network();
    assert_eq!(folded.output_dim(), 5);
    assert!(max_abs_diff(folded.forward(x.as_ref()).as_ref(), eval.as_ref()) < 1e-12);
    let phi = folded.forward_on_tape(&mut tape, xv).unwrap();
    assert!(max_abs_diff(tape.value(phi).unwrap(), eval.as_ref()) < 1e-12);
}

#[test]
fn far_from_the_data_the_variance_returns_to_the_prior() {
    let (x, y) = toy_data(40, 2, 3);
    let mut c = small_config();
    c.network.skip_input = true;
    c.training.epochs = 50;
    c.training.batch_size = 20;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    m.fit().unwrap();
    let sf2 = m.hyperparameters().signal_variance;
    // The inputs lie in [-1, 1]^2; 30 units away the ARD factor on the
    // appended input is ~0 whatever the learned features do.
    let far = Mat::from_fn(1, 2, |_, j| 30.0 + j as f64);
    let p = m.predict(far.as_ref(), VarianceKind::Latent).unwrap();
    assert!(
        (p.variance[(0, 0)] - sf2).abs() < 1e-3 * sf2,
        "latent variance {} against the prior {sf2}",
        p.variance[(0, 0)]
    );
}
