//! Integration tests of `envs`, one binary.

mod cartpole;
mod common;
mod episodes;
mod generality;
mod gymnasium;
mod properties;
mod reference;
