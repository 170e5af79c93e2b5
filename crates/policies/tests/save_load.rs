//! Saving and loading: exact round trips, and errors that say why.

use policies::{AnyPolicy, FORMAT_VERSION, Policy, PolicyError};

use crate::common::{all_policies, policy, squash};

#[test]
fn json_round_trip_is_exact() {
    for p in all_policies(31, 3, 2) {
        let json = p.to_json().unwrap();
        let q = AnyPolicy::from_json(&json).unwrap();
        assert_eq!(p, q, "{}", p.kind());
        assert_eq!(p.params(), q.params());
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        let x = [0.3, -0.7, 1.1];
        p.act(&x, &mut a).unwrap();
        q.act(&x, &mut b).unwrap();
        assert_eq!(a, b);
        // Writing the loaded policy again gives the same text.
        assert_eq!(q.to_json().unwrap(), json);
    }
}

#[test]
fn file_round_trip() {
    let dir = std::env::temp_dir().join(format!("policies-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (k, p) in all_policies(7, 2, 1).into_iter().enumerate() {
        let path = dir.join(format!("policy{k}.json"));
        p.save(&path).unwrap();
        assert_eq!(AnyPolicy::load(&path).unwrap(), p);
    }
    let missing = AnyPolicy::load(dir.join("missing.json")).unwrap_err();
    assert!(matches!(missing, PolicyError::Io { .. }), "{missing}");
    assert!(missing.to_string().contains("missing.json"));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn rbf_json() -> String {
    policy(0, 3, 2, 1, squash(0)).to_json().unwrap()
}

#[test]
fn wrong_version_is_an_error_naming_both_versions() {
    let json = rbf_json().replace(&format!("\"version\": {FORMAT_VERSION}"), "\"version\": 99");
    let err = AnyPolicy::from_json(&json).unwrap_err();
    assert!(
        matches!(
            err,
            PolicyError::Version {
                found: 99,
                supported: FORMAT_VERSION
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("99"));
}

#[test]
fn wrong_format_tag_is_an_error() {
    let json = rbf_json().replace("dkl-pilco-policy", "something-else");
    let err = AnyPolicy::from_json(&json).unwrap_err();
    assert!(matches!(err, PolicyError::Format { .. }), "{err}");
    assert!(err.to_string().contains("something-else"));
}

#[test]
fn wrong_shape_is_an_error_naming_the_matrix() {
    // One control's targets for a policy with two action limits.
    let json = rbf_json().replace("\"action_max\": [", "\"action_max\": [1.5, ");
    let err = AnyPolicy::from_json(&json).unwrap_err();
    assert!(matches!(err, PolicyError::Shape { what: "targets", .. }), "{err}");
    assert!(err.to_string().contains("targets"), "{err}");
}

#[test]
fn corrupt_matrix_data_is_an_error() {
    let p = policy(2, 3, 2, 1, squash(0));
    let json = p.to_json().unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let mut v = v;
    v["policy"]["weight"]["rows"] = serde_json::json!(3);
    let err = AnyPolicy::from_json(&v.to_string()).unwrap_err();
    assert!(matches!(err, PolicyError::Ad(_)), "{err}");
    assert!(err.to_string().contains("matrix data"), "{err}");
}

#[test]
fn unknown_fields_and_bad_values_are_errors() {
    let json = rbf_json().replace("\"squash\"", "\"colour\": 1, \"squash\"");
    let err = AnyPolicy::from_json(&json).unwrap_err();
    assert!(matches!(err, PolicyError::Json(_)), "{err}");
    assert!(err.to_string().contains("colour"), "{err}");

    let mut v: serde_json::Value = serde_json::from_str(&rbf_json()).unwrap();
    v["policy"]["target_noise"] = serde_json::json!(-1.0);
    let err = AnyPolicy::from_json(&v.to_string()).unwrap_err();
    assert!(
        matches!(
            err,
            PolicyError::InvalidConfig {
                key: "rbf.target_noise",
                ..
            }
        ),
        "{err}"
    );

    let err = AnyPolicy::from_json("{\"format\": \"dkl-pilco-policy\"}").unwrap_err();
    assert!(err.to_string().contains("version"), "{err}");
}
