//! Deep kernel learning: an MLP with batch norm in front of a `gp` kernel,
//! trained jointly by the marginal likelihood (SPEC section 3).
//!
//! Scope (filled by issue 4). Nothing is implemented yet.
