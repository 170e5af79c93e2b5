//! Controllers: the RBF network policy (SPEC 6.1), linear and MLP policies, on
//! the `ad-core` tape with a fast evaluation path for the real system.
//!
//! Scope (filled by issue 6). Nothing is implemented yet.
