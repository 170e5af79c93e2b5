//! Reading the reference trajectories of `testdata/gymnasium/`.

use std::path::PathBuf;

use serde_json::Value;

/// A Gymnasium trajectory file.
pub struct Recorded {
    pub name: String,
    pub actions: Vec<Vec<f64>>,
    pub observations: Vec<Vec<f64>>,
    pub states: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
}

fn reference_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata/gymnasium")
}

/// `v[key]` as a list of rows of numbers.
pub fn matrix(v: &Value, key: &str) -> Vec<Vec<f64>> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} missing"))
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap_or_else(|| panic!("{key} row not a list"))
                .iter()
                .map(|x| x.as_f64().unwrap_or_else(|| panic!("{key}: not a number")))
                .collect()
        })
        .collect()
}

/// `v[key]` as a list of booleans.
pub fn flags(v: &Value, key: &str) -> Vec<bool> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} missing"))
        .iter()
        .map(|x| x.as_bool().unwrap_or_else(|| panic!("{key}: not a bool")))
        .collect()
}

/// Every file `prefix*.json`, sorted by name (at least one), parsed.
pub fn files(prefix: &str) -> Vec<(String, Value)> {
    let dir = reference_dir();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(".json"))
        })
        .collect();
    paths.sort();
    assert!(!paths.is_empty(), "no {prefix}*.json in {}", dir.display());
    paths
        .iter()
        .map(|p| {
            let text = std::fs::read_to_string(p).expect("readable reference file");
            let v: Value = serde_json::from_str(&text).expect("valid JSON");
            (p.file_name().unwrap().to_string_lossy().into_owned(), v)
        })
        .collect()
}

/// `v[key]` as a list of numbers.
pub fn numbers(v: &Value, key: &str) -> Vec<f64> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} missing"))
        .iter()
        .map(|x| x.as_f64().unwrap_or_else(|| panic!("{key}: not a number")))
        .collect()
}

/// Every file `prefix*.json` with `states`, sorted by name (at least one).
pub fn load(prefix: &str) -> Vec<Recorded> {
    files(prefix)
        .into_iter()
        .map(|(name, v)| Recorded {
            name,
            actions: matrix(&v, "actions"),
            observations: matrix(&v, "observations"),
            states: matrix(&v, "states"),
            rewards: numbers(&v, "rewards"),
            terminated: flags(&v, "terminated"),
            truncated: flags(&v, "truncated"),
        })
        .collect()
}
