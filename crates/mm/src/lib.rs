//! Moment matching of SE-kernel Gaussian processes and RBF policies at
//! uncertain inputs, the classic PILCO propagation (SPEC section 6).
//!
//! Scope (filled by issue 5). Nothing is implemented yet.
