//! The test modules.

mod composite;
mod errors;
mod gradcheck;
mod linalg_grads;
mod optimisers;
mod reuse;
