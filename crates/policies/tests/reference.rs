//! The RBF conventions against the GPflow implementation of PILCO
//! (`testdata/pilco_gpflow/mm_controller.json`): built from the
//! recorded centres, pseudo-targets ("weights"), lengthscales and likelihood
//! noise, our `beta` and lengthscales reproduce the recorded unsquashed
//! moment-matched mean `M = sum_i beta_i q_i` at `x ~ N(m, s)`, with
//! `q_i = |s Lambda^-1 + I|^-1/2 exp(-1/2 nu_i^T (s + Lambda)^-1 nu_i)`
//! (maths.md 6). This pins down the meaning of every stored number.

use std::path::PathBuf;

use faer::Mat;
use policies::{Policy, RbfOptions, RbfPolicy, RbfWeights, Squash};
use serde_json::Value;

fn matrix(v: &Value) -> Mat<f64> {
    let rows = v.as_array().expect("rows");
    let cols = rows[0].as_array().expect("a row").len();
    Mat::from_fn(rows.len(), cols, |i, j| rows[i][j].as_f64().expect("a number"))
}

/// Lower Cholesky factor of a small SPD matrix.
fn cholesky(a: &Mat<f64>) -> Mat<f64> {
    let n = a.nrows();
    let mut l = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        let ljj = d.sqrt();
        l[(j, j)] = ljj;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / ljj;
        }
    }
    l
}

/// `v^T (L L^T)^-1 v` by a forward substitution.
fn quad(l: &Mat<f64>, v: &[f64]) -> f64 {
    let n = v.len();
    let mut z = vec![0.0; n];
    for i in 0..n {
        let mut s = v[i];
        for k in 0..i {
            s -= l[(i, k)] * z[k];
        }
        z[i] = s / l[(i, i)];
    }
    z.iter().map(|x| x * x).sum()
}

#[test]
fn rbf_matches_gpflow_moment_matched_mean() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../testdata/pilco_gpflow/mm_controller.json");
    let text = std::fs::read_to_string(&path).expect("the reference file");
    let file: Value = serde_json::from_str(&text).unwrap();
    let cases = file["cases"].as_array().unwrap();
    assert!(!cases.is_empty());
    for case in cases {
        let (d, f) = (
            case["D"].as_u64().unwrap() as usize,
            case["F"].as_u64().unwrap() as usize,
        );
        let a_max = case["max_action"].as_f64().unwrap();
        let policy = RbfPolicy::new(
            matrix(&case["centers"]),
            matrix(&case["weights"]),
            matrix(&case["lengthscales"]).as_ref(),
            vec![a_max; f],
            RbfOptions {
                squash: Squash::Sin,
                weights: RbfWeights::PseudoTargets,
                target_noise: case["likelihood_noise"].as_f64().unwrap(),
            },
        )
        .unwrap();
        assert_eq!(
            case["likelihood_noise"].as_f64().unwrap(),
            policies::GPFLOW_TARGET_NOISE
        );
        assert_eq!(policy.state_dim(), d);
        let m = matrix(&case["m"]);
        let s = matrix(&case["s"]);
        let expected = matrix(&case["M_unsquashed"]);
        let (c, l, beta) = (policy.centres(), policy.lengthscales(), policy.beta());
        for a in 0..f {
            let mut sl = s.clone();
            for k in 0..d {
                sl[(k, k)] += l[(a, k)] * l[(a, k)];
            }
            let chol = cholesky(&sl);
            // |s Lambda^-1 + I| = |s + Lambda| / |Lambda|.
            let mut det = 1.0;
            for k in 0..d {
                det *= (chol[(k, k)] / l[(a, k)]).powi(2);
            }
            let mut mean = 0.0;
            for i in 0..policy.num_basis() {
                let nu: Vec<f64> = (0..d).map(|k| c[(i, k)] - m[(0, k)]).collect();
                mean += beta[(i, a)] * (-0.5 * quad(&chol, &nu)).exp() / det.sqrt();
            }
            let want = expected[(0, a)];
            let rel = (mean - want).abs() / want.abs().max(1e-12);
            assert!(
                rel < 1e-9,
                "case {}: control {a}: {mean} vs GPflow {want} (rel {rel:e})",
                case["case"]
            );
        }
    }
}
