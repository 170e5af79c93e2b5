//! Prints the predicted trajectory of the learned policy beside the real
//! trial after each iteration (a debugging aid):
//! `cargo run --release -p pilco --example diagnose -- CONFIG`
use ad_core::optim::Control;
use pilco::{Learner, RunConfig};

fn main() -> Result<(), pilco::PilcoError> {
    let path = std::env::args().nth(1).expect("config path");
    let config = RunConfig::from_file(std::path::Path::new(&path))?;
    let mut learner = Learner::new(config, None)?;
    for _ in 0..3 {
        learner.iteration(&mut |_| Control::Continue)?;
        let Some(model) = learner.model().cloned() else {
            continue;
        };
        let pred = learner.predict(&model)?;
        let Some(trial) = learner.trials().last().cloned() else {
            continue;
        };
        println!("t  real_x  real_v | pred_x  pred_v  sd_x  sd_v  E[r]");
        for (t, m) in pred.means.iter().enumerate().step_by(4) {
            let o = trial.observations.get(t).cloned().unwrap_or_default();
            println!(
                "{t:2} {:7.3} {:7.4} | {:7.3} {:7.4} {:6.3} {:6.4} {:5.3}",
                o.first().copied().unwrap_or(f64::NAN),
                o.get(1).copied().unwrap_or(f64::NAN),
                m[0],
                m[1],
                pred.covs[t][(0, 0)].sqrt(),
                pred.covs[t][(1, 1)].sqrt(),
                pred.rewards[t]
            );
        }
    }
    Ok(())
}
