//! The test modules.

mod parity;
mod support;
