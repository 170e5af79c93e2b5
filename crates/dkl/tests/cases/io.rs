//! Saving and loading: bit-for-bit predictions, and errors that say why.

use dkl::{DklError, DklGp, FORMAT_VERSION, MultiDkl};
use faer::Mat;
use gp::{Predictive, VarianceKind};

use super::common::{small_config, toy_data, trained_small};

fn temp_path(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("dkl-test-{}-{name}.json", std::process::id()))
}

#[test]
fn single_output_round_trip_is_exact() {
    let m = trained_small(25, 3, 7);
    let path = temp_path("single");
    m.save(&path).unwrap();
    let back = DklGp::load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    let (xt, _) = toy_data(9, 3, 99);
    for kind in [VarianceKind::Latent, VarianceKind::Noisy] {
        let (a, b) = (
            m.predict(xt.as_ref(), kind).unwrap(),
            back.predict(xt.as_ref(), kind).unwrap(),
        );
        assert_eq!(a, b);
    }
    assert_eq!(m.network(), back.network());
    assert_eq!(m.hyperparameters(), back.hyperparameters());
    assert_eq!(m.config(), back.config());
    assert_eq!(
        m.log_marginal_likelihood().unwrap(),
        back.log_marginal_likelihood().unwrap()
    );
}

#[test]
fn multi_output_round_trips_both_layouts() {
    let (x, y1) = toy_data(24, 2, 8);
    let y = Mat::from_fn(24, 2, |i, a| if a == 0 { y1[(i, 0)] } else { 3.0 * x[(i, 1)] });
    let (xt, _) = toy_data(7, 2, 9);
    for (shared, skip) in [(false, false), (true, false), (false, true)] {
        let mut c = small_config();
        c.shared_network = shared;
        c.network.skip_input = skip;
        c.training.batch_size = 8;
        let mut m = MultiDkl::new(c, x.as_ref(), y.as_ref()).unwrap();
        m.fit().unwrap();
        let back = MultiDkl::from_json(&m.to_json().unwrap()).unwrap();
        assert_eq!(back.is_shared(), shared);
        assert!(back.networks().iter().all(|n| n.skip_input() == skip));
        assert_eq!(
            m.predict(xt.as_ref(), VarianceKind::Noisy).unwrap(),
            back.predict(xt.as_ref(), VarianceKind::Noisy).unwrap()
        );
        assert_eq!(m.hyperparameters(), back.hyperparameters());
    }
}

#[test]
fn bad_files_say_what_is_wrong() {
    let m = trained_small(12, 2, 3);
    let json = m.to_json().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&json).unwrap();

    let mut other = v.clone();
    other["version"] = serde_json::json!(FORMAT_VERSION + 1);
    let e = DklGp::from_json(&other.to_string()).unwrap_err();
    assert!(matches!(e, DklError::UnsupportedVersion { .. }), "{e}");
    assert!(e.to_string().contains("version"));

    let e = MultiDkl::from_json(&json).unwrap_err();
    assert!(e.to_string().contains("expected \"dkl.multi\""), "{e}");

    let mut corrupt = v.clone();
    corrupt["networks"][0]["output"]["weight"]["data"] = serde_json::json!([1.0, 2.0]);
    let e = DklGp::from_json(&corrupt.to_string()).unwrap_err();
    assert!(e.to_string().contains("output layer weight"), "{e}");

    let mut mismatch = v.clone();
    mismatch["outputs"][0]["hyperparameters"]["lengthscales"] = serde_json::json!([1.0]);
    let e = DklGp::from_json(&mismatch.to_string()).unwrap_err();
    assert!(e.to_string().contains("output 0"), "{e}");

    let mut bn = v.clone();
    bn["networks"][0]["hidden"][0]["batch_norm"]["running_var"][0] = serde_json::json!(-1.0);
    let e = DklGp::from_json(&bn.to_string()).unwrap_err();
    assert!(e.to_string().contains("batch norm"), "{e}");

    v["unexpected"] = serde_json::json!(1);
    let e = DklGp::from_json(&v.to_string()).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");

    assert!(matches!(DklGp::from_json("[1, 2]"), Err(DklError::InvalidFile { .. })));
    assert!(matches!(DklGp::from_json("{"), Err(DklError::Json(_))));
    let e = DklGp::load("/nonexistent/dir/model.json").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/dir/model.json"), "{e}");
}
