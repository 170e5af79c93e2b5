//! Expected rewards against GPflow PILCO (`mm_reward.json`, to 1e-8
//! relative) and against Monte Carlo.

use std::path::PathBuf;

use ad_core::testing::{random_matrix, rng};
use ad_core::{Mat, Tape};
use serde::Deserialize;
use ut::{Belief, ExponentialReward, LinearReward, Reward, RewardConfig};

use super::support::{mvn_samples, spd};

#[derive(Deserialize)]
struct File {
    cases: Vec<Case>,
}

#[derive(Deserialize)]
#[serde(rename_all = "PascalCase")]
struct Case {
    #[serde(rename = "D")]
    d: usize,
    w: Vec<Vec<f64>>,
    #[serde(rename = "t")]
    t: Vec<Vec<f64>>,
    #[serde(rename = "m")]
    m: Vec<Vec<f64>>,
    #[serde(rename = "s")]
    s: Vec<Vec<f64>>,
    #[serde(rename = "mean")]
    mean: f64,
    #[serde(rename = "variance")]
    variance: f64,
}

fn mat(rows: &[Vec<f64>]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn reference() -> File {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata/pilco_gpflow/mm_reward.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).expect("mm_reward.json parses")
}

#[test]
fn exponential_reward_matches_gpflow_pilco() {
    let file = reference();
    assert!(!file.cases.is_empty());
    let mut worst = (0.0f64, 0.0f64);
    for (k, c) in file.cases.iter().enumerate() {
        let r = ExponentialReward::new(&c.t[0], mat(&c.w).as_ref()).unwrap();
        assert_eq!(r.dim(), c.d);
        let mut tape = Tape::new();
        let b = Belief::constant(&mut tape, mat(&c.m).as_ref(), mat(&c.s).as_ref()).unwrap();
        let rm = r.moments(&mut tape, &b).unwrap();
        let mean = tape.scalar_value(rm.mean).unwrap();
        let var = tape.scalar_value(rm.variance).unwrap();
        let em = (mean - c.mean).abs() / c.mean.abs();
        let ev = (var - c.variance).abs() / c.variance.abs();
        assert!(em < 1e-8, "case {k}: mean {mean} vs {}", c.mean);
        assert!(ev < 1e-8, "case {k}: variance {var} vs {}", c.variance);
        worst = (worst.0.max(em), worst.1.max(ev));
    }
    println!(
        "mm_reward.json: {} cases, worst relative error mean {:.1e}, variance {:.1e}",
        file.cases.len(),
        worst.0,
        worst.1
    );
}

/// Mean and variance of a reward against `200,000` samples, within 4
/// standard errors (these moments are exact, so the only error is
/// sampling).
fn check_against_mc(reward: &Reward, m: &Mat<f64>, s: &Mat<f64>, seed: u64) {
    let n = 200_000;
    let mut r = rng(seed);
    let x = mvn_samples(&mut r, m.as_ref(), s.as_ref(), n);
    let mut row = vec![0.0; m.ncols()];
    let vals: Vec<f64> = (0..n)
        .map(|i| {
            for (j, v) in row.iter_mut().enumerate() {
                *v = x[(i, j)];
            }
            reward.value(&row)
        })
        .collect();
    let mc_mean = vals.iter().sum::<f64>() / n as f64;
    let dev: Vec<f64> = vals.iter().map(|v| v - mc_mean).collect();
    let mc_var = dev.iter().map(|d| d * d).sum::<f64>() / (n as f64 - 1.0);
    let m4 = dev.iter().map(|d| d.powi(4)).sum::<f64>() / n as f64;
    let se_mean = (mc_var / n as f64).sqrt();
    let se_var = ((m4 - mc_var * mc_var) / n as f64).sqrt();
    let mut tape = Tape::new();
    let b = Belief::constant(&mut tape, m.as_ref(), s.as_ref()).unwrap();
    let rm = reward.moments(&mut tape, &b).unwrap();
    let (mean, var) = (
        tape.scalar_value(rm.mean).unwrap(),
        tape.scalar_value(rm.variance).unwrap(),
    );
    assert!(
        (mean - mc_mean).abs() <= 4.0 * se_mean,
        "mean {mean} vs MC {mc_mean} +- {se_mean}"
    );
    assert!(
        (var - mc_var).abs() <= 4.0 * se_var,
        "variance {var} vs MC {mc_var} +- {se_var}"
    );
}

#[test]
fn reward_moments_match_monte_carlo() {
    for seed in 0..3u64 {
        let mut r = rng(seed);
        let d = 2 + seed as usize;
        let m = random_matrix(&mut r, 1, d);
        let s = spd(&mut r, d, 0.4);
        let target: Vec<f64> = (0..d).map(|i| 0.3 * i as f64).collect();
        let w = spd(&mut r, d, 1.0);
        let exp = Reward::Exponential(ExponentialReward::new(&target, w.as_ref()).unwrap());
        // The mountain-car reward of thesis (4-2): only the position counts.
        let mut w0 = Mat::<f64>::zeros(d, d);
        w0[(0, 0)] = 0.5;
        let car = Reward::Exponential(ExponentialReward::new(&target, w0.as_ref()).unwrap());
        let lin = Reward::Linear(LinearReward::new(&vec![0.5; d]).unwrap());
        let sum = Reward::Sum(vec![(1.0, exp.clone()), (-0.5, car.clone()), (0.3, lin.clone())]);
        for (k, reward) in [exp, car, lin, sum].iter().enumerate() {
            check_against_mc(reward, &m, &s, 100 * seed + k as u64);
        }
    }
}

#[test]
fn reward_config_round_trips_and_validates() {
    let text = r#"{"kind": "sum", "terms": [
        {"coefficient": 1.0, "reward": {"kind": "exponential", "target": [0.5, 0.0], "weight": [[0.5, 0.0], [0.0, 0.0]]}},
        {"coefficient": 0.1, "reward": {"kind": "linear", "weights": [1.0, 0.0]}}]}"#;
    let cfg: RewardConfig = serde_json::from_str(text).unwrap();
    let back: RewardConfig = serde_json::from_str(&serde_json::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(cfg, back);
    let reward = cfg.build().unwrap();
    assert!((reward.value(&[0.5, 0.3]) - (1.0 + 0.05)).abs() < 1e-15);
    let bad = r#"{"kind": "exponential", "target": [0.5], "weight": [[0.5, 1.0]]}"#;
    assert!(serde_json::from_str::<RewardConfig>(bad).unwrap().build().is_err());
    let asym = r#"{"kind": "exponential", "target": [0.0, 0.0], "weight": [[1.0, 0.5], [0.0, 1.0]]}"#;
    assert!(serde_json::from_str::<RewardConfig>(asym).unwrap().build().is_err());
    let unknown = r#"{"kind": "linear", "weights": [1.0], "extra": 1}"#;
    assert!(serde_json::from_str::<RewardConfig>(unknown).is_err());
}
