//! The test modules.

mod bad_input;
mod gymnasium;
mod moment_matching;
mod resume;
