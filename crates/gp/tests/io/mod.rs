//! Saving and loading models: exact round trips, and files that are wrong in
//! a way the error explains.

use faer::Mat;
use gp::{ExactGp, FORMAT_VERSION, GpConfig, GpError, MultiOutputGp, Predictive, StandardizeConfig, VarianceKind};

use crate::common::uniform;

fn trained() -> ExactGp {
    let x = uniform(15, 2, -1.0, 3.0, 1);
    let y = Mat::from_fn(15, 1, |i, _| 4.0 + x[(i, 0)].sin() * x[(i, 1)]);
    let config = GpConfig {
        standardize: StandardizeConfig {
            inputs: true,
            targets: true,
        },
        ..GpConfig::default()
    };
    let mut gp = ExactGp::new(config, x.as_ref(), y.as_ref()).unwrap();
    gp.fit().unwrap();
    gp
}

#[test]
fn exact_model_round_trips_bit_for_bit() {
    let gp = trained();
    let json = gp.to_json().unwrap();
    let back = ExactGp::from_json(&json).unwrap();
    assert_eq!(back.hyperparameters(), gp.hyperparameters());
    assert_eq!(back.standardization(), gp.standardization());
    assert_eq!(back.config(), gp.config());
    let t = uniform(5, 2, -1.0, 3.0, 2);
    let (a, b) = (
        gp.predict(t.as_ref(), VarianceKind::Noisy).unwrap(),
        back.predict(t.as_ref(), VarianceKind::Noisy).unwrap(),
    );
    assert_eq!(a, b);
    let dir = std::env::temp_dir().join(format!("gp-io-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("model.json");
    gp.save(&path).unwrap();
    let loaded = ExactGp::load(&path).unwrap();
    assert_eq!(loaded.predict(t.as_ref(), VarianceKind::Noisy).unwrap(), a);
    std::fs::remove_dir_all(&dir).unwrap();
    let e = ExactGp::load(dir.join("missing.json")).unwrap_err();
    assert!(matches!(e, GpError::Io { .. }), "{e}");
}

#[test]
fn multi_output_model_round_trips() {
    let x = uniform(12, 3, -1.0, 1.0, 3);
    let y = Mat::from_fn(12, 2, |i, a| x[(i, a)] * 2.0 + x[(i, 2)]);
    let mut m = MultiOutputGp::new(GpConfig::default(), x.as_ref(), y.as_ref()).unwrap();
    m.fit().unwrap();
    let back = MultiOutputGp::from_json(&m.to_json().unwrap()).unwrap();
    assert_eq!(back.num_outputs(), 2);
    assert_eq!(back.output(1).output_index(), 1);
    assert_eq!(
        back.predict(x.as_ref(), VarianceKind::Latent).unwrap(),
        m.predict(x.as_ref(), VarianceKind::Latent).unwrap()
    );
    // A multi-output file is not a single-output model.
    let e = ExactGp::from_json(&m.to_json().unwrap()).unwrap_err();
    assert!(e.to_string().contains("format"), "{e}");
}

/// Edits the JSON of a trained model.
fn edited(f: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut v: serde_json::Value = serde_json::from_str(&trained().to_json().unwrap()).unwrap();
    f(&mut v);
    v.to_string()
}

#[test]
fn bad_files_say_why() {
    let e = ExactGp::from_json(&edited(|v| v["version"] = 99.into())).unwrap_err();
    assert!(
        matches!(e, GpError::UnsupportedVersion { found: 99, supported } if supported == FORMAT_VERSION),
        "{e}"
    );
    let e = ExactGp::from_json(&edited(|v| {
        v["outputs"][0]["hyperparameters"]["noise_variance"] = (-0.5).into();
    }))
    .unwrap_err();
    assert!(e.to_string().contains("noise_variance"), "{e}");
    let e = ExactGp::from_json(&edited(|v| {
        v["outputs"][0]["hyperparameters"]["lengthscales"] = serde_json::json!([1.0]);
    }))
    .unwrap_err();
    assert!(e.to_string().contains("lengthscales"), "{e}");
    let e = ExactGp::from_json(&edited(|v| {
        v["inputs"]["rows"] = 14.into();
    }))
    .unwrap_err();
    assert!(e.to_string().contains("inputs"), "{e}");
    let e = ExactGp::from_json(&edited(|v| {
        v["targets"]["data"][3] = serde_json::Value::Null;
    }))
    .unwrap_err();
    assert!(matches!(e, GpError::Json(_)), "{e}");
    let e = ExactGp::from_json(&edited(|v| {
        v["outputs"][0]["standardization"]["input_scale"][1] = 0.0.into();
    }))
    .unwrap_err();
    assert!(e.to_string().contains("scale"), "{e}");
    let e = ExactGp::from_json(&edited(|v| {
        v["surprise"] = 1.into();
    }))
    .unwrap_err();
    assert!(e.to_string().contains("surprise"), "{e}");
    let e = ExactGp::from_json("[1, 2]").unwrap_err();
    assert!(matches!(e, GpError::InvalidFile { .. }), "{e}");
    let e = ExactGp::from_json(&edited(|v| {
        v.as_object_mut().unwrap().remove("version");
    }))
    .unwrap_err();
    assert!(e.to_string().contains("version"), "{e}");
}
