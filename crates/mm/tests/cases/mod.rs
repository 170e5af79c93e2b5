//! The test modules.

mod conversion;
mod errors;
mod gradients;
mod monte_carlo;
mod parity;
mod support;
