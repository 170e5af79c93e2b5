//! Simulated systems for the controllers (SPEC section 8).
//!
//! Scope (filled by issue 6). Nothing is implemented yet.
