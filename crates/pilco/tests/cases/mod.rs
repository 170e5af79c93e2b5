//! The test modules.

mod bad_input;
mod resume;
