//! The one-step accuracy of a run's models on the trials after them
//! (`pilco::summary::one_step_accuracy`), recomputed from the run directory.

/// `summary::one_step_accuracy` scores model `k` (trained before trial `k`)
/// on trial `k`'s transitions: recomputed here from the run's own data and
/// model files.
#[test]
fn one_step_accuracy_scores_each_model_on_the_trial_after_it() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let path = tmp.path().join("run");
    let learner = super::small_run_in(&path, 2);
    let acc = pilco::summary::one_step_accuracy(&path).expect("accuracy");
    assert_eq!(acc.iter().map(|a| a.iteration).collect::<Vec<_>>(), [1, 2]);
    let (x, y) = learner.training_data().expect("data");
    let lengths: Vec<usize> = learner.trials().iter().map(|t| t.len()).collect();
    for a in &acc {
        let k = a.iteration;
        let ntr: usize = lengths[..k].iter().sum();
        assert_eq!((a.train_points, a.test_points), (ntr, lengths[k]));
        let text = std::fs::read_to_string(path.join(format!("model_{k:03}.json"))).expect("model file");
        let model = pilco::DynamicsModel::from_json(&learner.config().model, &text).expect("model");
        let xte = x.subrows(ntr, lengths[k]).to_owned();
        let (mu, var) = model.predict_with(&xte, gp::VarianceKind::Noisy).expect("prediction");
        let (mut nlpd, mut smse) = (0.0, 0.0);
        for j in 0..y.ncols() {
            let t: Vec<f64> = (0..lengths[k]).map(|i| y[(ntr + i, j)]).collect();
            let mean = t.iter().sum::<f64>() / t.len() as f64;
            let spread = t.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (t.len() - 1) as f64;
            let mut se = 0.0;
            for (i, ti) in t.iter().enumerate() {
                let e = ti - mu[(i, j)];
                se += e * e;
                nlpd += 0.5 * (2.0 * std::f64::consts::PI * var[(i, j)]).ln() + e * e / (2.0 * var[(i, j)]);
            }
            smse += se / t.len() as f64 / spread;
        }
        let n = (lengths[k] * y.ncols()) as f64;
        assert!((a.nlpd - nlpd / n).abs() <= 1e-12 * (1.0 + nlpd.abs() / n), "{a:?}");
        assert!(
            (a.smse - smse / y.ncols() as f64).abs() <= 1e-12 * (1.0 + smse),
            "{a:?}"
        );
    }
}
