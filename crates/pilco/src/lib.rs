//! The learning loop of DKL-PILCO (thesis Algorithm 5) and classic PILCO, and
//! the `pilco` program.
//!
//! Scope (filled by issue 7). Nothing is implemented yet.
