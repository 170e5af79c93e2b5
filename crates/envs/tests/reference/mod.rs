//! Gymnasium's own trajectories, replayed from their recorded reset states.

mod mountain_car;
mod pendulum;
pub mod swimmer;
