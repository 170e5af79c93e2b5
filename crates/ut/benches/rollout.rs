//! Placeholder; the rollout benchmarks follow.
fn main() {}
