//! The unscented transform (SPEC section 4) and the one-step belief propagation
//! of DKL-PILCO (SPEC section 4.1), on the `ad-core` tape.
//!
//! Scope (filled by issue 5). Nothing is implemented yet.
