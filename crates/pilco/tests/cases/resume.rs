//! An interrupted run, resumed, ends with the same metrics as an
//! uninterrupted run with the same seed.

use ad_core::optim::Control;
use pilco::{IterationMetrics, Learner, RunDir};

/// Everything but the wall-clock fields.
fn outcome(m: &[IterationMetrics]) -> Vec<(usize, usize, f64, Option<f64>, bool)> {
    m.iter()
        .map(|m| (m.iteration, m.data_size, m.real_return, m.predicted_return, m.success))
        .collect()
}

#[test]
fn interrupted_and_resumed_equals_uninterrupted() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let whole_dir = RunDir::create(&tmp.path().join("whole")).expect("run dir");
    let mut whole = Learner::new(super::small_mountain_car(), Some(whole_dir)).expect("learner");
    whole.run(None, &mut |_| Control::Continue).expect("run");
    assert_eq!(whole.metrics().len(), 4);

    let path = tmp.path().join("split");
    let mut first = Learner::new(
        super::small_mountain_car(),
        Some(RunDir::create(&path).expect("run dir")),
    )
    .expect("learner");
    // Random trials and the first learned iteration, then "interrupt".
    first.run(Some(2), &mut |_| Control::Continue).expect("first half");
    assert_eq!(first.metrics().len(), 2);
    drop(first);
    let mut resumed = Learner::resume(RunDir::open(&path).expect("open")).expect("resume");
    assert_eq!(resumed.metrics().len(), 2);
    resumed.run(None, &mut |_| Control::Continue).expect("second half");

    let a = outcome(whole.metrics());
    let b = outcome(resumed.metrics());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.0, y.0);
        assert_eq!(x.1, y.1);
        assert_eq!(x.2.to_bits(), y.2.to_bits(), "real return differs at iteration {}", x.0);
        assert_eq!(
            x.3.map(f64::to_bits),
            y.3.map(f64::to_bits),
            "predicted return differs at iteration {}",
            x.0
        );
        assert_eq!(x.4, y.4);
    }
    // Every file of the finished run is there.
    for f in [
        "run.json",
        "config.toml",
        "state.json",
        "data.json",
        "policy.json",
        "metrics.csv",
        "metrics.json",
    ] {
        assert!(path.join(f).exists(), "{f} missing");
    }
}
