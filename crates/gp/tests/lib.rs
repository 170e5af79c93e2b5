//! Integration tests of the `gp` crate, one binary with a module per theme.

mod allocations;
mod common;
mod config;
mod errors;
mod gradients;
mod io;
mod models;
mod parity;
mod properties;
mod training;
