//! The integration tests of `policies`, one binary (nalgebra style).

mod common;
mod config;
mod errors;
mod fast_path;
mod gradients;
mod init;
mod reference;
mod save_load;
