//! The test modules.

mod bad_input;
mod moment_matching;
mod resume;
