//! The [`Env`] trait every system implements, its return types and the
//! checks shared by all implementations.

use crate::EnvError;

/// Box bounds of an action or observation space: component `i` lies in
/// `[low[i], high[i]]` (an end may be infinite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds<'a> {
    /// Lower ends, one per component.
    pub low: &'a [f64],
    /// Upper ends, one per component.
    pub high: &'a [f64],
}

impl Bounds<'_> {
    /// Number of components.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// `true` if every end is finite (random actions can then be drawn
    /// uniformly in the box).
    pub fn is_finite(&self) -> bool {
        self.low.iter().chain(self.high).all(|v| v.is_finite())
    }
}

/// Reward and episode flags of one step, without the observation (which
/// [`Env::step_into`] writes into a caller's buffer).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// Reward of the transition (the environment's own reward).
    pub reward: f64,
    /// The system reached a terminal state (e.g. mountain car at the goal).
    pub terminated: bool,
    /// The episode was cut by a time limit without reaching a terminal state.
    pub truncated: bool,
}

impl StepOutcome {
    /// `terminated || truncated`: the episode is over and the next `step`
    /// is an error until `reset`.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Result of one [`Env::step`]: the Gymnasium quadruple.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub observation: Vec<f64>,
    /// Reward of the transition.
    pub reward: f64,
    /// The system reached a terminal state.
    pub terminated: bool,
    /// The episode was cut by a time limit.
    pub truncated: bool,
}

/// A simulated system with a Gymnasium-style interface, in plain `f64`.
///
/// Life cycle: [`reset`](Env::reset) (or [`reset_to`](Env::reset_to)), then
/// [`step`](Env::step) until `terminated` or `truncated`. Stepping before
/// the first reset is [`EnvError::NotReset`]; stepping after the episode
/// ended is [`EnvError::EpisodeEnded`] (never a silent no-op).
///
/// Actions are checked: a slice of the wrong length is
/// [`EnvError::ActionLength`], a NaN or infinite component is
/// [`EnvError::NonFiniteAction`]; finite actions outside
/// [`action_bounds`](Env::action_bounds) are clipped by the environment, as
/// Gymnasium's environments clip them. A failed step leaves the environment
/// unchanged.
///
/// The trait is object safe: `Box<dyn Env>` and `&mut dyn Env` work, and
/// both implement `Env` themselves.
pub trait Env {
    /// Length of an observation.
    fn obs_dim(&self) -> usize;

    /// Length of an action.
    fn action_dim(&self) -> usize;

    /// Length of the internal state ([`state`](Env::state),
    /// [`reset_to`](Env::reset_to)).
    fn state_dim(&self) -> usize;

    /// Bounds the action is clipped to.
    fn action_bounds(&self) -> Bounds<'_>;

    /// Bounds of the observation, where the system has meaningful ones
    /// (`None` for unbounded observations).
    fn observation_bounds(&self) -> Option<Bounds<'_>>;

    /// Bounds of the observation the system itself gives, before any
    /// disturbance of it: an observation-noise wrapper widens
    /// [`Self::observation_bounds`] by its noise, this stays the system's
    /// box (a reading beyond it is a disturbed one). Defaults to
    /// [`Self::observation_bounds`]; wrappers forward it.
    fn system_observation_bounds(&self) -> Option<Bounds<'_>> {
        self.observation_bounds()
    }

    /// Control period: simulated seconds per `step` (1.0 for systems without
    /// physical time, such as mountain car, where it is one step).
    fn dt(&self) -> f64;

    /// The internal state, at full stored precision (may differ from the
    /// observation: pendulum observes `(cos th, sin th, thdot)` of the state
    /// `(th, thdot)`).
    fn state(&self) -> &[f64];

    /// Start an episode from an initial state drawn with the given seed;
    /// returns the first observation. The same seed gives the same state.
    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError>;

    /// Start an episode from the given internal state (checked for length
    /// and finiteness, stored as given); returns the first observation.
    fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError>;

    /// Apply `action` for one control period, write the new observation
    /// into `observation` (length [`obs_dim`](Env::obs_dim)) and return the
    /// reward and episode flags. The allocation-free form of
    /// [`step`](Env::step).
    fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError>;

    /// Apply `action` for one control period (allocates the observation).
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let mut observation = vec![0.0; self.obs_dim()];
        let outcome = self.step_into(action, &mut observation)?;
        Ok(Step {
            observation,
            reward: outcome.reward,
            terminated: outcome.terminated,
            truncated: outcome.truncated,
        })
    }
}

macro_rules! forward_env {
    () => {
        fn obs_dim(&self) -> usize {
            (**self).obs_dim()
        }
        fn action_dim(&self) -> usize {
            (**self).action_dim()
        }
        fn state_dim(&self) -> usize {
            (**self).state_dim()
        }
        fn action_bounds(&self) -> Bounds<'_> {
            (**self).action_bounds()
        }
        fn observation_bounds(&self) -> Option<Bounds<'_>> {
            (**self).observation_bounds()
        }
        fn system_observation_bounds(&self) -> Option<Bounds<'_>> {
            (**self).system_observation_bounds()
        }
        fn dt(&self) -> f64 {
            (**self).dt()
        }
        fn state(&self) -> &[f64] {
            (**self).state()
        }
        fn reset(&mut self, seed: u64) -> Result<Vec<f64>, EnvError> {
            (**self).reset(seed)
        }
        fn reset_to(&mut self, state: &[f64]) -> Result<Vec<f64>, EnvError> {
            (**self).reset_to(state)
        }
        fn step_into(&mut self, action: &[f64], observation: &mut [f64]) -> Result<StepOutcome, EnvError> {
            (**self).step_into(action, observation)
        }
        fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
            (**self).step(action)
        }
    };
}

impl<E: Env + ?Sized> Env for Box<E> {
    forward_env!();
}

impl<E: Env + ?Sized> Env for &mut E {
    forward_env!();
}

/// Check an action's length and finiteness.
pub(crate) fn check_action(action: &[f64], expected: usize) -> Result<(), EnvError> {
    if action.len() != expected {
        return Err(EnvError::ActionLength {
            expected,
            found: action.len(),
        });
    }
    match action.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(EnvError::NonFiniteAction {
            index,
            value: action[index],
        }),
        None => Ok(()),
    }
}

/// Check a state's length and finiteness (for `reset_to`).
pub(crate) fn check_state(state: &[f64], expected: usize) -> Result<(), EnvError> {
    if state.len() != expected {
        return Err(EnvError::StateLength {
            expected,
            found: state.len(),
        });
    }
    match state.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(EnvError::NonFiniteState {
            index,
            value: state[index],
        }),
        None => Ok(()),
    }
}

/// Check the length of an observation buffer.
pub(crate) fn check_observation_buffer(observation: &[f64], expected: usize) -> Result<(), EnvError> {
    if observation.len() == expected {
        Ok(())
    } else {
        Err(EnvError::ObservationLength {
            expected,
            found: observation.len(),
        })
    }
}

/// Episode bookkeeping shared by the environments and the time-limit
/// wrapper: whether a reset happened, how many steps were taken, whether
/// the episode is over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Episode {
    phase: Phase,
    steps: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    NotReset,
    Running,
    Ended { terminated: bool },
}

impl Episode {
    /// Before the first reset.
    pub(crate) const fn new() -> Self {
        Self {
            phase: Phase::NotReset,
            steps: 0,
        }
    }

    /// A new episode begins.
    pub(crate) fn begin(&mut self) {
        self.phase = Phase::Running;
        self.steps = 0;
    }

    /// Error unless a step may be taken now.
    pub(crate) fn check_running(&self) -> Result<(), EnvError> {
        match self.phase {
            Phase::Running => Ok(()),
            Phase::NotReset => Err(EnvError::NotReset),
            Phase::Ended { terminated } => Err(EnvError::EpisodeEnded { terminated }),
        }
    }

    /// Count one step; returns `truncated` (the step count reached `limit`
    /// and the step did not terminate). Marks the episode ended if it did.
    pub(crate) fn record(&mut self, terminated: bool, limit: Option<usize>) -> bool {
        self.steps += 1;
        let truncated = !terminated && limit.is_some_and(|l| self.steps >= l);
        if terminated || truncated {
            self.phase = Phase::Ended { terminated };
        }
        truncated
    }

    /// Mark the episode ended by an inner environment's flags (used by
    /// wrappers that count their own steps).
    pub(crate) fn end_if(&mut self, outcome: &StepOutcome) {
        if outcome.done() {
            self.phase = Phase::Ended {
                terminated: outcome.terminated,
            };
        }
    }

    /// Steps taken in this episode.
    pub(crate) fn steps(&self) -> usize {
        self.steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_name_the_bad_component() {
        assert_eq!(
            check_action(&[0.0, 1.0], 1),
            Err(EnvError::ActionLength { expected: 1, found: 2 })
        );
        assert!(matches!(
            check_action(&[0.0, f64::NAN], 2),
            Err(EnvError::NonFiniteAction { index: 1, .. })
        ));
        assert!(matches!(
            check_state(&[f64::INFINITY], 1),
            Err(EnvError::NonFiniteState { index: 0, .. })
        ));
        assert_eq!(check_observation_buffer(&[0.0; 3], 3), Ok(()));
    }

    #[test]
    fn episode_phases() {
        let mut e = Episode::new();
        assert_eq!(e.check_running(), Err(EnvError::NotReset));
        e.begin();
        assert_eq!(e.check_running(), Ok(()));
        assert!(!e.record(false, Some(2)));
        assert!(e.record(false, Some(2)));
        assert_eq!(e.check_running(), Err(EnvError::EpisodeEnded { terminated: false }));
        e.begin();
        assert!(!e.record(true, Some(1)));
        assert_eq!(e.check_running(), Err(EnvError::EpisodeEnded { terminated: true }));
        assert_eq!(e.steps(), 1);
    }

    #[test]
    fn bounds_finiteness() {
        let b = Bounds {
            low: &[-1.0],
            high: &[f64::INFINITY],
        };
        assert!(!b.is_finite());
        assert_eq!(b.dim(), 1);
    }
}
