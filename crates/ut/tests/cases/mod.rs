//! The test modules.

mod allocations;
mod gradients;
mod monte_carlo;
mod rewards;
mod rollout;
mod support;
mod table_3_2;
mod transform;
