//! Exact Gaussian-process regression with SE-ARD and Matérn kernels, trained by
//! maximising the marginal likelihood (SPEC section 2).
//!
//! Scope (filled by issue 3): kernels evaluated on the `ad-core` tape, `ExactGp`
//! and `MultiOutputGp`, hyperparameter transforms and priors, training,
//! prediction and saving. Nothing is implemented yet.
