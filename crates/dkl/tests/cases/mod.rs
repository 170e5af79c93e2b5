//! Test modules of `dkl`.

mod batchnorm;
mod common;
mod config;
mod errors;
mod gradients;
mod identity;
mod io;
mod learning;
mod predict;
mod skip;
mod training;
