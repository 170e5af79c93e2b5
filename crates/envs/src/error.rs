//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong when building, resetting or stepping an
/// environment. Each message names the offending input and value.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum EnvError {
    /// The action slice has the wrong number of components.
    #[error("action has {found} components, the environment expects {expected}")]
    ActionLength {
        /// `Env::action_dim`.
        expected: usize,
        /// Length of the slice passed in.
        found: usize,
    },
    /// An action component is NaN or infinite.
    #[error("action[{index}] is {value}, not a finite number")]
    NonFiniteAction {
        /// Position of the first bad component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The state given to `reset_to` has the wrong number of components.
    #[error("state has {found} components, the environment expects {expected}")]
    StateLength {
        /// `Env::state_dim`.
        expected: usize,
        /// Length of the slice passed in.
        found: usize,
    },
    /// A component of the state given to `reset_to` is NaN or infinite.
    #[error("state[{index}] is {value}, not a finite number")]
    NonFiniteState {
        /// Position of the first bad component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The observation buffer passed to `step_into` has the wrong length.
    #[error("observation buffer has {found} components, the environment observes {expected}")]
    ObservationLength {
        /// `Env::obs_dim`.
        expected: usize,
        /// Length of the buffer passed in.
        found: usize,
    },
    /// `step` was called before the first `reset`.
    #[error("step called before reset: call reset or reset_to first")]
    NotReset,
    /// `step` was called after the episode ended; call `reset` to start a new one.
    #[error(
        "step called after the episode ended ({}): call reset or reset_to first",
        if *.terminated { "terminated" } else { "truncated" }
    )]
    EpisodeEnded {
        /// `true` if the episode ended by termination, `false` if by truncation.
        terminated: bool,
    },
    /// A noise level is negative, NaN or infinite.
    #[error("noise level sigma = {value} must be finite and non-negative")]
    InvalidSigma {
        /// The value given.
        value: f64,
    },
    /// An action-repeat count or episode length of zero.
    #[error("{what} must be at least 1, got {value}")]
    ZeroCount {
        /// Which setting (`"action repeat"`, `"episode length"`, ...).
        what: &'static str,
        /// The value given.
        value: usize,
    },
    /// A range with `low > high` or a non-finite end.
    #[error("{what}[{index}] = [{low}, {high}] is not a finite range with low <= high")]
    InvalidRange {
        /// Which range (`"initial state"`, `"action bounds"`, ...).
        what: &'static str,
        /// Component index.
        index: usize,
        /// Lower end.
        low: f64,
        /// Upper end.
        high: f64,
    },
    /// A range's dimension does not match the environment's.
    #[error("{what} has {found} components, the environment expects {expected}")]
    RangeLength {
        /// Which range.
        what: &'static str,
        /// The environment's dimension.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A physical or numerical parameter of an environment's configuration
    /// is out of its domain.
    #[error("parameter {name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// The parameter's name as in its config struct.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// Trajectories with different observation or action dimensions were
    /// combined into one training set.
    #[error("trajectory {index} has observation/action dimensions {found:?}, the first has {expected:?}")]
    TrajectoryShape {
        /// Index of the first mismatching trajectory.
        index: usize,
        /// `(obs_dim, action_dim)` of the first trajectory.
        expected: (usize, usize),
        /// `(obs_dim, action_dim)` of the mismatching one.
        found: (usize, usize),
    },
    /// A simulation left the finite numbers (e.g. from an absurd
    /// `reset_to` state); the environment is left at the state before the
    /// step.
    #[error("the simulation diverged in step {step} of the episode: state[{index}] is not finite")]
    SimulationDiverged {
        /// The step (1-based, within the episode) that diverged.
        step: usize,
        /// The first non-finite state component.
        index: usize,
    },
    /// A matrix the simulation factorises (the swimmer's mass matrix) has
    /// no Cholesky factor, which happens only once the state has left the
    /// finite numbers; the environment is left at the state before the step.
    #[error("the simulation diverged in step {step} of the episode: the {what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix (`"mass matrix"`, `"constrained mass matrix"`, ...).
        what: &'static str,
        /// The step (1-based, within the episode) that diverged.
        step: usize,
    },
    /// The Python interpreter of the Gymnasium bridge could not be started.
    #[error(
        "could not start the Python interpreter `{interpreter}`: {reason}; install Python 3 \
         (with `pip install gymnasium`) or point PILCO_PYTHON at an interpreter that has it"
    )]
    PythonNotFound {
        /// The interpreter tried (`PILCO_PYTHON`, default `python3`).
        interpreter: String,
        /// Why it failed to start.
        reason: String,
    },
    /// The bridge's Python lacks a module it needs (`gymnasium`, or an
    /// environment's own dependency such as `mujoco`).
    #[error("Python `{interpreter}` has no module `{module}`: install it with `{install}` ({message})")]
    PythonModuleMissing {
        /// The interpreter.
        interpreter: String,
        /// The missing module.
        module: String,
        /// The command that installs it.
        install: String,
        /// Python's own message.
        message: String,
    },
    /// Gymnasium does not know the environment id.
    #[error("Gymnasium has no environment `{id}`: {message}")]
    UnknownGymnasiumEnv {
        /// The id given to `gymnasium.make`.
        id: String,
        /// Gymnasium's message.
        message: String,
    },
    /// The Gymnasium environment cannot be driven through the bridge
    /// (a space that is not a `Box`, a state that cannot be set, ...).
    #[error("Gymnasium environment `{id}` is not supported by the bridge: {reason}")]
    UnsupportedGymnasiumEnv {
        /// The environment id.
        id: String,
        /// What is missing.
        reason: String,
    },
    /// The Gymnasium environment raised an exception.
    #[error("Gymnasium environment `{id}` failed in {during}: {message}")]
    GymnasiumFailed {
        /// The environment id.
        id: String,
        /// The request (`"make"`, `"reset"`, `"step 12"`, ...).
        during: String,
        /// The Python exception.
        message: String,
    },
    /// The bridge's Python child exited (crashed or was killed).
    #[error(
        "the Python child running `{id}` exited during {during} (last completed step of the \
         episode: {last_step}): {status}; its last output on stderr: {stderr}"
    )]
    BridgeChildExited {
        /// The environment id.
        id: String,
        /// The request it died in (`"make"`, `"reset"`, `"step 12"`, ...).
        during: String,
        /// Steps completed in the current episode before the request.
        last_step: usize,
        /// Its exit status, as far as known.
        status: String,
        /// The end of what it wrote to stderr (a Python traceback, say).
        stderr: String,
    },
    /// The bridge's Python child did not answer in time; it was killed.
    #[error("the Python child running `{id}` did not answer {during} within {seconds} s; it was stopped")]
    BridgeTimeout {
        /// The environment id.
        id: String,
        /// The request that timed out.
        during: String,
        /// The timeout.
        seconds: f64,
    },
    /// The bridge's Python child answered something that is not a valid reply.
    #[error("the Python child running `{id}` sent a malformed reply to {during}: {reason}: {reply:?}")]
    BridgeMalformedReply {
        /// The environment id.
        id: String,
        /// The request.
        during: String,
        /// What is wrong with it.
        reason: String,
        /// The reply (shortened to 200 characters).
        reply: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_problem() {
        let e = EnvError::NonFiniteAction {
            index: 1,
            value: f64::NAN,
        };
        assert_eq!(e.to_string(), "action[1] is NaN, not a finite number");
        let e = EnvError::EpisodeEnded { terminated: true };
        assert!(e.to_string().contains("terminated"));
        let e = EnvError::ActionLength { expected: 1, found: 3 };
        assert!(e.to_string().contains('3') && e.to_string().contains('1'));
    }
}
