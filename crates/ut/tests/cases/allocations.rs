//! One UT propagation step on a warm tape, counted by the
//! `allocation-counter` crate's global allocator (per thread): the default
//! two-stage corrected step of a linear-tanh policy through a closure model
//! (`Delta = [x, u] B`, constant variance), forward and backward, as a
//! policy optimiser repeats it after clearing its tape.

use ad_core::{Mat, Tape, Var};
use ut::{Belief, Prediction, StepConfig, ut_step};

/// Everything on the tape comes from its pool; what remains are the
/// sigma-point weights, which the step builds afresh from the parameters
/// ([`ut::UtParams::weights`], public values shared by the points and their
/// moments): one slice of mean and one of covariance weights per stage, and
/// the default step has two stages.
const WEIGHT_ALLOCATIONS_PER_STEP: u64 = 4;

struct Fixed {
    m0: Mat<f64>,
    s0: Mat<f64>,
    gain: Mat<f64>,
    b: Mat<f64>,
}

/// One step and the gradient of `sum(m') + sum(S')` with respect to the
/// gain and the initial belief, into `grad`.
fn pass(tape: &mut Tape, config: &StepConfig, f: &Fixed, grad: &mut [f64]) -> f64 {
    tape.clear();
    let gain = tape.param_ref(f.gain.as_ref());
    let a_max = tape.constant_slice(1, 1, &[1.5]).unwrap();
    let b = tape.constant_ref(f.b.as_ref());
    let policy = |t: &mut Tape, x: Var| -> ut::Result<Var> {
        let raw = t.matmul(x, gain)?;
        ut::tanh_squash(t, raw, a_max)
    };
    let model = |t: &mut Tape, xu: Var, _want_variance: bool| -> ut::Result<Prediction> {
        let mean = t.matmul(xu, b)?;
        let zero = t.scale(mean, 0.0)?;
        let variance = Some(t.shift(zero, 1e-3)?);
        Ok(Prediction { mean, variance })
    };
    let belief = Belief::param(tape, f.m0.as_ref(), f.s0.as_ref()).unwrap();
    let step = ut_step(tape, &belief, config, &policy, &model).unwrap();
    let sm = tape.sum(step.next.mean).unwrap();
    let sc = tape.sum(step.next.cov).unwrap();
    let j = tape.add(sm, sc).unwrap();
    tape.backward(j).unwrap();
    let (ng, nm) = (f.gain.nrows() * f.gain.ncols(), f.m0.ncols());
    tape.grad_into(gain, &mut grad[..ng]).unwrap();
    tape.grad_into(belief.mean, &mut grad[ng..ng + nm]).unwrap();
    tape.grad_into(belief.cov, &mut grad[ng + nm..]).unwrap();
    tape.scalar_value(j).unwrap()
}

#[test]
fn a_warm_step_allocates_only_its_sigma_weights() {
    let f = Fixed {
        m0: faer::mat![[0.3, -0.2, 0.1]],
        s0: faer::mat![[0.05, 0.01, 0.0], [0.01, 0.04, 0.005], [0.0, 0.005, 0.03]],
        gain: faer::mat![[-0.8], [-0.4], [0.2]],
        b: faer::mat![
            [0.0, -0.05, 0.02],
            [0.1, 0.0, 0.0],
            [0.0, 0.03, 0.1],
            [0.05, 0.1, -0.02]
        ],
    };
    let config = StepConfig::default();
    let mut grad = vec![0.0; 3 + 3 + 9];
    let mut tape = Tape::new();
    let first = pass(&mut tape, &config, &f, &mut grad);
    let first_grad = grad.clone();
    pass(&mut tape, &config, &f, &mut grad);
    let mut value = 0.0;
    let info = allocation_counter::measure(|| {
        value = pass(&mut tape, &config, &f, &mut grad);
    });
    assert_eq!(value, first);
    assert_eq!(grad, first_grad);
    assert_eq!(
        info.count_total, WEIGHT_ALLOCATIONS_PER_STEP,
        "the warm step allocated {} times",
        info.count_total
    );
}
