//! Fits the hyperparameters of a squared-exponential GP to noisy samples of
//! `sin(3x)` by L-BFGS on the negative log marginal likelihood, with the
//! gradient from one reverse sweep through the Cholesky factor.
//!
//! Run with `cargo run --release -p ad-core --example fit_gp`.

use ad_core::optim::{Lbfgs, LbfgsConfig};
use ad_core::{AdError, Mat, Tape};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Negative log marginal likelihood of an SE kernel with log-parameters
/// `theta = [log l, log sf2, log sn2]`, and its gradient.
fn objective(tape: &mut Tape, x: &Mat<f64>, y: &Mat<f64>, theta: &[f64], grad: &mut [f64]) -> Result<f64, AdError> {
    tape.clear();
    let n = x.nrows();
    let xv = tape.constant_ref(x.as_ref());
    let yv = tape.constant_ref(y.as_ref());
    let log_l = tape.param_scalar(theta[0]);
    let log_sf2 = tape.param_scalar(theta[1]);
    let log_sn2 = tape.param_scalar(theta[2]);
    // 1 / l^2 = exp(-2 log l)
    let inv_l2 = tape.scale(log_l, -2.0)?;
    let inv_l2 = tape.exp(inv_l2)?;
    let d2 = tape.sqdist(xv, xv, Some(inv_l2))?;
    let e = tape.scale(d2, -0.5)?;
    let k = tape.exp(e)?;
    let sf2 = tape.exp(log_sf2)?;
    let k = tape.mul(k, sf2)?;
    let sn2 = tape.exp(log_sn2)?;
    let eye = tape.constant(Mat::identity(n, n));
    let noise = tape.mul(eye, sn2)?;
    let ky = tape.add(k, noise)?;
    let nlml = ad_core::testing::composed_nlml(tape, ky, yv)?;
    tape.backward(nlml)?;
    for (g, v) in grad.iter_mut().zip([log_l, log_sf2, log_sn2]) {
        *g = tape.grad(v).map_or(0.0, |m| m[(0, 0)]);
    }
    tape.scalar_value(nlml)
}

fn main() -> Result<(), AdError> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(42);
    let n = 200;
    let x: Mat<f64> = Mat::from_fn(n, 1, |_, _| rng.random_range(-2.0..2.0));
    let noise_sd = 0.1;
    // Uniform noise with the right variance keeps the example dependency-free.
    let y = Mat::from_fn(n, 1, |i, _| {
        (3.0 * x[(i, 0)]).sin() + noise_sd * 3f64.sqrt() * rng.random_range(-1.0f64..1.0)
    });
    let mut tape = Tape::new();
    let theta0 = [0.0, 0.0, -1.0];
    let start = std::time::Instant::now();
    let report = Lbfgs::new(LbfgsConfig::default()).minimize(|t, g| objective(&mut tape, &x, &y, t, g), &theta0)?;
    let secs = start.elapsed().as_secs_f64();
    println!("SE-GP on {n} noisy samples of sin(3x), noise sd {noise_sd}");
    println!(
        "L-BFGS: {} iterations, {} evaluations, stopped because: {}",
        report.iterations, report.evaluations, report.stop
    );
    println!("negative log marginal likelihood: {:.6}", report.value);
    println!("lengthscale      {:.4}", report.x[0].exp());
    println!("signal variance  {:.4}", report.x[1].exp());
    println!(
        "noise variance   {:.5}  (true {:.5})",
        report.x[2].exp(),
        noise_sd * noise_sd
    );
    println!("wall time        {:.3} s", secs);
    Ok(())
}
