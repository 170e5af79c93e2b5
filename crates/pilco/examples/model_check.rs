//! One-step accuracy of dynamics-model configs on the data of a saved run:
//! each config's model is trained on the first `k` trials and tested on the
//! transitions of trial `k + 1` (the trial the learning loop would run
//! next), per output: the standardised mean squared error (MSE over the
//! test targets' variance) and the negative log predictive density per
//! point under the latent variance (large values: confidently wrong). For
//! deep kernels with `skip_input` it also prints how much of the kernel's
//! squared distance the learned features and the appended inputs carry
//! (`sum_k var(phi_k) / l_k^2` over each part, on the training inputs).
//!
//! `cargo run --release -p pilco --example model_check -- RUN_DIR K1,K2,... CONFIG...`
//!
//! Only the `[model]` table of each config is used (with the run's
//! features: the run directory's inputs are already in model features).

use std::error::Error;
use std::path::Path;

use pilco::{DynamicsModel, Learner, RunConfig, RunDir};

const USAGE: &str = "usage: model_check RUN_DIR K1,K2,... CONFIG [CONFIG...]";

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [run, ks, configs @ ..] = args.as_slice() else {
        return Err(USAGE.into());
    };
    if configs.is_empty() {
        return Err(USAGE.into());
    }
    let ks: Vec<usize> = ks
        .split(',')
        .map(|k| k.parse().map_err(|e| format!("trial count {k:?}: {e} ({USAGE})")))
        .collect::<Result<_, _>>()?;
    let learner = Learner::resume(RunDir::open(Path::new(run))?)?;
    let lengths: Vec<usize> = learner.trials().iter().map(|t| t.len()).collect();
    let (x, y) = learner.training_data()?;
    for cfg in configs {
        let config = RunConfig::from_file(Path::new(cfg))?;
        for &k in &ks {
            if k == 0 || k >= lengths.len() {
                return Err(format!(
                    "k = {k}: the run has {} trials; k must be in 1..{}",
                    lengths.len(),
                    lengths.len()
                )
                .into());
            }
            let ntr: usize = lengths[..k].iter().sum();
            let nte = lengths[k];
            let xtr = x.subrows(0, ntr).to_owned();
            let ytr = y.subrows(0, ntr).to_owned();
            let xte = x.subrows(ntr, nte).to_owned();
            let t0 = std::time::Instant::now();
            let (model, _) = DynamicsModel::train(&config.model, &xtr, &ytr, 0)?;
            let seconds = t0.elapsed().as_secs_f64();
            let (mu, var) = model.predict(&xte)?;
            let mut line = format!("{cfg} k={k} n={ntr} ({seconds:.1} s):");
            let mut total = 0.0;
            for j in 0..y.ncols() {
                let target = |i: usize| y[(ntr + i, j)];
                let mean = (0..nte).map(target).sum::<f64>() / nte as f64;
                let spread = (0..nte).map(|i| (target(i) - mean).powi(2)).sum::<f64>() / nte as f64;
                let mse = (0..nte).map(|i| (mu[(i, j)] - target(i)).powi(2)).sum::<f64>() / nte as f64;
                let nlpd = (0..nte)
                    .map(|i| {
                        let s = var[(i, j)].max(1e-300);
                        0.5 * ((std::f64::consts::TAU * s).ln() + (mu[(i, j)] - target(i)).powi(2) / s)
                    })
                    .sum::<f64>()
                    / nte as f64;
                total += mse / spread;
                line += &format!(" [{j}] smse {:.2e} nlpd {nlpd:.2}", mse / spread);
            }
            println!("{line} | mean smse {:.2e}", total / y.ncols() as f64);
            if let DynamicsModel::Dkl(m) = &model
                && let Some(outputs) = m.outputs()
            {
                let mut shares = String::new();
                for (a, o) in outputs.iter().enumerate() {
                    let phi = o.features(xtr.as_ref())?;
                    let h = o.hyperparameters();
                    let learned = phi.ncols() - if o.network().skip_input() { o.input_dim() } else { 0 };
                    let (mut on_features, mut on_inputs) = (0.0, 0.0);
                    for c in 0..phi.ncols() {
                        let col = phi.col_as_slice(c);
                        let mean = col.iter().sum::<f64>() / col.len() as f64;
                        let v = col.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / col.len() as f64;
                        let r = v / h.lengthscales[c].powi(2);
                        if c < learned {
                            on_features += r;
                        } else {
                            on_inputs += r;
                        }
                    }
                    shares += &format!(" [{a}] features {on_features:.1e} inputs {on_inputs:.1e}");
                }
                println!("    squared-distance share:{shares}");
            }
        }
    }
    Ok(())
}
