//! Training (thesis Algorithm 5): seeded, mini-batched or full-batch, with
//! validation loss, early stopping, weight decay, and the reset to the full
//! data afterwards.

use ad_core::optim::Control;
use dkl::{DklGp, EarlyStopping, MultiDkl, StopCause};
use faer::Mat;
use gp::prior::HyperPriors;
use gp::{Predictive, VarianceKind};

use super::common::{small_config, toy_data};

fn weight_norm(m: &DklGp) -> f64 {
    m.network().parameters().iter().map(|w| w * w).sum::<f64>().sqrt()
}

#[test]
fn training_is_seeded_and_improves_the_likelihood() {
    let (x, y) = toy_data(40, 3, 1);
    let (xt, _) = toy_data(5, 3, 2);
    let mut c = small_config();
    c.training.epochs = 40;
    c.training.batch_size = 16;
    let fit = |c: &dkl::DklConfig| {
        let mut m = DklGp::new(c.clone(), x.as_ref(), y.as_ref()).unwrap();
        let before = m.log_marginal_likelihood().unwrap();
        let r = m.fit().unwrap();
        (m, before, r)
    };
    let (a, before, ra) = fit(&c);
    let (b, _, _) = fit(&c);
    assert_eq!(
        a.predict(xt.as_ref(), VarianceKind::Latent).unwrap(),
        b.predict(xt.as_ref(), VarianceKind::Latent).unwrap()
    );
    assert!(
        ra.log_marginal_likelihood > before,
        "{} <= {before}",
        ra.log_marginal_likelihood
    );
    assert!(ra.epochs.last().unwrap().train_loss < ra.epochs[0].train_loss);
    assert_eq!(ra.steps, 40 * 3);
    assert_eq!(
        (ra.batch_size, ra.learning_rate, ra.stop),
        (16, 1e-3, StopCause::Epochs)
    );
    assert_eq!(ra.hyperparameters, vec![a.hyperparameters()]);
    // Another shuffling seed, another result.
    c.training.seed = 5;
    let (d, _, _) = fit(&c);
    assert_ne!(
        a.predict(xt.as_ref(), VarianceKind::Latent).unwrap(),
        d.predict(xt.as_ref(), VarianceKind::Latent).unwrap()
    );
    // The running statistics moved away from (0, 1).
    let bn = a.network().hidden_layers()[0].norm.as_ref().unwrap();
    assert!(bn.running_var().iter().any(|v| (v - 1.0).abs() > 1e-3));
}

#[test]
fn full_batch_mode_takes_one_step_per_epoch_at_the_larger_rate() {
    let (x, y) = toy_data(30, 2, 3);
    let mut c = small_config();
    c.training.full_batch = true;
    c.training.epochs = 25;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let r = m.fit().unwrap();
    assert_eq!((r.steps, r.batch_size, r.learning_rate), (25, 30, 1e-2));
}

#[test]
fn validation_split_records_losses_and_the_posterior_uses_all_data() {
    let (x, y) = toy_data(40, 2, 4);
    let mut c = small_config();
    c.training.validation_fraction = 0.25;
    c.training.epochs = 12;
    c.training.batch_size = 10;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let mut seen = Vec::new();
    let r = m
        .fit_observed(|rec| {
            seen.push(*rec);
            Control::Continue
        })
        .unwrap();
    assert_eq!((r.train_size, r.validation_size), (30, 10));
    assert_eq!(r.steps, 12 * 3);
    assert_eq!(seen, r.epochs);
    assert!(r.epochs.iter().all(|e| e.validation_loss.is_some_and(f64::is_finite)));
    // Reset to the full data set after training.
    assert_eq!(m.posterior().unwrap().len(), 40);
}

#[test]
fn early_stopping_and_observer_stop() {
    let (x, y) = toy_data(40, 2, 5);
    let mut c = small_config();
    c.training.validation_fraction = 0.3;
    c.training.epochs = 2000;
    c.training.full_batch = true;
    c.training.learning_rate = Some(0.05);
    c.training.early_stopping = Some(EarlyStopping {
        patience: 5,
        ..EarlyStopping::default()
    });
    let mut m = DklGp::new(c.clone(), x.as_ref(), y.as_ref()).unwrap();
    let r = m.fit().unwrap();
    assert_eq!(r.stop, StopCause::EarlyStopping);
    assert!(r.epochs.len() < 2000);
    let best = r.best_epoch.unwrap();
    assert_eq!(best + 5 + 1, r.epochs.len());
    let best_val = r.epochs[best].validation_loss.unwrap();
    assert!(r.epochs.iter().all(|e| e.validation_loss.unwrap() >= best_val));

    c.training.early_stopping = None;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let r = m
        .fit_observed(|rec| {
            if rec.epoch == 2 {
                Control::Stop
            } else {
                Control::Continue
            }
        })
        .unwrap();
    assert_eq!((r.stop, r.epochs.len()), (StopCause::Observer, 3));
}

#[test]
fn weight_decay_shrinks_the_network() {
    let (x, y) = toy_data(30, 2, 6);
    let mut c = small_config();
    c.training.epochs = 60;
    c.training.full_batch = true;
    let mut plain = DklGp::new(c.clone(), x.as_ref(), y.as_ref()).unwrap();
    c.training.weight_decay = 1.0;
    let mut decayed = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    plain.fit().unwrap();
    decayed.fit().unwrap();
    assert!(
        weight_norm(&decayed) < weight_norm(&plain),
        "{} vs {}",
        weight_norm(&decayed),
        weight_norm(&plain)
    );
}

#[test]
fn fixed_hyperparameters_and_priors() {
    let (x, y) = toy_data(30, 2, 7);
    let mut c = small_config();
    c.fixed.noise_variance = true;
    c.initial.noise_variance = Some(0.05);
    c.priors = Some(HyperPriors::default());
    c.training.full_batch = true;
    c.training.epochs = 20;
    let mut m = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let before = m.hyperparameters();
    let r = m.fit().unwrap();
    assert!((m.hyperparameters().noise_variance - 0.05).abs() < 1e-15);
    assert_ne!(m.hyperparameters().signal_variance, before.signal_variance);
    assert!(r.epochs.iter().all(|e| e.train_loss.is_finite()));
}

#[test]
fn shared_network_trains_all_outputs_jointly() {
    let (x, y1) = toy_data(40, 3, 8);
    let y = Mat::from_fn(40, 2, |i, a| if a == 0 { y1[(i, 0)] } else { x[(i, 0)] - x[(i, 2)] });
    let mut c = small_config();
    c.shared_network = true;
    c.training.epochs = 30;
    c.training.batch_size = 20;
    let mut m = MultiDkl::new(c, x.as_ref(), y.as_ref()).unwrap();
    let before = m.log_marginal_likelihood().unwrap();
    let r = m.fit().unwrap();
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].hyperparameters.len(), 2);
    assert!(r[0].log_marginal_likelihood > before);
    assert!((r[0].log_marginal_likelihood - m.log_marginal_likelihood().unwrap()).abs() < 1e-9);
}

#[test]
fn new_data_is_used_by_the_posterior() {
    let (x, y) = toy_data(30, 2, 9);
    let mut m = DklGp::new(small_config(), x.subrows(0, 20), y.subrows(0, 20)).unwrap();
    m.fit().unwrap();
    assert_eq!(m.posterior().unwrap().len(), 20);
    m.append(x.subrows(20, 10), y.subrows(20, 10)).unwrap();
    assert_eq!(m.posterior().unwrap().len(), 30);
    assert_eq!(m.len(), 30);
    let (x2, y2) = toy_data(12, 2, 10);
    m.set_data(x2.as_ref(), y2.as_ref()).unwrap();
    assert_eq!(m.posterior().unwrap().len(), 12);
    let mut mm = MultiDkl::new(
        small_config(),
        x.subrows(0, 20),
        Mat::from_fn(20, 2, |i, _| y[(i, 0)]).as_ref(),
    )
    .unwrap();
    mm.append(x.subrows(20, 10), Mat::from_fn(10, 2, |i, _| y[(20 + i, 0)]).as_ref())
        .unwrap();
    assert_eq!(mm.len(), 30);
}

#[test]
fn two_threads_give_the_same_step_up_to_rounding() {
    let (x, y) = toy_data(600, 3, 11);
    let mut c = small_config();
    c.training.full_batch = true;
    c.training.epochs = 2;
    let mut a = DklGp::new(c.clone(), x.as_ref(), y.as_ref()).unwrap();
    c.training.two_threads = true;
    let mut b = DklGp::new(c, x.as_ref(), y.as_ref()).unwrap();
    let (ra, rb) = (a.fit().unwrap(), b.fit().unwrap());
    for (ea, eb) in ra.epochs.iter().zip(&rb.epochs) {
        assert!((ea.train_loss - eb.train_loss).abs() < 1e-10 * ea.train_loss.abs().max(1.0));
    }
    // Not bit for bit: Adam turns rounding into steps of size ~lr for
    // parameters whose gradient is zero up to rounding (the biases of the
    // linear layers before batch norm, which subtracts them again; the
    // output bias, which a stationary kernel ignores), and the running means
    // follow those biases. The losses agree to 1e-10, predictions closely.
    let (xt, _) = toy_data(20, 3, 12);
    let (pa, pb) = (
        a.predict(xt.as_ref(), VarianceKind::Noisy).unwrap(),
        b.predict(xt.as_ref(), VarianceKind::Noisy).unwrap(),
    );
    let dm = super::common::max_abs_diff(pa.mean.as_ref(), pb.mean.as_ref());
    let dv = super::common::max_abs_diff(pa.variance.as_ref(), pb.variance.as_ref());
    println!("two threads vs one: mean diff {dm:e}, variance diff {dv:e}");
    assert!(dm < 1e-4 && dv < 1e-4, "{dm:e} {dv:e}");
}
