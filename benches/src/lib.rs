//! The workspace's cross-crate benchmarks and their one set-up.
//!
//! Each crate benchmarks its own kernels (`crates/*/benches`); what needs
//! several crates at once is here, built from the crates' public APIs:
//!
//! - `rollout`: the unscented transform (`ut`) against moment matching
//!   (`mm`) on the same SE-GP model (`gp`) and RBF policy (`policies`):
//!   rollouts forward and with the gradient, a horizon sweep with the
//!   tape's size bounded, a state-dimension sweep, and moment matching's
//!   kernels on that model ([`rollout`]).
//! - `models`: the GP models against the data size on one data set
//!   ([`models`]): the SE-GP training objective and its gradient (with a
//!   plain faer Cholesky of the same matrix as the yardstick), the
//!   deep-kernel training step and epoch (`dkl`), and predictions.
//! - `planner`: the planner's objective and gradient as the learner
//!   evaluates them, for shipped configs ([`planner`]).
//!
//! ```text
//! cargo bench -p benches                                  # everything
//! cargo bench -p benches --bench rollout -- 'rollout/mm'  # one group's ids
//! BENCH_CLOCK=cpu cargo bench -p benches --bench models   # thread CPU time
//! cargo bench -p benches -- --quick                       # a quick look
//! ```
//!
//! Every benchmark binary's `main` is [`clock::main`]: criterion's wall
//! clock, or with `BENCH_CLOCK=cpu` the benchmark thread's CPU time
//! ([`clock::ThreadCpu`]), which on a shared machine is closer to the time
//! the work itself needs. Work too long to sample is timed once and
//! printed, when the command line's filters ask for it ([`report`]).
//!
//! ```
//! use benches::rollout::{Propagation, RolloutCase};
//!
//! let case = RolloutCase::new(2, 50);
//! let mut tape = ad_core::Tape::new();
//! let mut grad = vec![0.0; case.num_params()];
//! for p in Propagation::ALL {
//!     let j = case.pass(&mut tape, p, 3, Some(&mut grad)).unwrap();
//!     assert!(j.is_finite() && grad.iter().all(|g| g.is_finite()));
//! }
//! ```
//!
//! Dependencies:
//! - `ad-core`: the tape the timed work records on, and the optimiser's
//!   `Control` the learner's observer returns.
//! - `gp`, `dkl`: the models (`models`, and the SE-GP that both
//!   propagators of `rollout` use).
//! - `ut`, `mm`: the two propagators, `ut`'s rollout and rewards.
//! - `policies`: the RBF policy of the rollouts.
//! - `pilco`: the learner and planner of `planner`, from a `RunConfig`.
//! - `faer`: the matrices of the set-up and the Cholesky yardstick.
//! - `rand`, `rand_xoshiro`: the seeded draws of the data and models.
//! - `criterion`: the harness, and the thread-CPU measurement.

pub mod clock;
pub mod models;
pub mod planner;
pub mod report;
pub mod rollout;
